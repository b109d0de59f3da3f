//! The safety filter: the device speeds closest to the agent's that the robot may execute.
//!
//! Each control tick solves
//!
//! ```text
//! minimise   |v - v_policy|^2                       over v = the four device speeds
//! subject to |v_i|                  <= v_max_i       speed limit
//!            |v_i - v_prev_i|       <= a_max_i dt    acceleration limit
//!            min_i <= p_i + v_i dt  <= max_i         soft limits (robot axes, device lengths)
//!            gap(p + v dt)          >= gap_min       carriages on the shared lead screw
//!            operator-mode bounds                    e.g. retract only: translations <= 0
//! ```
//!
//! with clarabel. Everything but the gap is a per-axis bound, so the feasible set is a box cut
//! by one coupled half-space `v_wire - v_catheter <= g` (the wire carriage sits behind the
//! catheter carriage: advancing the wire faster than the catheter closes the gap). Feasibility
//! is decided before the solve, exactly, so an infeasible tick says which constraint made it
//! so; it is then held (all speeds zero), which is the robot's defined safe state for this
//! case. A command that already satisfies every constraint passes unchanged without a solve
//! (the unique minimiser is the command itself), which is the common case.
//!
//! The solver is built once with the constraint matrix fixed and only `q` and `b` change per
//! tick (clarabel's data updating), so a tick factors a 13 x 13 KKT system and allocates only
//! what clarabel allocates inside `solve`.

// Per-axis loops index several parallel arrays (bounds, families, speeds) by the axis.
#![allow(clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use gcode::RobotModel;

use crate::scaling::ACTION_DIM;

/// Constraint families, as bits of [`Binding`].
pub mod family {
    /// The speed limit.
    pub const SPEED: u8 = 1;
    /// The acceleration limit.
    pub const ACCELERATION: u8 = 2;
    /// A soft position limit (axis travel or device length).
    pub const POSITION: u8 = 4;
    /// The carriages' minimum gap.
    pub const GAP: u8 = 8;
    /// The operator mode's bound.
    pub const OPERATOR: u8 = 16;
    /// The stall guard's bound (no translation may advance: [`crate::stall`]).
    pub const STALL: u8 = 32;
}

/// Which constraint families were active at the filtered command (bit set of [`family`]).
pub type Binding = u8;

/// The limits the filter enforces, per axis in [`gcode::Axis::ALL`] order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    /// Speed limit (mm/s or deg/s).
    pub max_speed: [f64; ACTION_DIM],
    /// Acceleration limit (mm/s^2 or deg/s^2).
    pub max_acceleration: [f64; ACTION_DIM],
    /// Lower soft limit of the axis position (mm or deg).
    pub min_position: [f64; ACTION_DIM],
    /// Upper soft limit of the axis position (mm or deg).
    pub max_position: [f64; ACTION_DIM],
    /// Screw coordinates of the wire and catheter translation axes' zeros, mm.
    pub screw_origin_mm: [f64; 2],
    /// Minimum gap between the carriages, mm.
    pub min_carriage_gap_mm: f64,
}

impl SafetyLimits {
    /// The robot model's limits, with speeds capped by `max_speed` (the action scale's full
    /// scale) and insertion capped by the devices' usable lengths `[guidewire, catheter]` (mm):
    /// a carriage never pushes more device than there is.
    pub fn from_robot(
        robot: &RobotModel,
        max_speed: [f64; ACTION_DIM],
        device_length_mm: [f64; 2],
    ) -> Self {
        let mut l = SafetyLimits {
            max_speed,
            max_acceleration: [0.0; ACTION_DIM],
            min_position: [0.0; ACTION_DIM],
            max_position: [0.0; ACTION_DIM],
            screw_origin_mm: [robot.axes[0].screw_origin_mm, robot.axes[2].screw_origin_mm],
            min_carriage_gap_mm: robot.min_carriage_gap_mm,
        };
        for (i, axis) in robot.axes.iter().enumerate() {
            l.max_speed[i] = l.max_speed[i].min(axis.max_speed_per_s);
            l.max_acceleration[i] = axis.max_acceleration_per_s2;
            l.min_position[i] = axis.min;
            l.max_position[i] = axis.max;
        }
        l.max_position[0] = l.max_position[0].min(l.min_position[0] + device_length_mm[0]);
        l.max_position[2] = l.max_position[2].min(l.min_position[2] + device_length_mm[1]);
        l
    }

    /// Checks that every limit is finite and ordered; names the first that is not.
    pub fn validate(&self) -> Result<(), InvalidLimit> {
        for (i, &axis) in gcode::Axis::ALL.iter().enumerate().take(ACTION_DIM) {
            let value = self.max_speed[i];
            if !(value.is_finite() && value >= 0.0) {
                return Err(InvalidLimit::MaxSpeed { axis, value });
            }
            let value = self.max_acceleration[i];
            if !(value.is_finite() && value > 0.0) {
                return Err(InvalidLimit::MaxAcceleration { axis, value });
            }
            let (min, max) = (self.min_position[i], self.max_position[i]);
            if !(min.is_finite() && max.is_finite() && min <= max) {
                return Err(InvalidLimit::SoftLimits { axis, min, max });
            }
        }
        let gap = self.min_carriage_gap_mm;
        if !(gap.is_finite() && gap >= 0.0) {
            return Err(InvalidLimit::CarriageGap { value: gap });
        }
        if !self.screw_origin_mm.iter().all(|v| v.is_finite()) {
            return Err(InvalidLimit::ScrewOrigin {
                values: self.screw_origin_mm,
            });
        }
        Ok(())
    }
}

/// A safety limit that is not a finite, ordered number ([`SafetyLimits::validate`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InvalidLimit {
    /// An axis's speed limit is negative or not finite.
    #[error("{}: max speed {value} is not >= 0", .axis.name())]
    MaxSpeed {
        /// The axis.
        axis: gcode::Axis,
        /// Its limit (mm/s or deg/s).
        value: f64,
    },
    /// An axis's acceleration limit is not positive or not finite.
    #[error("{}: max acceleration {value} is not > 0", .axis.name())]
    MaxAcceleration {
        /// The axis.
        axis: gcode::Axis,
        /// Its limit (mm/s^2 or deg/s^2).
        value: f64,
    },
    /// An axis's soft limits are not finite or not ordered.
    #[error("{}: soft limits [{min}, {max}] are not ordered finite numbers", .axis.name())]
    SoftLimits {
        /// The axis.
        axis: gcode::Axis,
        /// The lower soft limit.
        min: f64,
        /// The upper soft limit.
        max: f64,
    },
    /// The least gap between the carriages is negative or not finite.
    #[error("min carriage gap {value} mm is not a finite number >= 0")]
    CarriageGap {
        /// The gap, mm.
        value: f64,
    },
    /// A lead screw origin is not finite.
    #[error("screw origins {values:?} mm are not finite")]
    ScrewOrigin {
        /// The wire and catheter screws' origins, mm.
        values: [f64; 2],
    },
}

/// Why a [`SafetyFilter`] could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FilterError {
    /// A limit is not a finite, ordered number.
    #[error(transparent)]
    Limit(#[from] InvalidLimit),
    /// clarabel refused the problem's set-up.
    #[error("safety QP set-up: {0}")]
    Setup(#[source] clarabel::solver::SolverError),
}

/// Bounds an operator mode adds to the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OperatorBound {
    /// None: the agent drives.
    #[default]
    Free,
    /// Both translations may only retract (speed <= 0); rotations are free.
    RetractOnly,
    /// The stall guard's bound ([`crate::stall`]): neither translation may advance (speed <=
    /// 0: the tracked tip does not follow, so no advance is seen); rotations are free.
    Stalled,
}

/// One tick's input to the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterInput {
    /// The speeds the agent asks for.
    pub desired: [f64; ACTION_DIM],
    /// The speeds commanded on the previous tick (for the acceleration limit).
    pub previous: [f64; ACTION_DIM],
    /// The axis positions now (mm, deg).
    pub position: [f64; ACTION_DIM],
    /// Control period, s.
    pub dt_s: f64,
    /// The operator mode's bound.
    pub operator: OperatorBound,
}

/// Why a tick had no admissible command.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Infeasible {
    /// The per-axis bounds of one axis do not overlap.
    #[error("{axis}: no speed satisfies {lower} (>= {lo:.3}) and {upper} (<= {hi:.3})")]
    Axis {
        /// The axis.
        axis: &'static str,
        /// The constraint giving the lower bound.
        lower: &'static str,
        /// The lower bound.
        lo: f64,
        /// The constraint giving the upper bound.
        upper: &'static str,
        /// The upper bound.
        hi: f64,
    },
    /// The per-axis bounds admit no speeds that keep the carriages apart.
    #[error(
        "carriage gap: keeping >= {min_gap_mm} mm needs wire - catheter speed <= {bound:.3} mm/s, the axis bounds allow no less than {least:.3}"
    )]
    Gap {
        /// The minimum gap, mm.
        min_gap_mm: f64,
        /// The bound on `v_wire - v_catheter`.
        bound: f64,
        /// The least `v_wire - v_catheter` the box allows.
        least: f64,
    },
    /// An input is not finite, or dt is not positive.
    #[error("filter input not finite or dt <= 0: {0}")]
    BadInput(&'static str),
    /// clarabel did not solve a feasible problem (should not happen; held all the same).
    #[error("QP solver status {0}")]
    Solver(String),
}

/// One tick's result.
#[derive(Debug, Clone, PartialEq)]
pub enum FilterOutcome {
    /// The desired speeds satisfy every constraint and pass unchanged.
    Passed([f64; ACTION_DIM]),
    /// The closest admissible speeds; `binding` names the constraint families that limited them.
    Limited {
        /// The filtered speeds.
        speeds: [f64; ACTION_DIM],
        /// Active constraint families at the solution.
        binding: Binding,
        /// True when the solution was polished to the exact minimiser (the usual case); false
        /// when the snapped interior-point iterate is used (within 1e-6 of it).
        exact: bool,
    },
    /// No admissible command: the robot holds (all speeds zero).
    Hold(Infeasible),
}

impl FilterOutcome {
    /// The speeds to command: zeros on [`FilterOutcome::Hold`].
    pub fn speeds(&self) -> [f64; ACTION_DIM] {
        match self {
            FilterOutcome::Passed(v) | FilterOutcome::Limited { speeds: v, .. } => *v,
            FilterOutcome::Hold(_) => [0.0; ACTION_DIM],
        }
    }
}

/// Per-axis bounds and the coupled gap bound of one tick, with the constraint that gave each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickBounds {
    /// Lower speed bound per axis.
    pub lo: [f64; ACTION_DIM],
    /// Upper speed bound per axis.
    pub hi: [f64; ACTION_DIM],
    /// Family of each lower bound.
    pub lo_family: [u8; ACTION_DIM],
    /// Family of each upper bound.
    pub hi_family: [u8; ACTION_DIM],
    /// `v_wire_translation - v_catheter_translation <= gap_bound`.
    pub gap_bound: f64,
}

/// Relative tolerance on bounds (interior-point solutions sit ~1e-9 inside or outside).
const TOL: f64 = 1e-9;

/// Number of constraint rows: `v <= hi` (4), `-v <= -lo` (4), the gap (1).
const ROWS: usize = 2 * ACTION_DIM + 1;

/// The filter: limits and a clarabel solver reused tick after tick.
pub struct SafetyFilter {
    limits: SafetyLimits,
    solver: DefaultSolver<f64>,
    // Vec, not arrays: clarabel's data updates take `&Vec<f64>` (a sized type); allocated once.
    q: Vec<f64>,
    b: Vec<f64>,
}

impl std::fmt::Debug for SafetyFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SafetyFilter")
            .field("limits", &self.limits)
            .finish_non_exhaustive()
    }
}

impl SafetyFilter {
    /// A filter enforcing `limits`; fails when a limit is not finite or not ordered.
    pub fn new(limits: SafetyLimits) -> Result<Self, FilterError> {
        limits.validate()?;
        // P = 2 I and q = -2 v_policy give |v - v_policy|^2 up to a constant.
        let p = CscMatrix::new(
            ACTION_DIM,
            ACTION_DIM,
            (0..=ACTION_DIM).collect(),
            (0..ACTION_DIM).collect(),
            vec![2.0; ACTION_DIM],
        );
        let mut rows = Vec::new();
        let mut cols = Vec::new();
        let mut vals = Vec::new();
        for i in 0..ACTION_DIM {
            rows.push(i);
            cols.push(i);
            vals.push(1.0);
            rows.push(ACTION_DIM + i);
            cols.push(i);
            vals.push(-1.0);
        }
        rows.extend([2 * ACTION_DIM, 2 * ACTION_DIM]);
        cols.extend([0, 2]);
        vals.extend([1.0, -1.0]);
        let a = CscMatrix::new_from_triplets(ROWS, ACTION_DIM, rows, cols, vals);
        let settings = DefaultSettings {
            verbose: false,
            // Data updates need the problem's structure untouched.
            presolve_enable: false,
            input_sparse_dropzeros: false,
            // Polishing (below) makes the answer exact, so the interior-point method only has to
            // find the active set: looser tolerances save iterations.
            tol_gap_abs: 1e-7,
            tol_gap_rel: 1e-7,
            tol_feas: 1e-7,
            // Rows and columns are unit-scaled already; equilibration would only cost time.
            equilibrate_enable: false,
            ..DefaultSettings::default()
        };
        let q = vec![0.0; ACTION_DIM];
        let b = vec![1.0; ROWS];
        let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(ROWS)];
        let solver =
            DefaultSolver::new(&p, &q, &a, &b, &cones, settings).map_err(FilterError::Setup)?;
        Ok(Self {
            limits,
            solver,
            q,
            b,
        })
    }

    /// The limits enforced.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// The per-axis bounds and the gap bound for one tick (pure; exposed for tests and status).
    pub fn bounds(&self, input: &FilterInput) -> TickBounds {
        let l = &self.limits;
        let dt = input.dt_s;
        let mut t = TickBounds {
            lo: [0.0; ACTION_DIM],
            hi: [0.0; ACTION_DIM],
            lo_family: [family::SPEED; ACTION_DIM],
            hi_family: [family::SPEED; ACTION_DIM],
            gap_bound: 0.0,
        };
        for i in 0..ACTION_DIM {
            let mut lo = (-l.max_speed[i], family::SPEED);
            let mut hi = (l.max_speed[i], family::SPEED);
            let tighten = |lo: &mut (f64, u8), hi: &mut (f64, u8), a: f64, b: f64, fam: u8| {
                if a > lo.0 {
                    *lo = (a, fam);
                }
                if b < hi.0 {
                    *hi = (b, fam);
                }
            };
            let dv = l.max_acceleration[i] * dt;
            tighten(
                &mut lo,
                &mut hi,
                input.previous[i] - dv,
                input.previous[i] + dv,
                family::ACCELERATION,
            );
            tighten(
                &mut lo,
                &mut hi,
                (l.min_position[i] - input.position[i]) / dt,
                (l.max_position[i] - input.position[i]) / dt,
                family::POSITION,
            );
            if input.operator == OperatorBound::RetractOnly && (i == 0 || i == 2) {
                tighten(&mut lo, &mut hi, f64::NEG_INFINITY, 0.0, family::OPERATOR);
            }
            if input.operator == OperatorBound::Stalled && (i == 0 || i == 2) {
                tighten(&mut lo, &mut hi, f64::NEG_INFINITY, 0.0, family::STALL);
            }
            t.lo[i] = lo.0;
            t.lo_family[i] = lo.1;
            t.hi[i] = hi.0;
            t.hi_family[i] = hi.1;
        }
        // gap = (o_c + p_c + v_c dt) - (o_w + p_w + v_w dt) >= g_min
        let gap_now =
            (l.screw_origin_mm[1] + input.position[2]) - (l.screw_origin_mm[0] + input.position[0]);
        t.gap_bound = (gap_now - l.min_carriage_gap_mm) / dt;
        t
    }

    /// Filters one tick's command.
    pub fn filter(&mut self, input: &FilterInput) -> FilterOutcome {
        let finite = input
            .desired
            .iter()
            .chain(&input.previous)
            .chain(&input.position)
            .all(|v| v.is_finite());
        if !finite {
            return FilterOutcome::Hold(Infeasible::BadInput("speeds or positions"));
        }
        if !(input.dt_s.is_finite() && input.dt_s > 0.0) {
            return FilterOutcome::Hold(Infeasible::BadInput("dt"));
        }
        let t = self.bounds(input);
        for i in 0..ACTION_DIM {
            if t.lo[i] > t.hi[i] + TOL * (1.0 + t.hi[i].abs()) {
                return FilterOutcome::Hold(Infeasible::Axis {
                    axis: gcode::Axis::ALL[i].name(),
                    lower: family_name(t.lo_family[i]),
                    lo: t.lo[i],
                    upper: family_name(t.hi_family[i]),
                    hi: t.hi[i],
                });
            }
        }
        let least = t.lo[0] - t.hi[2];
        if least > t.gap_bound + TOL * (1.0 + t.gap_bound.abs()) {
            return FilterOutcome::Hold(Infeasible::Gap {
                min_gap_mm: self.limits.min_carriage_gap_mm,
                bound: t.gap_bound,
                least,
            });
        }
        let v = input.desired;
        let inside = (0..ACTION_DIM).all(|i| v[i] >= t.lo[i] && v[i] <= t.hi[i])
            && v[0] - v[2] <= t.gap_bound;
        if inside {
            return FilterOutcome::Passed(v);
        }
        // Without the coupled gap row the problem separates: the closest point of the box is
        // the per-axis clamp, and where that clamp keeps the gap it is the exact minimiser
        // (the gap row is inactive). Only a binding gap needs the solver, whose interior-point
        // iterate is accurate to its tolerance only (a property test found a box-only case
        // where the polish failed and the iterate was 0.01 mm/s off).
        let clamped: [f64; ACTION_DIM] = std::array::from_fn(|i| v[i].max(t.lo[i]).min(t.hi[i]));
        if clamped[0] - clamped[2] <= t.gap_bound {
            return FilterOutcome::Limited {
                speeds: clamped,
                binding: active_families(&clamped, &t),
                exact: true,
            };
        }
        for i in 0..ACTION_DIM {
            self.q[i] = -2.0 * v[i];
            self.b[i] = t.hi[i];
            self.b[ACTION_DIM + i] = -t.lo[i];
        }
        self.b[2 * ACTION_DIM] = t.gap_bound;
        if let Err(e) = self
            .solver
            .update_q(&self.q)
            .and_then(|_| self.solver.update_b(&self.b))
        {
            return FilterOutcome::Hold(Infeasible::Solver(format!("data update: {e}")));
        }
        self.solver.solve();
        let status = self.solver.solution.status;
        if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return FilterOutcome::Hold(Infeasible::Solver(format!("{status:?}")));
        }
        let x: [f64; ACTION_DIM] = std::array::from_fn(|i| self.solver.solution.x[i]);
        let sol = &self.solver.solution;
        let (speeds, binding, exact) = match polish(&sol.s, &sol.z, &v, &t) {
            Some((s, b)) => (s, b, true),
            None => {
                // The interior-point iterate sits within the solver tolerance of its bounds;
                // snapped onto the box and the gap so that no command exceeds a limit.
                let mut s: [f64; ACTION_DIM] =
                    std::array::from_fn(|i| x[i].clamp(t.lo[i], t.hi[i]));
                let excess = s[0] - s[2] - t.gap_bound;
                if excess > 0.0 {
                    let take = excess.min(s[0] - t.lo[0]);
                    s[0] -= take;
                    s[2] = (s[2] + (excess - take)).min(t.hi[2]);
                }
                (s, active_families(&s, &t), false)
            }
        };
        FilterOutcome::Limited {
            speeds,
            binding,
            exact,
        }
    }
}

/// Tolerance for reading the active set off the interior-point iterate.
const ACTIVE_TOL: f64 = 1e-6;

/// Solution polishing (as in OSQP): clarabel's iterate tells which constraints are active
/// (row `j` is active when its dual `z_j` exceeds its slack `s_j`, the side complementarity
/// drives to zero); the QP restricted to those as equalities has a closed-form solution, which
/// is the exact minimiser if it is feasible and its multipliers have the right signs (KKT
/// conditions, which suffice for a convex problem). Returns `None` when the guessed active set
/// fails the check.
fn polish(
    s_slack: &[f64],
    z_dual: &[f64],
    p: &[f64; ACTION_DIM],
    t: &TickBounds,
) -> Option<([f64; ACTION_DIM], Binding)> {
    let active = |row: usize| z_dual[row] > s_slack[row];
    let mut v = *p;
    let mut fixed = [0i8; ACTION_DIM]; // -1 at lo, +1 at hi, 0 free
    for i in 0..ACTION_DIM {
        if active(ACTION_DIM + i) {
            v[i] = t.lo[i];
            fixed[i] = -1;
        } else if active(i) {
            v[i] = t.hi[i];
            fixed[i] = 1;
        }
    }
    let g = t.gap_bound;
    let gap_active = active(2 * ACTION_DIM);
    // Multiplier of the gap row (gradient of v0 - v2 is (1, 0, -1, 0)).
    let mut lambda = 0.0;
    if gap_active {
        match (fixed[0] != 0, fixed[2] != 0) {
            (false, false) => {
                v[2] = (p[0] - g + p[2]) / 2.0;
                v[0] = v[2] + g;
                lambda = -2.0 * (v[0] - p[0]);
            }
            (true, false) => {
                v[2] = v[0] - g;
                lambda = 2.0 * (v[2] - p[2]);
            }
            (false, true) => {
                v[0] = v[2] + g;
                lambda = -2.0 * (v[0] - p[0]);
            }
            (true, true) => return None,
        }
        if lambda < -1e-9 {
            return None;
        }
    }
    let eps = 1e-12;
    for i in 0..ACTION_DIM {
        if v[i] < t.lo[i] - eps * (1.0 + t.lo[i].abs())
            || v[i] > t.hi[i] + eps * (1.0 + t.hi[i].abs())
        {
            return None;
        }
        let a = [1.0, 0.0, -1.0, 0.0][i];
        let r = 2.0 * (v[i] - p[i]) + lambda * a;
        let mu = match fixed[i] {
            1 => -r,
            -1 => r,
            _ => 0.0,
        };
        if mu < -1e-9 * (1.0 + p[i].abs()) {
            return None;
        }
    }
    if v[0] - v[2] > g + eps * (1.0 + g.abs()) {
        return None;
    }
    let mut binding = 0;
    for i in 0..ACTION_DIM {
        binding |= match fixed[i] {
            1 => t.hi_family[i],
            -1 => t.lo_family[i],
            _ => 0,
        };
    }
    if gap_active {
        binding |= family::GAP;
    }
    Some((v, binding))
}

fn active_families(s: &[f64; ACTION_DIM], t: &TickBounds) -> Binding {
    let mut binding = 0;
    for i in 0..ACTION_DIM {
        let tol = ACTIVE_TOL * (1.0 + s[i].abs());
        if s[i] - t.lo[i] <= tol {
            binding |= t.lo_family[i];
        }
        if t.hi[i] - s[i] <= tol {
            binding |= t.hi_family[i];
        }
    }
    if s[0] - s[2] >= t.gap_bound - ACTIVE_TOL * (1.0 + t.gap_bound.abs()) {
        binding |= family::GAP;
    }
    binding
}

fn family_name(f: u8) -> &'static str {
    match f {
        family::SPEED => "speed limit",
        family::ACCELERATION => "acceleration limit",
        family::POSITION => "soft limit",
        family::GAP => "carriage gap",
        family::OPERATOR => "operator mode",
        family::STALL => "stall guard",
        _ => "constraint",
    }
}
