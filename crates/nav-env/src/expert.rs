//! The privileged expert: a scripted controller that reads the 3-D state and the centerline
//! route and drives both devices the way an operator would.
//!
//! * **Lead with the wire.** The guidewire advances; the catheter follows over it, its tip kept
//!   `catheter_lag_mm` behind the wire tip *along the route* (it supports the wire at the
//!   junctions and never overtakes it).
//! * **Pass side branches.** Where a branch *off* the route comes off within
//!   `junction_zone_mm` (the left subclavian on the way round the arch), the wire turns its
//!   angled tip away from that ostium before passing it; elsewhere in wide vessels (the aorta)
//!   it keeps spinning slowly while advancing, which stops the angled tip catching on the wall.
//! * **Engage the next branch by a systematic scan.** Where the route turns into a child branch
//!   `engage_zone_mm` ahead (or the tip has just overshot that ostium), the expert positions the
//!   tip at the ostium, sets the wire's rotation to one of `engage_angles` evenly spaced angles
//!   and probes: first pushing forward from just before the ostium, then (the way an operator
//!   engages a branch that leans back against the direction of travel, such as an arch vessel
//!   seen from the groin) pulling back from just past it. The first probe that puts the tip
//!   inside the branch, past the parent's wall, wins; a probe that overshoots, goes astray or
//!   runs out of travel is abandoned for the next angle. Trying every angle instead of aiming by
//!   the tip direction makes the manoeuvre independent of how the tip bends against the wall.
//!   Pushing probes, and the push on until the tip is `secure_depth_mm` in, go at
//!   `push_probe_speed` (12 mm/s). They went at full speed (40 mm/s) while rod-sim's lumen
//!   search held a slowly pushed tip on the parent's wall across an ostium; with its mouth-wide
//!   search (the default now) a slow push enters, and the table is 100 % either way.
//! * **Retract and re-rotate when stuck, buckling or lost.** If the tip has not progressed along
//!   the route for `stuck_steps` steps, if the wire pushed in more than `slack_limit_mm` beyond
//!   what the tip gained (the shaft is bowing or looping), or if the tip has left the route's
//!   lumen into a side branch, the wire is pulled back (with the catheter behind it) by at least
//!   `retract_mm`, turning, and the approach is repeated.
//!
//! It is the feasibility check of every task in our physics, the source of the start states of
//! A2 and A3 and a baseline for the learned agents. It is deterministic: no randomness, fixed
//! arithmetic on its inputs.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use tsm::{NodeId, TreeGraph};

/// Tuning of the expert.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertConfig {
    /// Wire advance speed when aligned, as a fraction of the translation limit.
    pub advance: f32,
    /// Wire speed while probing a branch or positioning for a probe, fraction.
    pub probe_speed: f32,
    /// Spin while advancing in wide vessels, fraction of the rotation limit.
    pub spin: f32,
    /// Vessels at least this wide (radius, mm) count as wide.
    pub wide_radius_mm: f64,
    /// Catheter tip distance behind the wire tip along the route, mm.
    pub catheter_lag_mm: f64,
    /// Steps without progress before retracting.
    pub stuck_steps: u32,
    /// Minimum progress over `stuck_steps` steps, mm.
    pub stuck_progress_mm: f64,
    /// How far to pull the wire back when stuck, mm.
    pub retract_mm: f64,
    /// Wire pushed in beyond the tip's progress along the route (shaft bowing), mm, before
    /// pulling back on the approach. Where a long brachiocephalic trunk bows the shaft into the
    /// ascending aorta, a tight limit pulls a tip just engaged in the carotid out again; a loose
    /// one lets a stuck wire push on in the internal carotid (the values measured: nav-env
    /// README, "The expert's slack limits").
    pub slack_limit_mm: f64,
    /// Catheter pushed in beyond its tip's progress along the route, mm, before pulling it
    /// back.
    pub catheter_slack_limit_mm: f64,
    /// Wire pushed in beyond the tip's progress during an engage scan's probe, mm, before the
    /// slack is pulled out (a probe must not feed a loop; see [`Expert`]'s engage scan).
    pub probe_slack_limit_mm: f64,
    /// A side branch off the route closer than this ahead is passed with the tip turned away.
    pub junction_zone_mm: f64,
    /// The branch to enter is engaged once its ostium is this close ahead, mm.
    pub engage_zone_mm: f64,
    /// Wire rotations tried per probe direction (evenly spaced over a turn).
    pub engage_angles: u32,
    /// Wire travel of one probe, mm.
    pub probe_travel_mm: f64,
    /// Wire speed of a pushing probe and of the creep just past an engaged entry (pulls probe
    /// at `probe_speed`), fraction. 0.3 (12 mm/s); 1.0 was needed while rod-sim's old lumen
    /// search kept a slowly pushed tip out of side branches (see the README, "Expert").
    pub push_probe_speed: f32,
    /// A pushing probe starts this far before the ostium, mm.
    pub push_start_mm: f64,
    /// Once the tip is in a branch, the catheter comes up to this distance behind it, mm.
    pub secure_lag_mm: f64,
    /// The wire keeps pushing at `push_probe_speed` until the tip is this far past an engaged
    /// entry, mm.
    pub secure_depth_mm: f64,
}

/// Steps a probe's positioning moves at the probe's own speed before slowing down.
const POSITION_FAST_STEPS: u32 = 4;

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            advance: 0.6,
            probe_speed: 0.3,
            spin: 0.5,
            wide_radius_mm: 7.0,
            catheter_lag_mm: 30.0,
            stuck_steps: 12,
            stuck_progress_mm: 2.0,
            retract_mm: 15.0,
            slack_limit_mm: 70.0,
            catheter_slack_limit_mm: 60.0,
            probe_slack_limit_mm: 180.0,
            junction_zone_mm: 20.0,
            engage_zone_mm: 8.0,
            engage_angles: 8,
            probe_travel_mm: 30.0,
            push_probe_speed: 0.3,
            push_start_mm: 12.0,
            secure_lag_mm: 8.0,
            secure_depth_mm: 20.0,
        }
    }
}

/// What the expert may read (privileged: the simulator's 3-D truth).
#[derive(Debug, Clone, Copy)]
pub struct PrivilegedView<'a> {
    /// The anatomy graph.
    pub graph: &'a TreeGraph,
    /// Node of the current target.
    pub target: NodeId,
    /// Wire tip position, mm.
    pub wire_tip_mm: Point3<f64>,
    /// Wire tip unit direction.
    pub wire_direction: Vector3<f64>,
    /// Where the wire tip is: the route node holding it, or the node of the tree holding it
    /// best when it has left the route's lumen (3-D truth).
    pub wire_node: NodeId,
    /// Where the catheter tip is (same rule).
    pub catheter_node: NodeId,
    /// Inserted length of the wire, mm.
    pub wire_inserted_mm: f64,
    /// Inserted length of the catheter, mm.
    pub catheter_inserted_mm: f64,
    /// Proximal rotation of the wire, deg (unwrapped).
    pub wire_rotation_deg: f64,
}

/// Where the route leaves a parent branch for a child branch.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Junction {
    /// The parent's node the child starts from.
    ostium: NodeId,
    /// The first route node in the child outside the parent's lumen: past it the tip is in.
    entry: NodeId,
}

/// One step of the engage scan.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Probe {
    /// Moving the tip to the probe's start depth.
    Position { steps: u32 },
    /// Turning the wire to the probe's angle.
    Rotate { to_deg: f64, steps: u32 },
    /// Pushing (or pulling) from `from_wire_mm` of wire insertion.
    Go { from_wire_mm: f64 },
    /// A pull that caught the mouth of a branch inside an enclosing lumen, pushed on from
    /// `from_wire_mm` to carry the tip past the enclosing wall.
    Follow { from_wire_mm: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Approach,
    Retract {
        until_wire_mm: f64,
    },
    /// The tip is in the branch: the wire holds while the catheter comes up behind it (to
    /// within `secure_lag_mm`), so that pushing on does not bow the shaft out of the ostium.
    Secure {
        junction: Junction,
        steps: u32,
    },
    /// The engage scan at `junction`: probe `attempt` (pushes first, then pulls) of twice
    /// `engage_angles`, angles counted from `base_deg`.
    Engage {
        junction: Junction,
        attempt: u32,
        base_deg: f64,
        probe: Probe,
    },
}

/// The expert controller (one per episode or reset between episodes).
#[derive(Debug, Clone)]
pub struct Expert {
    config: ExpertConfig,
    phase: Phase,
    history: Vec<f64>,
    retracts: u32,
    /// Least `wire inserted - tip depth` seen: the wire's natural excess over the centerline.
    base_slack_mm: Option<f64>,
    /// Tip depth along the route at the previous step.
    last_progress_mm: Option<f64>,
    /// Least `catheter inserted - catheter tip depth` seen (the catheter's own slack).
    base_catheter_slack_mm: Option<f64>,
    /// The junction being scanned and the next probe to try there: a tip that falls back out
    /// of a branch resumes the scan where it stopped instead of repeating the failed angle.
    scan: Option<(Junction, u32)>,
    /// Engage scans that failed at every angle since the last reset: the third, fifth, ...
    /// scan pushes its probes at twice `push_probe_speed`.
    failed_scans: u32,
}

impl Expert {
    /// An expert with `config`.
    pub fn new(config: ExpertConfig) -> Self {
        Self {
            config,
            phase: Phase::Approach,
            history: Vec::new(),
            retracts: 0,
            base_slack_mm: None,
            last_progress_mm: None,
            base_catheter_slack_mm: None,
            scan: None,
            failed_scans: 0,
        }
    }

    /// Forgets the phase and the progress history.
    pub fn reset(&mut self) {
        self.phase = Phase::Approach;
        self.history.clear();
        self.retracts = 0;
        self.base_slack_mm = None;
        self.last_progress_mm = None;
        self.base_catheter_slack_mm = None;
        self.scan = None;
        self.failed_scans = 0;
    }

    /// Wire speed of pushing probes and of the creep past an engaged entry: `push_probe_speed`,
    /// doubled (at most full speed) on the third, fifth, ... scan, after two that failed at
    /// every angle. On patient-08 with the compliant wall the slow push slid off the trunk's
    /// ostium at every angle for the whole episode (A2R 0 %), where pushes at 16-40 mm/s
    /// entered at once; doubling from the second scan on cost a generated bovine arch's A123L
    /// (its second slow scan enters).
    fn push_probe_speed(&self) -> f32 {
        let c = self.config.push_probe_speed;
        if self.failed_scans >= 2 && self.failed_scans.is_multiple_of(2) {
            (2.0 * c).min(1.0)
        } else {
            c
        }
    }

    /// How often it has retracted (or abandoned an engage scan) since the last reset.
    pub fn retracts(&self) -> u32 {
        self.retracts
    }

    /// The normalised action `[wire translation, wire rotation, catheter translation, catheter
    /// rotation]` for this step.
    pub fn act(&mut self, view: &PrivilegedView<'_>) -> [f32; 4] {
        let c = self.config;
        let g = view.graph;
        let on_route = g.is_ancestor(view.wire_node, view.target);
        let progress = g.depth_mm(view.wire_node);
        let slack = view.wire_inserted_mm - progress;
        // The baseline follows the least slack, but not a sudden drop: that is the localisation
        // jumping ahead at a junction, not the wire straightening.
        let steady = self
            .last_progress_mm
            .is_none_or(|p| (progress - p).abs() < 5.0);
        let base = match self.base_slack_mm {
            None => slack,
            Some(b) if steady => b.min(slack),
            Some(b) => b,
        };
        self.base_slack_mm = Some(base);
        self.last_progress_mm = Some(progress);
        let excess = (slack - base).max(0.0);
        let mut catheter_override = None;
        let (wire, rotation) = match self.phase {
            Phase::Secure { junction, steps } => {
                let lead = g.depth_mm(view.wire_node) - g.depth_mm(view.catheter_node);
                if !on_route || progress < g.depth_mm(junction.entry) {
                    // Fell back out: resume the scan with the next probe.
                    self.phase = Phase::Approach;
                    (0.0, 0.0)
                } else if lead <= c.secure_lag_mm
                    || steps >= 15
                    || view.wire_inserted_mm - view.catheter_inserted_mm < 10.0
                {
                    self.phase = Phase::Approach;
                    self.history.clear();
                    (0.0, 0.0)
                } else {
                    self.phase = Phase::Secure {
                        junction,
                        steps: steps + 1,
                    };
                    catheter_override = Some(c.probe_speed);
                    (0.0, 0.0)
                }
            }
            Phase::Retract { until_wire_mm } => {
                if view.wire_inserted_mm <= until_wire_mm {
                    self.phase = Phase::Approach;
                    self.history.clear();
                }
                (-0.5, 1.0)
            }
            Phase::Engage {
                junction,
                attempt,
                base_deg,
                probe,
            } => self.engage(view, junction, attempt, base_deg, probe, excess),
            Phase::Approach => {
                let window = c.stuck_steps as usize;
                let stuck = self.history.len() > window
                    && progress - self.history[self.history.len() - 1 - window]
                        < c.stuck_progress_mm;
                let buckling = on_route && excess > c.slack_limit_mm;
                let engage = if on_route {
                    junction_ahead(g, view.target, view.wire_node, c.engage_zone_mm)
                        .or_else(|| unentered_junction(g, view.target, view.wire_node))
                } else {
                    passed_junction(g, view.target, view.wire_node, 2.0 * c.junction_zone_mm)
                };
                if let Some(junction) = engage {
                    let attempt = match self.scan {
                        Some((j, next)) if j == junction => next,
                        _ => 0,
                    };
                    self.scan = Some((junction, attempt));
                    self.phase = Phase::Engage {
                        junction,
                        attempt,
                        base_deg: view.wire_rotation_deg,
                        probe: Probe::Position { steps: 0 },
                    };
                    self.history.clear();
                    (0.0, 0.0)
                } else if !on_route || stuck || buckling {
                    self.retracts += 1;
                    let pull = if buckling {
                        c.retract_mm.max(excess)
                    } else {
                        c.retract_mm
                    };
                    self.phase = Phase::Retract {
                        until_wire_mm: (view.wire_inserted_mm - pull).max(0.0),
                    };
                    self.history.clear();
                    (-0.5, 1.0)
                } else {
                    let avoid =
                        side_branch_ahead(g, view.target, view.wire_node, c.junction_zone_mm);
                    // Not pointing towards it. Asking for 10 deg away from it instead, the
                    // phantom's arch roof, which keeps the spinning tip pointing upwards, held
                    // the wire before the LCCA for ever.
                    let turned_away =
                        avoid.is_none_or(|side| view.wire_direction.dot(&side) <= 0.0);
                    self.history.push(progress);
                    if self.history.len() > 4 * window {
                        self.history.remove(0);
                    }
                    let wide = g.node(view.wire_node).radius_mm >= c.wide_radius_mm;
                    // Just past an engaged ostium the tip is barely in: creep until it is well in.
                    let creeping = self.scan.is_some_and(|(j, _)| {
                        g.is_ancestor(j.entry, view.wire_node)
                            && progress < g.depth_mm(j.entry) + c.secure_depth_mm
                    });
                    if !turned_away {
                        // Turn the tip away from the side branch's ostium while creeping on.
                        (c.probe_speed, 1.0)
                    } else if creeping {
                        (self.push_probe_speed(), 0.0)
                    } else if wide && avoid.is_none() {
                        (c.advance, c.spin)
                    } else {
                        (c.advance, 0.0)
                    }
                }
            }
        };
        // The catheter tip follows `catheter_lag_mm` behind the wire tip along the route and
        // never comes within 10 mm of it (inserted lengths: the wire must always lead).
        let lead_mm = if g.is_ancestor(view.catheter_node, view.wire_node) {
            g.depth_mm(view.wire_node) - g.depth_mm(view.catheter_node)
        } else {
            0.0
        };
        let inserted_lead = view.wire_inserted_mm - view.catheter_inserted_mm;
        // The catheter may bow too (pushed against a tip that does not move): pull it back.
        let catheter_slack = view.catheter_inserted_mm - g.depth_mm(view.catheter_node);
        let catheter_base = self
            .base_catheter_slack_mm
            .map_or(catheter_slack, |b| b.min(catheter_slack));
        self.base_catheter_slack_mm = Some(catheter_base);
        let catheter_bowing = catheter_slack - catheter_base > c.catheter_slack_limit_mm;
        let catheter = if catheter_bowing {
            -0.5
        } else if let Some(v) = catheter_override {
            v
        } else if inserted_lead < 10.0 || lead_mm < 0.5 * c.catheter_lag_mm {
            -0.5
        } else if lead_mm > c.catheter_lag_mm + 5.0 && inserted_lead > 15.0 {
            c.advance.max(wire)
        } else {
            0.0
        };
        [wire, rotation, catheter, 0.0]
    }

    /// One step of the engage scan (see the module documentation): the wire's translation and
    /// rotation, updating the phase.
    fn engage(
        &mut self,
        view: &PrivilegedView<'_>,
        junction: Junction,
        attempt: u32,
        base_deg: f64,
        probe: Probe,
        excess_mm: f64,
    ) -> (f32, f32) {
        let c = self.config;
        let g = view.graph;
        let on_route = g.is_ancestor(view.wire_node, view.target);
        let progress = g.depth_mm(view.wire_node);
        let ostium = g.depth_mm(junction.ostium);
        let entry = g.depth_mm(junction.entry);
        if on_route && progress >= entry {
            // In the branch, past the parent's wall: bring the catheter up, then carry on. The
            // scan resumes after this probe if the tip falls back out.
            self.scan = Some((junction, attempt + 1));
            self.phase = Phase::Secure { junction, steps: 0 };
            return (0.0, 0.0);
        }
        if excess_mm > c.probe_slack_limit_mm {
            // The probes push without looking at the shaft: a tip folded back at the carotid
            // bifurcation does not move, and sixteen probes fed 900 mm of wire into a loop (a
            // generated bovine arch, A123L 0 %). Pull the slack out as on the approach; the scan
            // resumes with the next probe. At the approach's limit of the time (60 mm) this cut
            // short probes that were about to succeed at a Type III arch's long trunk (A23R
            // 100 -> 70 % on one anatomy), hence three times that (180 mm).
            self.retracts += 1;
            self.scan = Some((junction, attempt + 1));
            self.phase = Phase::Retract {
                until_wire_mm: (view.wire_inserted_mm - c.retract_mm.max(excess_mm)).max(0.0),
            };
            self.history.clear();
            return (-0.5, 1.0);
        }
        let angles = c.engage_angles.max(1);
        if attempt >= 2 * angles {
            // Every angle failed both ways: pull well back and approach afresh (a new scan).
            self.retracts += 1;
            self.failed_scans += 1;
            self.scan = None;
            self.phase = Phase::Retract {
                until_wire_mm: (view.wire_inserted_mm - 2.0 * c.retract_mm).max(0.0),
            };
            self.history.clear();
            return (-0.5, 1.0);
        }
        let pushing = attempt < angles;
        let set = |phase: &mut Phase, probe: Probe| {
            *phase = Phase::Engage {
                junction,
                attempt,
                base_deg,
                probe,
            }
        };
        let push_speed = self.push_probe_speed();
        let scan = &mut self.scan;
        let mut next = |phase: &mut Phase| {
            *scan = Some((junction, attempt + 1));
            *phase = Phase::Engage {
                junction,
                attempt: attempt + 1,
                base_deg,
                probe: Probe::Position { steps: 0 },
            }
        };
        // Where a probe starts: just before the ostium (push) or just past it (pull).
        let start = if pushing {
            ostium - c.push_start_mm
        } else {
            ostium + g.node(junction.ostium).radius_mm.min(15.0)
        };
        let speed = if pushing { push_speed } else { c.probe_speed };
        match probe {
            Probe::Position { steps } => {
                if (progress - start).abs() <= 2.0 || steps >= 40 {
                    let k = f64::from(attempt % angles);
                    let to_deg = base_deg + k * 360.0 / f64::from(angles);
                    set(&mut self.phase, Probe::Rotate { to_deg, steps: 0 });
                    (0.0, 0.0)
                } else {
                    set(&mut self.phase, Probe::Position { steps: steps + 1 });
                    // With a fast `push_probe_speed` (full speed: 5.3 mm a step) the tip
                    // overshot the 2 mm window back and forth, swinging it into whatever mouth
                    // lay there: after `POSITION_FAST_STEPS` finish at probe speed.
                    let v = if steps >= POSITION_FAST_STEPS {
                        c.probe_speed
                    } else {
                        speed
                    };
                    (if progress < start { v } else { -v }, 0.0)
                }
            }
            Probe::Rotate { to_deg, steps } => {
                // 24 deg per step at the full rotation speed of the defaults.
                let delta = to_deg - view.wire_rotation_deg;
                if delta.abs() <= 3.0 || steps >= 20 {
                    set(
                        &mut self.phase,
                        Probe::Go {
                            from_wire_mm: view.wire_inserted_mm,
                        },
                    );
                    (0.0, 0.0)
                } else {
                    set(
                        &mut self.phase,
                        Probe::Rotate {
                            to_deg,
                            steps: steps + 1,
                        },
                    );
                    (0.0, (delta / 24.0).clamp(-1.0, 1.0) as f32)
                }
            }
            Probe::Go { from_wire_mm } => {
                let travelled = (view.wire_inserted_mm - from_wire_mm).abs();
                let enclosing = enclosing_branch(g, junction.ostium);
                // In the branch enclosing a bovine LCCA's mouth (the arch), a push goes on past
                // the trunk's take-off: the LCCA leaves the arch's wall there, 5-10 mm further
                // along the arch than the trunk's origin, and ending the probe as soon as the
                // tip was off the route cut every push short of it.
                let astray = !on_route
                    && g.node(view.wire_node).branch != g.node(junction.ostium).branch
                    && !enclosing
                        .as_ref()
                        .is_some_and(|range| range.contains(&view.wire_node));
                let overshot =
                    pushing && progress > ostium + 2.0 * g.node(junction.ostium).radius_mm;
                let backed_off = !pushing && progress < ostium - 10.0;
                // A pull that drops the tip into such a mouth leaves it 10-15 mm short of the
                // entry (the enclosing wall), and pulling on takes it out again: push it in.
                let caught = !pushing
                    && enclosing.is_some()
                    && on_route
                    && g.node(view.wire_node).branch == g.node(junction.entry).branch;
                if caught {
                    set(
                        &mut self.phase,
                        Probe::Follow {
                            from_wire_mm: view.wire_inserted_mm,
                        },
                    );
                    return (c.push_probe_speed, 0.0);
                }
                if travelled >= c.probe_travel_mm || astray || overshot || backed_off {
                    next(&mut self.phase);
                    (0.0, 0.0)
                } else {
                    (if pushing { speed } else { -speed }, 0.0)
                }
            }
            Probe::Follow { from_wire_mm } => {
                let travelled = view.wire_inserted_mm - from_wire_mm;
                if travelled >= c.secure_depth_mm || !on_route {
                    next(&mut self.phase);
                    (0.0, 0.0)
                } else {
                    (c.push_probe_speed, 0.0)
                }
            }
        }
    }
}

/// The route to `target` walked back towards the insertion, as (node, its successor) pairs.
fn route_steps(g: &TreeGraph, target: NodeId) -> impl Iterator<Item = (NodeId, NodeId)> + '_ {
    std::iter::successors(Some(target), |&n| g.proximal(n))
        .filter_map(move |n| g.proximal(n).map(|p| (p, n)))
}

/// Whether the route step `p -> n` turns off `p`'s branch into a child branch (joining a parent
/// is not a choice the tip must be pointed for).
fn enters_child(g: &TreeGraph, p: NodeId, n: NodeId) -> bool {
    g.node(p).branch != g.node(n).branch && g.node(n).arc_mm <= 1e-9
}

/// The junction ahead where the route to `target` turns into a child branch, if its ostium is
/// at most `distance_mm` ahead of `tip` (a node on the route); the nearest one wins.
fn junction_ahead(
    g: &TreeGraph,
    target: NodeId,
    tip: NodeId,
    distance_mm: f64,
) -> Option<Junction> {
    let here = g.depth_mm(tip);
    route_steps(g, target)
        .take_while(|&(p, _)| g.depth_mm(p) >= here - 1.0)
        .filter(|&(p, n)| g.depth_mm(p) <= here + distance_mm && enters_child(g, p, n))
        .last()
        .and_then(|(p, n)| junction(g, target, p, n))
}

/// The junction whose mouth holds `tip` (a node on the route): past the ostium in the child
/// branch but short of the entry, where the ostium lies inside an enclosing lumen (a bovine
/// LCCA's first 10-15 mm inside the arch). [`junction_ahead`] only looks ahead of the tip, so a
/// tip that the arch wall had carried into those nodes was never scanned for them: it was
/// pushed on, slid back into the arch and retracted, over and over (A2L 0 % on a generated
/// Type II bovine arch). Ordinary junctions are left alone: their mouths lie outside every
/// other lumen, and a tip there has just been engaged or is falling back, which the scan's
/// own phases handle.
fn unentered_junction(g: &TreeGraph, target: NodeId, tip: NodeId) -> Option<Junction> {
    let here = g.depth_mm(tip);
    let (p, n) = route_steps(g, target).find(|&(p, n)| {
        enters_child(g, p, n) && g.node(tip).branch == g.node(n).branch && g.depth_mm(p) < here
    })?;
    enclosing_branch(g, p)?;
    let j = junction(g, target, p, n)?;
    (here < g.depth_mm(j.entry)).then_some(j)
}

/// The side direction (unit, perpendicular to the route) of the nearest branch off the route
/// whose origin lies within `distance_mm` ahead of `tip` (a node on the route), or less than
/// the parent's radius behind it: a side branch's centerline starts on its parent's, and its
/// lumen leaves the parent's wall only a radius further on.
fn side_branch_ahead(
    g: &TreeGraph,
    target: NodeId,
    tip: NodeId,
    distance_mm: f64,
) -> Option<Vector3<f64>> {
    let here = g.depth_mm(tip);
    let (lo, hi) = (here - g.node(tip).radius_mm, here + distance_mm);
    route_steps(g, target)
        .take_while(|&(p, _)| g.depth_mm(p) >= lo)
        .filter(|&(p, _)| g.depth_mm(p) <= hi)
        .filter_map(|(p, n)| side_branch(g, p, n))
        .last()
}

/// If `tip` lies on the parent branch just past (within `distance_mm`) an ostium where the
/// route to `target` turns into a child branch: that junction.
fn passed_junction(
    g: &TreeGraph,
    target: NodeId,
    tip: NodeId,
    distance_mm: f64,
) -> Option<Junction> {
    let (p, n) = route_steps(g, target).find(|&(p, n)| {
        enters_child(g, p, n)
            && g.node(tip).branch == g.node(p).branch
            && tip != p
            && g.is_ancestor(p, tip)
            && g.depth_mm(tip) - g.depth_mm(p) <= distance_mm
    })?;
    junction(g, target, p, n)
}

/// The junction where the route to `target` leaves parent node `ostium` for the child branch
/// starting at `first` (a child's centerline starts on its parent's, so its first nodes lie
/// inside the parent's lumen; the entry is where it leaves it).
fn junction(g: &TreeGraph, target: NodeId, ostium: NodeId, first: NodeId) -> Option<Junction> {
    let o = g.node(ostium);
    // Route nodes of the child, from its first node on (collected target-first, then reversed).
    let mut child = Vec::new();
    let mut m = target;
    while m != first {
        if g.node(m).branch == g.node(first).branch {
            child.push(m);
        }
        m = g.proximal(m)?;
    }
    child.push(first);
    child.reverse();
    // A bovine LCCA leaves the BCT 8-12 mm from the trunk's origin, inside the arch's lumen, and
    // its first 10-15 mm run inside it too: a tip riding the arch wall there is "in" the LCCA
    // by its centerline while the wire points down the arch. The entry must then also be
    // outside the arch. Counting it from the BCT's lumen alone, such tips counted as engaged,
    // the scan stopped, and the wire was pushed on down the arch: A2L 0 % on a generated
    // Type II bovine arch, 100 % but three times slower on a Type I one.
    let enclosing = enclosing_branch(g, ostium);
    let entry = child
        .iter()
        .copied()
        .find(|&k| {
            let p = g.node(k).point_mm;
            (p - o.point_mm).norm() > o.radius_mm
                && enclosing
                    .as_ref()
                    .is_none_or(|range| !inside_nodes(g, range.clone(), &p))
        })
        .unwrap_or(*child.last()?);
    Some(Junction { ostium, entry })
}

/// The nodes (an index range) of the branch that the route came from before `ostium`'s branch,
/// if `ostium` lies inside that branch's lumen: the parent's own parent, when the parent is a
/// short stem such as the BCT below a bovine LCCA. `None` for the usual junction, whose ostium
/// is well clear of every lumen but its own branch's.
fn enclosing_branch(g: &TreeGraph, ostium: NodeId) -> Option<std::ops::Range<NodeId>> {
    let branch = g.node(ostium).branch;
    let mut start = ostium;
    while start > 0 && g.node(start - 1).branch == branch {
        start -= 1;
    }
    // The route enters the ostium's branch at its origin from the grandparent (not, like the
    // arch seen from the descending aorta, from its far end).
    let p0 = g.proximal(start)?;
    let grand = g.node(p0).branch;
    if grand == branch {
        return None;
    }
    let (mut lo, mut hi) = (p0, p0 + 1);
    while lo > 0 && g.node(lo - 1).branch == grand {
        lo -= 1;
    }
    while hi < g.len() && g.node(hi).branch == grand {
        hi += 1;
    }
    let range = lo..hi;
    inside_nodes(g, range.clone(), &g.node(ostium).point_mm).then_some(range)
}

/// Whether `p` lies in the lumen around any of the nodes `range` (spheres of their radii; at
/// 1 mm node spacing, the tube).
fn inside_nodes(g: &TreeGraph, range: std::ops::Range<NodeId>, p: &Point3<f64>) -> bool {
    range
        .into_iter()
        .any(|n| (g.node(n).point_mm - p).norm() <= g.node(n).radius_mm)
}

/// The direction (unit, perpendicular to the route) in which a side branch leaves the route at
/// node `p` (whose route successor is `next`), if one does.
fn side_branch(g: &TreeGraph, p: NodeId, next: NodeId) -> Option<Vector3<f64>> {
    let pn = g.node(p);
    let tangent = (g.node(next).point_mm - pn.point_mm).try_normalize(1e-9)?;
    for &(m, _) in g.neighbours(p) {
        let mn = g.node(m);
        if m == next || g.proximal(m) != Some(p) || mn.branch == pn.branch {
            continue;
        }
        // A point about 10 mm into the side branch (its nodes are contiguous, in arc order).
        let mut k = m;
        while k + 1 < g.len() && g.node(k + 1).branch == mn.branch && g.node(k + 1).arc_mm <= 10.0 {
            k += 1;
        }
        let out = g.node(k).point_mm - pn.point_mm;
        let perp = out - tangent * out.dot(&tangent);
        if let Some(side) = perp.try_normalize(1e-9) {
            return Some(side);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use vessel_tree::ArchType;
    use vessel_tree::generator::{GeneratorParams, PRESETS, generate, generate_preset};

    /// The junctions on the route to the middle of the ICA of one side, with whether each has
    /// an enclosing lumen.
    fn junctions(tree: &vessel_tree::VesselTree, ica: &str) -> Vec<(String, bool)> {
        let g = TreeGraph::new(tree, 1.0).unwrap();
        let target = g.node_at(ica, 30.0).unwrap();
        route_steps(&g, target)
            .filter(|&(p, n)| enters_child(&g, p, n))
            .map(|(p, n)| {
                (
                    g.branch_name(g.node(n).branch).to_owned(),
                    enclosing_branch(&g, p).is_some(),
                )
            })
            .collect()
    }

    #[test]
    fn no_generated_ostium_lies_inside_another_lumen() {
        // The rules for an ostium inside another vessel's lumen (imported anatomies can have
        // one) change nothing where there is none: none of the eleven shipped anatomies, and
        // since the generator's bovine fix (the LCCA leaves the trunk outside the aorta,
        // vessel-tree README) no generated bovine arch either; before it, the bovine LCCA's
        // ostium lay inside the arch and this test held the opposite for it.
        for preset in &PRESETS {
            let tree = generate_preset(preset).unwrap();
            for ica in ["rica", "lica"] {
                let js = junctions(&tree, ica);
                assert!(js.len() >= 2, "{} {ica}: {js:?}", preset.name);
                assert!(js.iter().all(|(_, e)| !e), "{} {ica}: {js:?}", preset.name);
            }
        }
        for arch_type in [ArchType::TypeI, ArchType::TypeII, ArchType::TypeIII] {
            let mut p = GeneratorParams::new("bovine", 1003);
            p.arch_type = arch_type;
            p.bovine = true;
            let tree = generate(&p).unwrap();
            let left = junctions(&tree, "lica");
            // Target-first: LICA off the LCCA, LCCA off the BCT, BCT.
            let names: Vec<&str> = left.iter().map(|(b, _)| b.as_str()).collect();
            assert_eq!(names[..3], ["lica", "lcca", "bct"], "{arch_type:?}");
            assert!(left.iter().all(|(_, e)| !e), "{arch_type:?}: {left:?}");
            assert!(junctions(&tree, "rica").iter().all(|(_, e)| !e));
        }
    }
}
