//! The two-device simulator: actuation, the shared coaxial node set, substeps and outputs.
//!
//! Both devices lie on one spatial curve from the entry point (the sheath) to the leading tip:
//! the wire runs inside the catheter with 0.29 mm radial clearance, which the model neglects, as
//! SOFA BeamAdapter does. The curve is discretised at arc lengths `s` from the entry (graded:
//! fine near both tips, coarse along the shaft, exact nodes at both tips). At every node the
//! stiffness is the sum of the devices present, the rest curvature their stiffness-weighted mean
//! (each device's tip bend rotated by its own proximal rotation), and the wall sees the outer
//! device. Material not yet inserted is not simulated (it is parked outside the entry, along the
//! entry line). Each substep moves the proximal ends, maps the previous shape onto the new grid
//! (each node's anchor is where its material was) and solves one incremental potential.

use crate::device::{DeviceId, DeviceSet};
use crate::lumen::{
    Entry, Lumen, LumenHint, LumenHit, guarded_query, path_inside, regrid_hit, rod_neighbours,
};
use crate::rod::{
    MIN_ALLOWANCE_MM, RodProblem, RodSolver, SolveStatus, SolverParams, allowance, stretch_force,
};
use crate::v3::V3;
use serde::{Deserialize, Serialize};

/// Proximal command for one device during one control step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DeviceAction {
    /// Translation speed, mm/s (positive advances).
    pub translation_mm_s: f64,
    /// Rotation speed, deg/s (positive turns the tip bend from the frame's first axis towards its
    /// second, right-handed about the insertion direction).
    pub rotation_deg_s: f64,
}

/// Commands for both devices during one control step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Action {
    /// Guidewire command.
    pub guidewire: DeviceAction,
    /// Catheter command.
    pub catheter: DeviceAction,
}

impl Action {
    /// The command from four speeds in the agents' order: wire mm/s, wire deg/s, catheter
    /// mm/s, catheter deg/s.
    pub fn from_speeds(v: [f64; 4]) -> Self {
        Self {
            guidewire: DeviceAction {
                translation_mm_s: v[0],
                rotation_deg_s: v[1],
            },
            catheter: DeviceAction {
                translation_mm_s: v[2],
                rotation_deg_s: v[3],
            },
        }
    }

    /// Command of one device.
    pub fn get(&self, id: DeviceId) -> DeviceAction {
        match id {
            DeviceId::Guidewire => self.guidewire,
            DeviceId::Catheter => self.catheter,
        }
    }
}

/// Simulator settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimParams {
    /// Control step, s (the study's 7.5 Hz image rate).
    pub control_dt_s: f64,
    /// Physics substeps per control step.
    pub substeps: u32,
    /// Translation speed limit, mm/s (commands are clipped).
    pub max_translation_mm_s: f64,
    /// Rotation speed limit, deg/s (commands are clipped).
    pub max_rotation_deg_s: f64,
    /// Coulomb friction coefficient between the outer device and the wall.
    pub friction_coefficient: f64,
    /// Regulariser (the `m/h^2` inertia-like term) per node, N/mm.
    pub regulariser_n_per_mm: f64,
    /// Upper bound on any node spacing, mm.
    pub max_spacing_mm: f64,
    /// Nodes penetrating more than this after a solve are projected back, mm.
    pub projection_threshold_mm: f64,
    /// Rod solver settings.
    pub solver: SolverParams,
    /// Axial force each device's drive can transmit before the device slips in it, N
    /// (guidewire, catheter); 0 (the default) or not finite turns slipping off
    /// ([`STUDY_ROBOT_GRIP_N`] models the study robot). A substep that would push
    /// (or pull) a device against more than its grip is solved again with that device held
    /// where it was: the drive's rollers slip instead of stuffing in length the solve cannot
    /// place (crate README, "Drive slip").
    pub drive_grip_n: [f64; 2],
    /// With a compliant wall, how many times a substep whose solve does not converge may be
    /// split in two and solved again from the state before it (0: never; the rigid wall never
    /// splits, so its results stay bit for bit those of its lagged schedule). Crate README,
    /// "Split substeps".
    pub split_depth: u32,
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            control_dt_s: 1.0 / 7.5,
            substeps: 1,
            max_translation_mm_s: 40.0,
            max_rotation_deg_s: 180.0,
            friction_coefficient: 0.1,
            regulariser_n_per_mm: 2e-4,
            max_spacing_mm: 8.0,
            projection_threshold_mm: 0.05,
            solver: SolverParams::default(),
            drive_grip_n: [0.0; 2],
            split_depth: 2,
        }
    }
}

/// The study robot's drive grip of (guidewire, catheter), N: what [`SimParams::drive_grip_n`]
/// takes to model it (off by default; the crate README, "Drive slip", gives the sources and why
/// it is off).
pub const STUDY_ROBOT_GRIP_N: [f64; 2] = [GRIP_WIRE_N, GRIP_CATHETER_N];
const GRIP_WIRE_N: f64 = 2.0;
const GRIP_CATHETER_N: f64 = 4.0;

/// The complete mutable state (everything a replay needs; see [`Simulator::snapshot`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// Inserted length per device (guidewire, catheter), mm.
    pub insertion_mm: [f64; 2],
    /// Proximal rotation per device, rad (unbounded, accumulates).
    pub rotation_rad: [f64; 2],
    /// Arc length of each node from the entry, mm (ascending, first 0).
    pub arclength_mm: Vec<f64>,
    /// Node positions, mm.
    pub nodes: Vec<V3>,
    /// Lumen hint per node.
    pub hints: Vec<LumenHint>,
    /// Wall contact (normal) force per node at the end of the last substep, N (bounded by the
    /// rod's statics; see the crate README), and the normal force the next substep's friction is
    /// lagged from.
    pub contact_force_n: Vec<f64>,
    /// Control steps taken.
    pub steps: u64,
}

impl SimState {
    /// FNV-1a hash of every bit of the state (fixed field order): the determinism fingerprint.
    pub fn bit_hash(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |v: u64| {
            for b in v.to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for v in self.insertion_mm.iter().chain(&self.rotation_rad) {
            eat(v.to_bits());
        }
        eat(self.nodes.len() as u64);
        for (i, p) in self.nodes.iter().enumerate() {
            eat(self.arclength_mm[i].to_bits());
            eat(p.x.to_bits());
            eat(p.y.to_bits());
            eat(p.z.to_bits());
            eat(((self.hints[i].branch as u64) << 32) | self.hints[i].segment as u64);
            eat(self.contact_force_n[i].to_bits());
        }
        eat(self.steps);
        h
    }
}

/// A state that does not fit this simulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RestoreError {
    /// Per-node arrays of different lengths, or no entry node.
    #[error("inconsistent state: {0}")]
    Inconsistent(&'static str),
    /// A non-finite value.
    #[error("state contains non-finite values")]
    NonFinite,
}

/// Result of one control step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// Worst solver status over the substeps.
    pub status: SolveStatus,
    /// Newton iterations summed over the substeps.
    pub iterations: u32,
    /// Largest per-node wall contact force, N.
    pub max_contact_force_n: f64,
    /// Axial force the proximal ends exert at the entry, N (positive: pushing in).
    pub proximal_force_n: f64,
    /// Largest penetration of a node into the wall beyond what the wall allows (the lumen
    /// radius for a rigid wall, the radius plus its largest yield for a compliant one; outer
    /// device surface), mm.
    pub max_penetration_mm: f64,
    /// Largest radial yield of a compliant wall under a node (how far the outer device presses
    /// it out beyond the lumen radius, up to the wall's largest yield), mm.
    pub max_wall_displacement_mm: f64,
    /// Axial force each device's drive exerts, N (guidewire, catheter; positive: pushing in):
    /// the wire's is the axial force where it leaves the catheter (0 while it is inside it: a
    /// wire inside the catheter slides freely, wire-catheter friction is not modelled), the
    /// catheter's the rest of the force at the entry. Read from the solve's end state, so only
    /// as good as its convergence (a blocked tip's compression reaches the entry only once the
    /// solves converge).
    pub device_force_n: [f64; 2],
    /// Whether each device slipped in its drive during this step (held where it was in a
    /// substep because the drive would have had to push or pull harder than its grip).
    pub slipped: [bool; 2],
}

/// Buffers reused by every substep.
#[derive(Debug, Clone, Default)]
struct Work {
    grid: Vec<f64>,
    x: Vec<V3>,
    anchor: Vec<V3>,
    slip_anchor: Vec<V3>,
    hints: Vec<LumenHint>,
    rest_length: Vec<f64>,
    ei: Vec<f64>,
    turn: Vec<(f64, f64)>,
    reg: Vec<f64>,
    radius: Vec<f64>,
    friction: Vec<f64>,
    /// Contact force per solver node at the end of the solve (ghost first).
    contact: Vec<f64>,
    /// Length of rod per solver node, mm (ghost first).
    contact_length: Vec<f64>,
    solver: RodSolver,
    /// The state before a substep, for solving it again when a device slips.
    saved: SimState,
    /// The state before a substep at each split depth, for solving it again in halves.
    split_saved: Vec<SimState>,
}

/// The simulator. Pure: no I/O, clock, threads or global state; same inputs give the same bits.
#[derive(Debug, Clone)]
pub struct Simulator<L: Lumen> {
    lumen: L,
    devices: DeviceSet,
    params: SimParams,
    entry: Entry,
    frame_reference: V3,
    state: SimState,
    work: Work,
    last: StepReport,
    /// Whether any device has a finite positive grip (else slipping is never checked).
    grip_check: bool,
}

impl<L: Lumen> Simulator<L> {
    /// A simulator with both devices fully retracted (nothing inserted).
    pub fn new(lumen: L, devices: DeviceSet, params: SimParams) -> Simulator<L> {
        let entry = lumen.entry();
        // Rotation 0 bends the tip towards anterior (-y in LPS) where that is defined.
        let anterior = V3::new(0.0, -1.0, 0.0);
        let d = entry.direction;
        let frame_reference = (anterior - d * d.dot(anterior)).normalized_or(d.any_perpendicular());
        let state = SimState {
            insertion_mm: [0.0, 0.0],
            rotation_rad: [0.0, 0.0],
            arclength_mm: vec![0.0],
            nodes: vec![entry.point],
            hints: vec![entry.hint],
            contact_force_n: vec![0.0],
            steps: 0,
        };
        Simulator {
            lumen,
            devices,
            params,
            entry,
            frame_reference,
            state,
            work: Work::default(),
            grip_check: params
                .drive_grip_n
                .iter()
                .any(|g| *g > 0.0 && g.is_finite()),
            last: StepReport {
                status: SolveStatus::Converged,
                iterations: 0,
                max_contact_force_n: 0.0,
                proximal_force_n: 0.0,
                max_penetration_mm: 0.0,
                max_wall_displacement_mm: 0.0,
                device_force_n: [0.0; 2],
                slipped: [false; 2],
            },
        }
    }

    /// The lumen.
    pub fn lumen(&self) -> &L {
        &self.lumen
    }

    /// The devices.
    pub fn devices(&self) -> &DeviceSet {
        &self.devices
    }

    /// The settings.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The entry (insertion point and direction).
    pub fn entry(&self) -> Entry {
        self.entry
    }

    /// The current state (read-only).
    pub fn state(&self) -> &SimState {
        &self.state
    }

    /// Report of the last control step.
    pub fn last_report(&self) -> StepReport {
        self.last
    }

    /// A copy of the full state.
    pub fn snapshot(&self) -> SimState {
        self.state.clone()
    }

    /// Replaces the state by a snapshot (taken from a simulator with the same lumen, devices and
    /// settings). Continuing from it gives the same bits as continuing from where it was taken.
    pub fn restore(&mut self, state: &SimState) -> Result<(), RestoreError> {
        let n = state.nodes.len();
        if n == 0
            || state.arclength_mm.len() != n
            || state.hints.len() != n
            || state.contact_force_n.len() != n
        {
            return Err(RestoreError::Inconsistent(
                "per-node arrays must be non-empty and of equal length",
            ));
        }
        let finite = state
            .insertion_mm
            .iter()
            .chain(&state.rotation_rad)
            .chain(&state.arclength_mm)
            .chain(&state.contact_force_n)
            .all(|v| v.is_finite())
            && state.nodes.iter().all(|p| p.is_finite());
        if !finite {
            return Err(RestoreError::NonFinite);
        }
        self.state = state.clone();
        Ok(())
    }

    /// Node positions of the shared curve, entry first, leading tip last, mm.
    pub fn nodes(&self) -> &[V3] {
        &self.state.nodes
    }

    /// Inserted length of a device, mm.
    pub fn insertion_mm(&self, id: DeviceId) -> f64 {
        self.state.insertion_mm[id.index()]
    }

    /// Proximal rotation of a device, degrees.
    pub fn rotation_deg(&self, id: DeviceId) -> f64 {
        self.state.rotation_rad[id.index()].to_degrees()
    }

    /// Number of shared nodes that belong to a device (the entry node and every node up to its
    /// tip; the wire's nodes inside the catheter are shared with it).
    pub fn node_count(&self, id: DeviceId) -> usize {
        let l = self.state.insertion_mm[id.index()] + 1e-9;
        self.state.arclength_mm.partition_point(|&s| s <= l).max(1)
    }

    /// Node positions of one device, entry first, mm.
    pub fn device_nodes(&self, id: DeviceId) -> &[V3] {
        &self.state.nodes[..self.node_count(id)]
    }

    /// Wall contact force per shared node, N (the wall touches the outer device there).
    pub fn contact_forces_n(&self) -> &[f64] {
        &self.state.contact_force_n
    }

    /// Device that leads (its tip is more distal); the guidewire on a tie.
    pub fn leading_device(&self) -> DeviceId {
        if self.state.insertion_mm[1] > self.state.insertion_mm[0] {
            DeviceId::Catheter
        } else {
            DeviceId::Guidewire
        }
    }

    /// Point on the shared curve at arc length `s` from the entry (clamped), mm.
    pub fn point_at(&self, s: f64) -> V3 {
        curve_point(&self.state.arclength_mm, &self.state.nodes, &self.entry, s)
    }

    /// Tip position of a device, mm.
    pub fn tip_position(&self, id: DeviceId) -> V3 {
        self.point_at(self.state.insertion_mm[id.index()])
    }

    /// Unit tip direction of a device (the entry direction while nothing is inserted).
    pub fn tip_direction(&self, id: DeviceId) -> V3 {
        let l = self.state.insertion_mm[id.index()];
        let a = self.point_at((l - 1.0).max(0.0));
        let b = self.point_at(l);
        (b - a).normalized_or(self.entry.direction)
    }

    /// The study's tracking points: the leading tip and the points 2 mm and 4 mm behind it along
    /// the leading device (clamped at the entry), mm.
    pub fn tracking_points(&self) -> [V3; 3] {
        let l = self.state.insertion_mm[self.leading_device().index()];
        [
            self.point_at(l),
            self.point_at((l - 2.0).max(0.0)),
            self.point_at((l - 4.0).max(0.0)),
        ]
    }

    /// Where `p` (a point on the leading device, e.g. its tip) lies relative to the vessel: with
    /// the compliant wall's yield taken out. A device pressing a compliant wall outwards sits up
    /// to the wall's largest yield beyond the lumen radius; relative to the deformed vessel it is
    /// at the wall, so this moves it radially back onto the undeformed lumen (radius minus the
    /// device's). Points inside the lumen, and every point of a rigid wall, are returned as they
    /// are. Uses the leading tip's lumen hint.
    pub fn vessel_position(&self, p: V3) -> V3 {
        let hint = self.state.hints.last().copied().unwrap_or(self.entry.hint);
        let hit = self.lumen.query(p, hint);
        if !hit.radius_mm.is_finite()
            || !self
                .devices
                .wall
                .get(self.lumen.wall_class(hit.hint))
                .is_compliant()
        {
            return p;
        }
        let lead = self.devices.get(self.leading_device());
        let soft = (hit.radius_mm - lead.outer_radius_mm()).max(MIN_ALLOWANCE_MM);
        let w = p - hit.center;
        let radial = w - hit.tangent * hit.tangent.dot(w);
        let d = radial.norm();
        if d > soft {
            p - radial * (1.0 - soft / d)
        } else {
            p
        }
    }

    /// Advances one control step: clips the commands, moves the proximal ends over
    /// `substeps` physics substeps and solves each.
    pub fn step(&mut self, action: &Action) -> StepReport {
        let p = self.params;
        let dt = if p.control_dt_s.is_finite() && p.control_dt_s > 0.0 {
            p.control_dt_s
        } else {
            1.0 / 7.5
        };
        let n_sub = p.substeps.max(1);
        let mut target_ins = [0.0; 2];
        let mut rot_inc = [0.0; 2];
        for id in DeviceId::ALL {
            let a = action.get(id);
            let v = clip(a.translation_mm_s, p.max_translation_mm_s);
            let w = clip(a.rotation_deg_s, p.max_rotation_deg_s);
            let len = self.devices.get(id).length_mm;
            target_ins[id.index()] = (self.state.insertion_mm[id.index()] + v * dt).clamp(0.0, len);
            rot_inc[id.index()] = w.to_radians() * dt / n_sub as f64;
        }
        let start = self.state.insertion_mm;
        let mut report = StepReport {
            status: SolveStatus::Converged,
            iterations: 0,
            max_contact_force_n: 0.0,
            proximal_force_n: 0.0,
            max_penetration_mm: 0.0,
            max_wall_displacement_mm: 0.0,
            device_force_n: [0.0; 2],
            slipped: [false; 2],
        };
        // Insertion a device has lost to slipping in this step (subtracted from the planned
        // path, so that without slip the insertions are bit for bit what they always were).
        let mut lost = [0.0f64; 2];
        for k in 1..=n_sub {
            let f = k as f64 / n_sub as f64;
            let planned = [
                start[0] + (target_ins[0] - start[0]) * f,
                start[1] + (target_ins[1] - start[1]) * f,
            ];
            let ins = [planned[0] - lost[0], planned[1] - lost[1]];
            let rot = [
                self.state.rotation_rad[0] + rot_inc[0],
                self.state.rotation_rad[1] + rot_inc[1],
            ];
            let r = self.split_substep(ins, rot, &mut lost, &mut report.slipped, 0);
            if r.status.severity() > report.status.severity() {
                report.status = r.status;
            }
            report.iterations += r.iterations;
            report.max_contact_force_n = r.max_contact_force_n;
            report.proximal_force_n = r.proximal_force_n;
            report.device_force_n = r.device_force_n;
            report.max_penetration_mm = report.max_penetration_mm.max(r.max_penetration_mm);
            report.max_wall_displacement_mm = report
                .max_wall_displacement_mm
                .max(r.max_wall_displacement_mm);
        }
        self.state.steps += 1;
        self.last = report;
        report
    }

    /// One substep to `(ins, rot)` with the drives' grip applied; with a compliant wall, a
    /// substep whose solve does not converge (capped or `Recovered`) is solved again from the
    /// state before it as two half substeps, up to [`SimParams::split_depth`] times over
    /// (crate README, "Split substeps"): a smaller move lets the walls frozen after the
    /// solve's first iterations match where the nodes end, so the reported forces are those of
    /// an equilibrium instead of a capped iterate's.
    fn split_substep(
        &mut self,
        ins: [f64; 2],
        rot: [f64; 2],
        lost: &mut [f64; 2],
        slipped: &mut [bool; 2],
        depth: u32,
    ) -> StepReport {
        let split = depth < self.params.split_depth && self.devices.wall.is_compliant();
        if !split {
            return self.grip_substep(ins, rot, lost, slipped);
        }
        let d = depth as usize;
        if self.work.split_saved.len() <= d {
            self.work.split_saved.resize_with(d + 1, SimState::default);
        }
        self.work.split_saved[d].clone_from(&self.state);
        let lost_before = *lost;
        let slipped_before = *slipped;
        let first = self.grip_substep(ins, rot, lost, slipped);
        if first.status == SolveStatus::Converged {
            return first;
        }
        std::mem::swap(&mut self.state, &mut self.work.split_saved[d]);
        *lost = lost_before;
        *slipped = slipped_before;
        let before_ins = self.state.insertion_mm;
        let before_rot = self.state.rotation_rad;
        let half = |a: [f64; 2], b: [f64; 2]| [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
        let lost_start = *lost;
        let a = self.split_substep(
            half(before_ins, ins),
            half(before_rot, rot),
            lost,
            slipped,
            depth + 1,
        );
        // What the first half lost to slipping comes off the second half's target too.
        let target = [
            ins[0] - (lost[0] - lost_start[0]),
            ins[1] - (lost[1] - lost_start[1]),
        ];
        let mut b = self.split_substep(target, rot, lost, slipped, depth + 1);
        if a.status.severity() > b.status.severity() {
            b.status = a.status;
        }
        b.iterations += a.iterations + first.iterations;
        b.max_penetration_mm = b.max_penetration_mm.max(a.max_penetration_mm);
        b.max_wall_displacement_mm = b.max_wall_displacement_mm.max(a.max_wall_displacement_mm);
        b
    }

    /// One substep to `(ins, rot)`; a device whose drive would have to push or pull harder
    /// than its grip is held where it was and the substep solved again without its move.
    fn grip_substep(
        &mut self,
        ins: [f64; 2],
        rot: [f64; 2],
        lost: &mut [f64; 2],
        slipped: &mut [bool; 2],
    ) -> StepReport {
        let p = self.params;
        let before = self.state.insertion_mm;
        let grip = p.drive_grip_n;
        let slips = |r: &StepReport, d: usize| {
            let g = grip[d];
            let moved = ins[d] - before[d];
            g > 0.0
                && g.is_finite()
                && ((moved > 0.0 && r.device_force_n[d] > g)
                    || (moved < 0.0 && r.device_force_n[d] < -g))
        };
        if self.grip_check {
            self.work.saved.clone_from(&self.state);
        }
        let mut r = self.substep(ins, rot, true);
        if self.grip_check && (slips(&r, 0) || slips(&r, 1)) {
            // The drive cannot transmit that force: the device stays where it was in its
            // drive (its rollers slip) and the substep is solved again without its move.
            let held = [slips(&r, 0), slips(&r, 1)];
            let mut ins = ins;
            for d in 0..2 {
                if held[d] {
                    lost[d] += ins[d] - before[d];
                    ins[d] = before[d];
                    slipped[d] = true;
                }
            }
            let iterations = r.iterations;
            self.state.clone_from(&self.work.saved);
            r = self.substep(ins, rot, true);
            r.iterations += iterations;
        }
        r
    }

    /// Places both devices along `path` (a polyline starting at the entry, e.g. a centerline
    /// route) with the given inserted lengths and rotations, then relaxes the shape with one
    /// frictionless solve. This makes start states (e.g. both devices in the carotid) without
    /// stepping there.
    pub fn place_along(
        &mut self,
        path: &[V3],
        insertion_mm: [f64; 2],
        rotation_deg: [f64; 2],
    ) -> StepReport {
        let ins = [
            insertion_mm[0].clamp(0.0, self.devices.guidewire.length_mm),
            insertion_mm[1].clamp(0.0, self.devices.catheter.length_mm),
        ];
        let rot = [rotation_deg[0].to_radians(), rotation_deg[1].to_radians()];
        // Build the grid and put nodes on the path.
        let mut grid = Vec::new();
        build_grid(&self.devices, &self.params, ins, &mut grid);
        let mut cum = vec![0.0; path.len().max(1)];
        for i in 1..path.len() {
            cum[i] = cum[i - 1] + (path[i] - path[i - 1]).norm();
        }
        let mut nodes = Vec::with_capacity(grid.len());
        for &s in &grid {
            nodes.push(if path.len() < 2 {
                self.entry.point + self.entry.direction * s
            } else {
                curve_point_raw(&cum, path, s)
            });
        }
        let mut hints = Vec::with_capacity(grid.len());
        let mut h = self.entry.hint;
        for &x in &nodes {
            h = self.lumen.query(x, h).hint;
            hints.push(h);
        }
        self.state.insertion_mm = ins;
        self.state.rotation_rad = rot;
        self.state.contact_force_n = vec![0.0; grid.len()];
        self.state.arclength_mm = grid;
        self.state.nodes = nodes;
        self.state.hints = hints;
        let r = self.substep(ins, rot, false);
        self.last = r;
        r
    }

    /// One physics substep to the given proximal state.
    fn substep(&mut self, ins: [f64; 2], rot: [f64; 2], friction: bool) -> StepReport {
        let p = self.params;
        let old_ins = self.state.insertion_mm;
        let delta = [ins[0] - old_ins[0], ins[1] - old_ins[1]];
        let w = &mut self.work;
        build_grid(&self.devices, &p, ins, &mut w.grid);
        let m = w.grid.len();
        let n = m + 1; // ghost node first
        let first_len = if m >= 2 { w.grid[1] - w.grid[0] } else { 1.0 };
        let (old_s, old_x, old_h, old_f) = (
            &self.state.arclength_mm,
            &self.state.nodes,
            &self.state.hints,
            &self.state.contact_force_n,
        );
        w.x.clear();
        w.anchor.clear();
        w.slip_anchor.clear();
        w.hints.clear();
        w.reg.clear();
        w.radius.clear();
        w.friction.clear();
        // A very short ghost edge behind the entry clamps the direction there and makes the clamp
        // vertex's bending cell [0, l/2], so the clamp sits exactly at the entry node.
        let ghost_len = 1e-3 * first_len;
        let ghost = self.entry.point - self.entry.direction * ghost_len;
        w.x.push(ghost);
        w.anchor.push(ghost);
        w.slip_anchor.push(ghost);
        w.hints.push(self.entry.hint);
        w.reg.push(0.0);
        w.radius.push(0.0);
        w.friction.push(0.0);
        let mu = if friction {
            p.friction_coefficient.max(0.0)
        } else {
            0.0
        };
        for k in 0..m {
            let s = w.grid[k];
            let outer = if ins[1] + 1e-9 >= s && ins[1] > 0.0 {
                1
            } else {
                0
            };
            let sa = s - delta[outer];
            w.slip_anchor
                .push(curve_point(old_s, old_x, &self.entry, sa));
            w.x.push(if k == 0 {
                self.entry.point
            } else {
                curve_point(old_s, old_x, &self.entry, s)
            });
            let j = nearest_index(old_s, s);
            w.hints.push(old_h[j]);
            w.reg.push(p.regulariser_n_per_mm.max(0.0));
            w.radius
                .push(self.devices.get(DeviceId::ALL[outer]).outer_radius_mm());
            w.friction.push(mu * interpolate(old_s, old_f, sa));
        }
        // Edges and vertex properties.
        w.rest_length.clear();
        w.rest_length.push(ghost_len);
        for k in 1..m {
            w.rest_length.push(w.grid[k] - w.grid[k - 1]);
        }
        w.ei.clear();
        w.turn.clear();
        w.ei.push(0.0);
        w.turn.push((0.0, 0.0));
        for k in 0..m {
            let s = w.grid[k];
            let lo = if k == 0 {
                0.0
            } else {
                w.grid[k] - w.grid[k - 1]
            };
            let hi = if k + 1 < m {
                w.grid[k + 1] - w.grid[k]
            } else {
                0.0
            };
            let (mut ei, mut a, mut b) = (0.0, 0.0, 0.0);
            let mut parts = [(0.0, 0.0); 2];
            for id in DeviceId::ALL {
                let l = ins[id.index()];
                if l + 1e-9 < s || l <= 0.0 {
                    continue;
                }
                let dev = self.devices.get(id);
                let e = dev.bending_stiffness_at(l - s);
                let theta = dev.rest_turn_between(l - s - 0.5 * hi, l - s + 0.5 * lo);
                parts[id.index()] = (e, theta);
                ei += e;
            }
            if ei > 0.0 {
                for id in DeviceId::ALL {
                    let (e, theta) = parts[id.index()];
                    let wgt = e / ei;
                    let phi = rot[id.index()];
                    a += wgt * theta * phi.cos();
                    b += wgt * theta * phi.sin();
                }
            }
            // The last node (the leading tip) is a free end: no bending term.
            w.ei.push(if k + 1 < m { ei } else { 0.0 });
            w.turn.push((a, b));
        }
        // Project the initial guess into the lumen (new material beyond the old tip may start
        // outside) so that the first lagged cylinders are meaningful. A compliant wall keeps the
        // yield the previous equilibrium pressed into it: projecting into the nominal lumen
        // instead undid it at every substep, and the solves then needed ~16 Newton iterations
        // where the rigid wall's take ~10.
        // A compliant wall's solves linearise the lumen with the balls at segment joints
        // (`CompliantSolve`); the projections around them measure against the same wall.
        let joined = self.devices.wall.is_compliant();
        let query = |lumen: &L, x: V3, hint| {
            if joined {
                lumen.query_joined(x, hint)
            } else {
                lumen.query(x, hint)
            }
        };
        // New material beyond the old tip is guessed along the old tip's direction, up to a
        // substep's advance (5.3 mm at full speed) beyond it: past a vessel's closed end that
        // guess lies outside every lumen, and only the local search from the old tip's piece
        // keeps it in that vessel (README, "Tunnelled nodes").
        let old_tip = old_s.last().copied().unwrap_or(0.0);
        for i in 2..n {
            let hit = if w.grid[i - 1] > old_tip + 1e-9 {
                new_material_hit(
                    &self.lumen,
                    &self.devices.wall,
                    joined,
                    (w.x[i - 1], w.hints[i - 1]),
                    w.x[i],
                    w.hints[i],
                )
            } else {
                // Old material lies on the old rod, which its solve accepted; its hint is the
                // nearest old node's, a guess, so a change of vessel here is not tested as a
                // move (testing it, rule 4, kept a node at patient-07's iliac bifurcation in the
                // left common iliac between the right one and the aorta: 17 N under the expert)
                // but the edge to its predecessor is (rule 5, README "Tunnelled nodes").
                let hit = query(&self.lumen, w.x[i], w.hints[i]);
                let j = nearest_index(old_s, w.grid[i - 1]);
                let around = &old_h[j.saturating_sub(1)..(j + 2).min(old_h.len())];
                regrid_hit(
                    &self.lumen,
                    &self.devices.wall,
                    (w.x[i - 1], w.hints[i - 1]),
                    (w.x[i], hit),
                    around,
                    joined,
                )
            };
            w.hints[i] = hit.hint;
            if hit.radius_mm.is_finite() {
                let (_, allowed) = allowance(&self.lumen, &self.devices.wall, &hit, w.radius[i]);
                let r = w.x[i] - hit.center;
                let d = r.norm();
                let inner = (allowed - 0.5 * p.solver.barrier_distance_mm).max(0.5 * allowed);
                if d > inner {
                    w.x[i] = hit.center + r * (inner / d);
                }
            }
        }
        // Length of rod each node stands for (the compliant wall's stiffness is per mm of it).
        w.contact_length.clear();
        w.contact_length.extend([0.0, 0.0]);
        for k in 1..m {
            let lo = w.grid[k] - w.grid[k - 1];
            let hi = if k + 1 < m {
                w.grid[k + 1] - w.grid[k]
            } else {
                0.0
            };
            w.contact_length.push(0.5 * (lo + hi));
        }
        let guess_backup: Vec<V3> = w.x.clone();
        // The regulariser is anchored at the (projected) initial guess: the old curve at the same
        // arc length. It damps lateral jumps without dragging material along the path; the
        // friction slip is measured from the material's old position (`slip_anchor`).
        w.anchor.clear();
        w.anchor.extend_from_slice(&w.x);
        let problem = RodProblem {
            fixed: 2.min(n),
            rest_length: &w.rest_length,
            bending_stiffness: &w.ei,
            rest_turn: &w.turn,
            frame_reference: self.frame_reference,
            anchor: &w.anchor,
            friction_anchor: &w.slip_anchor,
            regulariser: &w.reg,
            device_radius: &w.radius,
            friction_force: &w.friction,
            external_force: &[],
            contact_length: &w.contact_length,
            wall: &self.devices.wall,
            params: &p.solver,
        };
        let mut info = w
            .solver
            .solve(&problem, &self.lumen, &mut w.x, &mut w.hints);
        if w.x.iter().any(|v| !v.is_finite()) {
            w.x.copy_from_slice(&guess_backup);
            info.status = SolveStatus::Recovered;
        }
        // Per node: the contact force on the cylinders the solver balanced (bounded; also the
        // next substep's friction normal force, see `RodSolver::contact_forces`).
        w.contact.clear();
        w.contact.resize(n, 0.0);
        w.solver.contact_forces(&problem, &w.x, &mut w.contact);
        // Final contact evaluation and containment guarantee.
        let mut forces = vec![0.0; m];
        let mut max_force = 0.0f64;
        let mut max_pen = 0.0f64;
        let mut max_yield = 0.0f64;
        for i in 2..n {
            // Local search only, as inside the solve, and no change of vessel through a wall
            // since the solve's last query of the node (README, "Tunnelled nodes").
            let from = w.solver.last_query_point(i).unwrap_or(w.x[i]);
            let hit = guarded_query(
                &self.lumen,
                &self.devices.wall,
                (from, w.hints[i]),
                w.x[i],
                rod_neighbours(&w.x, &w.hints, i),
                joined,
            );
            w.hints[i] = hit.hint;
            if !hit.radius_mm.is_finite() {
                continue;
            }
            // Nodes may press a compliant wall out to its largest yield; beyond it the wall is
            // hard, as a rigid wall is at the lumen radius.
            let (soft, allowed) = allowance(&self.lumen, &self.devices.wall, &hit, w.radius[i]);
            let r = w.x[i] - hit.center;
            let d = r.norm();
            max_yield = max_yield.max((d - soft).min(allowed - soft));
            let mut pen = d - allowed;
            if pen > p.projection_threshold_mm {
                w.x[i] =
                    hit.center + r * ((allowed - 0.25 * p.projection_threshold_mm).max(0.0) / d);
                info.status = SolveStatus::Recovered;
                pen = (w.x[i] - hit.center).norm() - allowed;
            }
            let f = w.contact[i];
            forces[i - 1] = f;

            max_force = max_force.max(f);
            max_pen = max_pen.max(pen.max(0.0));
        }
        // Proximal axial force from the compression of the first free edge.
        let compression = |e: usize| {
            let l = w.rest_length[e];
            -stretch_force(&problem, e, (w.x[e + 1] - w.x[e]).norm() - l)
        };
        let proximal = if n >= 3 { compression(1) } else { 0.0 };
        // What each drive pushes with, at equilibrium: the wire's is the compression of its first
        // edge beyond the catheter tip (the grid has an exact node there) when it leads, else 0
        // (inside the catheter it slides freely; wire-catheter friction is not modelled); the
        // catheter's is the rest of the compression at the entry. Not a wider measure over the
        // device's edges: a strain of 0.1 % in one stiff edge is already 2 N, so solves that stop
        // early, or a probing tip against a wall, would read more than the grip and slip the
        // drive in normal navigation (the measures tried: README, "Drive slip").
        let wire = if ins[0] > ins[1] + 1e-9 && ins[1] > 0.0 {
            let k = w.grid.partition_point(|&s| s < ins[1] - 1e-9);
            // Grid node k is w.x[k + 1] (ghost first); its distal edge is edge k + 1.
            if k + 2 < n { compression(k + 1) } else { 0.0 }
        } else if ins[1] <= 0.0 {
            proximal
        } else {
            0.0
        };
        let catheter = proximal - wire;
        self.state.insertion_mm = ins;
        self.state.rotation_rad = rot;
        self.state.arclength_mm.clear();
        self.state.arclength_mm.extend_from_slice(&w.grid);
        self.state.nodes.clear();
        self.state.nodes.extend_from_slice(&w.x[1..]);
        self.state.hints.clear();
        self.state.hints.extend_from_slice(&w.hints[1..]);
        self.state.contact_force_n = forces;
        StepReport {
            status: info.status,
            iterations: info.iterations,
            max_contact_force_n: max_force,
            proximal_force_n: proximal,
            max_penetration_mm: max_pen,
            max_wall_displacement_mm: max_yield.max(0.0),
            device_force_n: [wire, catheter],
            slipped: [false; 2],
        }
    }
}

fn clip(v: f64, limit: f64) -> f64 {
    if !v.is_finite() {
        return 0.0;
    }
    v.clamp(-limit.abs(), limit.abs())
}

/// Builds the arc-length grid for the given insertions: descending from the leading tip with
/// the finest spacing any device asks for at that point, an exact node at the trailing tip,
/// and 0 (the entry) last; stored ascending.
fn build_grid(devices: &DeviceSet, p: &SimParams, ins: [f64; 2], grid: &mut Vec<f64>) {
    grid.clear();
    let lead = ins[0].max(ins[1]);
    let other = ins[0].min(ins[1]);
    let spacing = |s: f64| -> f64 {
        let mut h = p.max_spacing_mm.max(0.5);
        for id in DeviceId::ALL {
            let l = ins[id.index()];
            if l > 0.0 {
                h = h.min(devices.get(id).spacing_at(l - s));
            }
        }
        h
    };
    if lead <= 0.0 {
        grid.push(0.0);
        return;
    }
    let mut s = lead;
    grid.push(s);
    let mut other_done = other <= 0.0 || lead - other < 1e-9;
    while s > 0.0 {
        let h = spacing(s);
        let mut next = s - h;
        if !other_done && other > next - 1e-12 {
            if s - other > 0.3 * h && other - next > 0.3 * h {
                next = other;
            }
            other_done = true;
        }
        if next < 0.3 * h {
            grid.push(0.0);
            break;
        }
        grid.push(next);
        s = next;
    }
    grid.reverse();
}

fn nearest_index(s: &[f64], v: f64) -> usize {
    let k = s.partition_point(|&x| x < v);
    if k == 0 {
        0
    } else if k >= s.len() {
        s.len() - 1
    } else if v - s[k - 1] <= s[k] - v {
        k - 1
    } else {
        k
    }
}

fn interpolate(s: &[f64], f: &[f64], v: f64) -> f64 {
    if s.len() == 1 || v <= s[0] {
        return if v < s[0] { 0.0 } else { f[0] };
    }
    let k = s.partition_point(|&x| x < v);
    if k >= s.len() {
        return f[s.len() - 1];
    }
    let t = (v - s[k - 1]) / (s[k] - s[k - 1]);
    f[k - 1] + (f[k] - f[k - 1]) * t
}

/// Point at arc length `v` on the polyline `(s, x)` that starts at the entry: before the entry
/// along the entry line, beyond the last node straight along the last edge.
fn curve_point(s: &[f64], x: &[V3], entry: &Entry, v: f64) -> V3 {
    if v <= 0.0 || s.len() < 2 {
        if s.len() < 2 && v > 0.0 {
            return entry.point + entry.direction * v;
        }
        return entry.point + entry.direction * v;
    }
    let last = s.len() - 1;
    if v >= s[last] {
        let t = (x[last] - x[last - 1]).normalized_or(entry.direction);
        return x[last] + t * (v - s[last]);
    }
    let k = s.partition_point(|&a| a < v).max(1);
    let t = (v - s[k - 1]) / (s[k] - s[k - 1]);
    x[k - 1].lerp(x[k], t)
}

fn curve_point_raw(cum: &[f64], path: &[V3], v: f64) -> V3 {
    let last = cum.len() - 1;
    if v <= 0.0 {
        return path[0];
    }
    if v >= cum[last] {
        let t = (path[last] - path[last - 1]).normalized_or(V3::new(0.0, 0.0, 1.0));
        return path[last] + t * (v - cum[last]);
    }
    let k = cum.partition_point(|&a| a < v).max(1);
    let den = cum[k] - cum[k - 1];
    let t = if den > 0.0 {
        (v - cum[k - 1]) / den
    } else {
        0.0
    };
    path[k - 1].lerp(path[k], t)
}

/// The piece for a node of new material at `x` (hint `hint`: the old tip's), its neighbour
/// towards the entry at `prev`: the local search's piece, or the whole network's best piece
/// where the local one leaves `x` more than 2 mm outside and the straight path from the
/// neighbour to `x` stays inside the lumen. A path through the wall between two vessels (wire
/// pushed past the closed end of an internal carotid into the external carotid beside it) is a
/// tunnel the barrier would then hold (README, "Tunnelled nodes").
fn new_material_hit<L: Lumen>(
    lumen: &L,
    wall: &crate::WallModel,
    joined: bool,
    prev: (V3, LumenHint),
    x: V3,
    hint: LumenHint,
) -> LumenHit {
    let local = lumen.query_local(x, hint, joined);
    if local.clearance(x) >= -2.0 {
        return local;
    }
    let any = if joined {
        lumen.query_joined(x, hint)
    } else {
        lumen.query(x, hint)
    };
    if any.hint == local.hint || !path_inside(lumen, wall, prev, (x, any.hint)) {
        return local;
    }
    any
}
