//! The privileged expert: a scripted controller that reads the 3-D state and the centerline
//! route and drives both devices the way an operator would.
//!
//! * **Lead with the wire.** The guidewire advances; the catheter follows over it, staying
//!   `catheter_lag_mm` behind the wire tip (it supports the wire at the junctions and never
//!   overtakes it).
//! * **Rotate the tip toward the next branch.** The target direction is the centerline
//!   `lookahead_mm` ahead of the tip along the route. When the wire tip points away from it (its
//!   angled tip is the only steering the devices have), the wire turns at full speed and advances
//!   slowly; once aligned it advances at full speed. In wide vessels (the aorta) it keeps spinning
//!   slowly while advancing, which stops the angled tip catching on the wall.
//! * **Retract and re-rotate when stuck or lost.** If the tip has not progressed along the route
//!   for `stuck_steps` steps, or it has entered a branch off the route, the wire is pulled back
//!   (with the catheter behind it) by `retract_mm`, turning, and the approach is repeated.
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
    /// Wire advance while turning to align, fraction.
    pub probe_advance: f32,
    /// Spin while advancing in wide vessels, fraction of the rotation limit.
    pub spin: f32,
    /// Vessels at least this wide (radius, mm) count as wide.
    pub wide_radius_mm: f64,
    /// How far ahead along the route the wire should point, mm.
    pub lookahead_mm: f64,
    /// Aligned when the angle between tip direction and target direction is below this, deg.
    pub align_deg: f64,
    /// Catheter tip distance behind the wire tip, mm.
    pub catheter_lag_mm: f64,
    /// Steps without progress before retracting.
    pub stuck_steps: u32,
    /// Minimum progress over `stuck_steps` steps, mm.
    pub stuck_progress_mm: f64,
    /// How far to pull the wire back when stuck, mm.
    pub retract_mm: f64,
    /// A bifurcation on the route closer than this ahead requires the tip to be aligned, mm.
    pub junction_zone_mm: f64,
    /// Steps of turning in place before advancing anyway.
    pub max_turning_steps: u32,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            advance: 0.6,
            probe_advance: 0.1,
            spin: 0.5,
            wide_radius_mm: 7.0,
            lookahead_mm: 10.0,
            align_deg: 35.0,
            catheter_lag_mm: 40.0,
            stuck_steps: 12,
            stuck_progress_mm: 2.0,
            retract_mm: 15.0,
            junction_zone_mm: 20.0,
            max_turning_steps: 16,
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
    /// Node nearest the wire tip (3-D truth).
    pub wire_node: NodeId,
    /// Inserted length of the wire, mm.
    pub wire_inserted_mm: f64,
    /// Inserted length of the catheter, mm.
    pub catheter_inserted_mm: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Approach,
    Retract { until_wire_mm: f64 },
}

/// The expert controller (one per episode or reset between episodes).
#[derive(Debug, Clone)]
pub struct Expert {
    config: ExpertConfig,
    phase: Phase,
    history: Vec<f64>,
    retracts: u32,
    turning: u32,
}

impl Expert {
    /// An expert with `config`.
    pub fn new(config: ExpertConfig) -> Self {
        Self {
            config,
            phase: Phase::Approach,
            history: Vec::new(),
            retracts: 0,
            turning: 0,
        }
    }

    /// Forgets the phase and the progress history.
    pub fn reset(&mut self) {
        self.phase = Phase::Approach;
        self.history.clear();
        self.retracts = 0;
        self.turning = 0;
    }

    /// How often it has retracted since the last reset.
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
        let (wire, rotation) = match self.phase {
            Phase::Retract { until_wire_mm } => {
                if view.wire_inserted_mm <= until_wire_mm {
                    self.phase = Phase::Approach;
                    self.history.clear();
                    self.turning = 0;
                }
                (-0.5, 1.0)
            }
            Phase::Approach => {
                let window = c.stuck_steps as usize;
                let stuck = self.history.len() > window
                    && progress - self.history[self.history.len() - 1 - window]
                        < c.stuck_progress_mm;
                if !on_route || stuck {
                    self.retracts += 1;
                    self.phase = Phase::Retract {
                        until_wire_mm: (view.wire_inserted_mm - c.retract_mm).max(0.0),
                    };
                    self.history.clear();
                    (-0.5, 1.0)
                } else {
                    let ahead = self.point_ahead(view, c.lookahead_mm);
                    let d = ahead - view.wire_tip_mm;
                    let aligned = d.norm() < 1e-9
                        || view.wire_direction.dot(&d.normalize())
                            >= c.align_deg.to_radians().cos();
                    let wide = g.node(view.wire_node).radius_mm >= c.wide_radius_mm;
                    let junction = self.junction_ahead(view, c.junction_zone_mm);
                    if !junction || aligned || self.turning >= c.max_turning_steps {
                        // Advance (counts for the stuck test).
                        self.turning = 0;
                        self.history.push(progress);
                        if self.history.len() > 4 * window {
                            self.history.remove(0);
                        }
                        let spin = if wide && !junction { c.spin } else { 0.0 };
                        (c.advance, spin)
                    } else {
                        // Turn in place until the tip points into the next branch.
                        self.turning += 1;
                        (c.probe_advance, 1.0)
                    }
                }
            }
        };
        // The catheter follows `catheter_lag_mm` behind the wire tip, never ahead of it.
        let lead = view.wire_inserted_mm - view.catheter_inserted_mm;
        let catheter = if lead > c.catheter_lag_mm + 5.0 {
            c.advance.max(wire)
        } else if lead < 10.0 {
            -0.5
        } else {
            0.0
        };
        [wire, rotation, catheter, 0.0]
    }

    /// Whether, within `distance_mm` ahead of the tip, the route turns off its branch into a
    /// child branch (a choice the tip must be pointed for; joining a parent is not a choice).
    fn junction_ahead(&self, view: &PrivilegedView<'_>, distance_mm: f64) -> bool {
        let g = view.graph;
        let (lo, hi) = (
            g.depth_mm(view.wire_node),
            g.depth_mm(view.wire_node) + distance_mm,
        );
        let mut n = view.target;
        while let Some(p) = g.proximal(n) {
            let d = g.depth_mm(n);
            if d < lo {
                return false;
            }
            let (pn, nn) = (g.node(p), g.node(n));
            let into_child = pn.branch != nn.branch && nn.arc_mm <= 1e-9;
            if into_child && d <= hi && g.depth_mm(p) >= lo - 1.0 {
                return true;
            }
            n = p;
        }
        false
    }

    /// The route point `distance_mm` beyond the tip's node towards the target.
    fn point_ahead(&self, view: &PrivilegedView<'_>, distance_mm: f64) -> Point3<f64> {
        let g = view.graph;
        let want = g.depth_mm(view.wire_node) + distance_mm;
        let mut n = view.target;
        while let Some(p) = g.proximal(n) {
            if g.depth_mm(p) < want {
                break;
            }
            n = p;
        }
        g.node(n).point_mm
    }
}
