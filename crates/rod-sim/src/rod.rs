//! One quasi-static incremental-potential solve of a discrete rod in a lumen.
//!
//! Unknowns are the positions of the free nodes (3 per node). The energy minimised is
//!
//! ```text
//! E(x) = sum_j K_j/2 |D_j(x) - b_j|^2                  bending (D_j = e_j/l_j - e_{j-1}/l_{j-1})
//!      + sum_e k_e/2 (|e_e| - l_e)^2                   stretch (stiff penalty: near-inextensible)
//!      + sum_i m_i/2 |x_i - xbar_i|^2                  proximal regulariser (m/h^2 folded in)
//!      + sum_i B(rho_i - |P_i (x_i - c_i)|)            lumen wall: log barrier, one cylinder or ball per node
//!      + sum_i mu N_i f_eps(|T_i (x_i - xhat_i)|)      lagged Coulomb friction (Huber-smoothed)
//!      - sum_i F_i . x_i                               external loads
//! ```
//!
//! `xhat_i` is where the material now at node `i` was at the end of the previous substep (the
//! friction slip is measured from it); `xbar_i` is the regulariser's anchor (the simulator uses
//! the previous curve at the same arc length, so the regulariser damps lateral jumps without
//! dragging material along the path).
//! The bending target `b_j` (rest curvature, expressed in the twist-free Bishop frame carried from
//! the clamp and rotated by each device's proximal rotation) and the friction tangent planes `T_i`
//! are lagged: recomputed from the current iterate at the start of every Newton iteration and
//! frozen during its line search. The lumen cylinders `(c_i, P_i, rho_i)` are lagged too, but a
//! node's cylinder is re-queried only once the node has moved more than
//! [`SolverParams::requery_distance_mm`] from where it was last queried (all at the first
//! iteration): the cylinder is a first-order wall model around its query point, and re-querying
//! every iteration let nodes flip between neighbouring pieces. Within an iteration
//! the energy is therefore convex-or-projected, C1, and piecewise C2, and each Newton step solves a
//! banded SPD system (half bandwidth 8) with [`BandedMatrix`].
//!
//! Every loop runs in a fixed order with a fixed cap, nothing uses `mul_add`, and a failure
//! (indefinite matrix after shifting, line-search stall, iteration cap) is reported, not hidden.

use crate::banded::BandedMatrix;
use crate::device::WallModel;
use crate::lumen::{Lumen, LumenHint, LumenHit, guarded_query, rod_neighbours};
use crate::v3::{V3, parallel_transport};
use serde::{Deserialize, Serialize};

/// Numerical settings of the rod solver. Defaults suit millimetre / newton units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// Newton iteration cap per substep.
    pub max_iterations: u32,
    /// Convergence: largest node displacement of the last Newton step, mm.
    pub tolerance_mm: f64,
    /// Convergence, alternatively: the Newton decrement `-g . d` of the last (full) step (twice
    /// the energy decrease its quadratic model predicted) below this fraction of the problem's
    /// bending scale `max_j EI_j / lbar_j` (N mm), while that step moved no node more than
    /// [`SolverParams::decrement_max_step_mm`]. Displacement alone is a poor test here: a long
    /// shaft in a wide vessel has modes so soft that a negligible energy and force imbalance
    /// still moves nodes by tenths of a millimetre per iteration. The scale makes the test
    /// stiffness-independent: an absolute 1e-3 N mm, fine for the realistic devices, stopped
    /// the 220x softer paper wire of scenario (b) so early that its tip lagged 2.3 mm behind
    /// the converged solution after 45 steps (3e-7 of the scale: 0.11 mm). 0 disables.
    pub decrement_tolerance: f64,
    /// Largest node displacement of the last step for the decrement test to count, mm (bounds
    /// what a soft mode may still owe when the solve stops on the decrement).
    pub decrement_max_step_mm: f64,
    /// Stiffness `kappa` of the wall barrier `-kappa (g - g0)^2 ln(g / g0)`, N/mm^2 (the force
    /// at half the activation distance is about `1.19 kappa g0`).
    pub barrier_stiffness_n_per_mm2: f64,
    /// Activation distance `g0` of the wall barrier: gaps below it feel the wall, mm.
    pub barrier_distance_mm: f64,
    /// Upper bound of the axial (stretch) penalty `EA`, N: element stiffness is `EA / l`.
    pub axial_stiffness_n: f64,
    /// The axial penalty is also capped at `ratio * EI / l^2`. Newton on a nearly inextensible
    /// rod can rotate an element by only about `2 sqrt(EI / EA) / l` rad per iteration (the
    /// linearised step stretches rotating edges), so tying `EA` to `EI / l^2` keeps every
    /// element's rotation per iteration near `2 / sqrt(ratio)` rad while the axial strain under
    /// the forces at play stays below about 1 %.
    pub axial_to_bending_ratio: f64,
    /// Largest node displacement allowed in one Newton step, mm (a trust region that keeps the
    /// lagged contact cylinders meaningful).
    pub max_step_mm: f64,
    /// Friction smoothing: slip below this is treated as elastic stick, mm.
    pub friction_smoothing_mm: f64,
    /// Largest axial force an edge's stretch penalty carries, N (linear beyond: see
    /// `stretch_energy`). Far above any drive's grip.
    pub axial_force_cap_n: f64,
    /// Within a solve, a node's wall cylinder is re-queried from the lumen only once the node
    /// has moved farther than this from where it was last queried, mm (every node is queried at
    /// the first iteration). The cylinder is a first-order model of the wall around the query
    /// point anyway; 0 re-queries every node every iteration.
    pub requery_distance_mm: f64,
    /// How solves against a compliant wall differ (the settings above hold for a rigid one,
    /// which they reproduce bit for bit from before compliance).
    pub compliant: CompliantSolve,
}

impl Default for SolverParams {
    fn default() -> Self {
        SolverParams {
            max_iterations: 12,
            tolerance_mm: 1e-2,
            decrement_tolerance: 3e-7,
            decrement_max_step_mm: 0.1,
            barrier_stiffness_n_per_mm2: 2.0,
            barrier_distance_mm: 0.1,
            axial_stiffness_n: 2000.0,
            axial_to_bending_ratio: 100.0,
            max_step_mm: 3.0,
            friction_smoothing_mm: 0.02,
            axial_force_cap_n: 20.0,
            requery_distance_mm: 0.1,
            compliant: CompliantSolve::default(),
        }
    }
}

/// Solver settings for a compliant wall ([`SolverParams::compliant`]). Against it the lagged
/// per-node wall cylinders made a third of the A3 solves end at the iteration cap: a node
/// sliding along a bend's outer wall kept getting cylinders whose barrier gaps differed by
/// micrometres, i.e. newtons on the hard limit's barrier, and Newton chased a moving target
/// (crate README, "Capped and `Recovered` solves"). So the walls are re-queried only in the
/// first iterations of a round and then frozen (one smooth energy to minimise); a round that
/// converges with a node beyond its hard limit where it now is moves that node back inside and
/// starts another round; and the lumen is linearised with the ball at a joint of two segments
/// ([`crate::Lumen::query_joined`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompliantSolve {
    /// Newton iteration cap per substep, over all rounds.
    pub max_iterations: u32,
    /// Walls are re-queried (as [`SolverParams::requery_distance_mm`] says) in the first this
    /// many iterations of a round, then frozen (at least the round's first iteration queries).
    pub wall_update_iterations: u32,
    /// A round that converges with a node farther than this beyond its hard limit (re-queried
    /// where it is now) starts another, mm. Below the simulator's projection threshold, so that
    /// a converged solve leaves the containment check nothing to project. Infinite: one round.
    pub containment_tolerance_mm: f64,
}

impl Default for CompliantSolve {
    fn default() -> Self {
        CompliantSolve {
            max_iterations: 40,
            wall_update_iterations: 3,
            containment_tolerance_mm: 0.04,
        }
    }
}

/// The settings one solve runs with: a rigid wall's or a compliant one's.
#[derive(Debug, Clone, Copy)]
struct Schedule {
    max_iterations: u32,
    wall_update_iterations: u32,
    containment_tolerance_mm: f64,
    joined: bool,
}

impl Schedule {
    fn of(p: &RodProblem) -> Schedule {
        if p.wall.is_compliant() {
            let c = p.params.compliant;
            Schedule {
                max_iterations: c.max_iterations,
                wall_update_iterations: c.wall_update_iterations,
                containment_tolerance_mm: c.containment_tolerance_mm,
                joined: true,
            }
        } else {
            Schedule {
                max_iterations: p.params.max_iterations,
                wall_update_iterations: u32::MAX,
                containment_tolerance_mm: f64::INFINITY,
                joined: false,
            }
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SolveStatus {
    /// The last Newton step was below the tolerance.
    Converged,
    /// The iteration cap was reached first (the state is the last iterate, still valid).
    IterationLimit,
    /// The line search found no decrease (the state is the last accepted iterate).
    LineSearchStalled,
    /// The iterate became unusable (non-finite or penetrating); the solver fell back to a safe
    /// state (previous positions projected into the lumen).
    Recovered,
}

impl SolveStatus {
    /// Severity order used to combine substeps: the worst status wins.
    pub fn severity(self) -> u8 {
        match self {
            SolveStatus::Converged => 0,
            SolveStatus::IterationLimit => 1,
            SolveStatus::LineSearchStalled => 2,
            SolveStatus::Recovered => 3,
        }
    }
}

/// Outcome of one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    /// How it ended.
    pub status: SolveStatus,
    /// Newton iterations used.
    pub iterations: u32,
    /// Energy at the end (same lagged terms as the last iteration), N mm.
    pub energy: f64,
}

/// Stretch stiffness of edge `e` of a problem, N/mm.
pub fn stretch_stiffness(p: &RodProblem, e: usize) -> f64 {
    edge_stiffness(p, e)
}

/// Axial (tension) force of edge `e` stretched by `s` mm, N, with the cap of
/// [`SolverParams::axial_force_cap_n`] (what the proximal and drive forces are read from).
pub fn stretch_force(p: &RodProblem, e: usize, s: f64) -> f64 {
    stretch_energy(edge_stiffness(p, e), s, p.params.axial_force_cap_n).1
}

/// The data of one solve. Slices indexed by node (`len = nodes`), by edge (`nodes - 1`) or by
/// vertex (`nodes`, ends unused).
#[derive(Debug, Clone, Copy)]
pub struct RodProblem<'a> {
    /// Leading nodes held fixed (2 for a clamp: a ghost node behind the entry and the entry).
    pub fixed: usize,
    /// Rest length of each edge, mm.
    pub rest_length: &'a [f64],
    /// Bending stiffness `EI` at each vertex, N mm^2 (vertex j joins edges j-1 and j).
    pub bending_stiffness: &'a [f64],
    /// Rest turning of each vertex in the Bishop frame of edge j-1: (angle * cos, angle * sin),
    /// rad, already combined over the devices present there.
    pub rest_turn: &'a [(f64, f64)],
    /// First Bishop frame vector on edge 0 (unit, perpendicular to edge 0).
    pub frame_reference: V3,
    /// Anchor of the regulariser, mm.
    pub anchor: &'a [V3],
    /// Anchor of the friction slip: where each node's material was, mm.
    pub friction_anchor: &'a [V3],
    /// Regulariser stiffness per node, N/mm.
    pub regulariser: &'a [f64],
    /// Device outer radius per node, mm (the lumen allows `radius - device radius`).
    pub device_radius: &'a [f64],
    /// `mu * N` per node (lagged normal force times the friction coefficient), N.
    pub friction_force: &'a [f64],
    /// External force per node, N (empty slice: none).
    pub external_force: &'a [V3],
    /// Length of rod each node stands for (half of each adjacent edge), mm: the contact length
    /// a compliant wall's stiffness per mm is multiplied by (empty slice: rigid walls).
    pub contact_length: &'a [f64],
    /// The vessel wall's mechanics per class (the lumen names each piece's class).
    pub wall: &'a WallModel,
    /// Numerical settings.
    pub params: &'a SolverParams,
}

/// A node's frozen wall: a cylinder (or ball) around `center`. The wall yields from `soft`
/// (the lumen radius minus the device radius) with stiffness `k` (N/mm for this node) and is
/// hard at `allowed` (`soft` plus the wall's largest yield; equal for a rigid wall), where the
/// log barrier sits.
#[derive(Debug, Clone, Copy, Default)]
struct Wall {
    center: V3,
    tangent: V3,
    allowed: f64,
    soft: f64,
    k: f64,
    normal: V3,
    finite: bool,
}

impl Wall {
    /// The compliant wall's energy and its first two derivatives in the radial distance `d`
    /// (all 0 for a rigid wall or a node inside the lumen): `k/2 y^2` in the yield `y = d -
    /// soft`, with the stiffness ramping up linearly over the first [`COMPLIANT_ONSET_MM`] so
    /// the energy is C2 (a stiffness that jumps from 0 to `k` at the lumen radius made Newton
    /// iterations chatter as nodes crossed it: most solves of scenario (a) hit the iteration
    /// cap).
    #[inline]
    fn compliant(&self, d: f64) -> (f64, f64, f64) {
        let y = d - self.soft;
        if self.k <= 0.0 || y <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let (k, eps) = (self.k, COMPLIANT_ONSET_MM);
        if y < eps {
            (
                k * y * y * y / (6.0 * eps),
                k * y * y / (2.0 * eps),
                k * y / eps,
            )
        } else {
            let z = y - eps;
            (
                k * eps * eps / 6.0 + 0.5 * k * eps * z + 0.5 * k * z * z,
                k * (y - 0.5 * eps),
                k,
            )
        }
    }

    /// The compliant wall's reaction at radial distance `d`, N (0 for a rigid wall).
    #[inline]
    fn compliant_force(&self, d: f64) -> f64 {
        self.compliant(d).1
    }
}

/// Yield over which a compliant wall's stiffness ramps up from 0, mm (see `Wall::compliant`).
pub const COMPLIANT_ONSET_MM: f64 = 0.05;

/// Reusable buffers of the rod solver (no allocation once sized).
#[derive(Debug, Clone, Default)]
pub struct RodSolver {
    hessian: BandedMatrix,
    gradient: Vec<f64>,
    direction: Vec<f64>,
    walls: Vec<Wall>,
    targets: Vec<V3>,
    trial: Vec<V3>,
    frame: Vec<V3>,
    tangents: Vec<V3>,
    /// Where each node's wall cylinder was last queried (this solve).
    query_at: Vec<V3>,
    /// Whether `query_at` holds this solve's query points (false before its first wall update:
    /// the previous solve's grid may differ).
    query_valid: bool,
    /// Per node, the force of the bending, stretch, regulariser and external terms, N, and the
    /// rod's normal force (scratch of [`RodSolver::normal_forces`] and
    /// [`RodSolver::contact_forces`]).
    node_force: Vec<V3>,
    rod_side: Vec<f64>,
    /// Per solve, fixed: bending coefficient `EI / lbar` per vertex, `1 / l` and stretch
    /// stiffness per edge (the same expressions the loops evaluated, computed once).
    bend_k: Vec<f64>,
    inv_len: Vec<f64>,
    edge_k: Vec<f64>,
    /// Per solve, fixed: the bending part of the Hessian (multiples of the identity that depend
    /// on the rest lengths and stiffnesses only); each assembly starts from a copy of it.
    bending_hessian: BandedMatrix,
}

/// Minimum lumen allowance (radius minus device radius), mm: a vessel narrower than the device
/// still leaves the node a tiny ball instead of an infeasible constraint.
pub const MIN_ALLOWANCE_MM: f64 = 0.02;

const HALF_BANDWIDTH: usize = 8;

/// A node's allowance at a lumen hit: (soft, hard) = (lumen radius - device radius, at least
/// [`MIN_ALLOWANCE_MM`]; soft plus a compliant wall's largest yield), mm. The hard limit is
/// where containment is checked, by the solver's rounds and by the simulator alike.
pub(crate) fn allowance<L: Lumen>(
    lumen: &L,
    wall: &WallModel,
    hit: &LumenHit,
    device_radius: f64,
) -> (f64, f64) {
    let soft = (hit.radius_mm - device_radius).max(MIN_ALLOWANCE_MM);
    let w = wall.get(lumen.wall_class(hit.hint));
    let hard = if w.is_compliant() {
        soft + w.max_displacement_fraction * hit.radius_mm
    } else {
        soft
    };
    (soft, hard)
}

/// The IPC log barrier `b(g) = -kappa (g - g0)^2 ln(g / g0)` for `0 < g < g0` (0 beyond, +inf
/// at or below 0) and its first two derivatives. It is C2 at `g0`, convex, and infinite at the
/// wall, so iterates that start inside stay inside.
#[inline]
pub fn barrier(p: &SolverParams, g: f64) -> (f64, f64, f64) {
    let g0 = p.barrier_distance_mm;
    let k = p.barrier_stiffness_n_per_mm2;
    if g >= g0 {
        return (0.0, 0.0, 0.0);
    }
    if g.is_nan() || g <= 0.0 {
        return (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
    }
    let dg = g - g0;
    let ln = (g / g0).ln();
    let e = -k * dg * dg * ln;
    let d1 = -k * (2.0 * dg * ln + dg * dg / g);
    let d2 = -k * (2.0 * ln + 4.0 * dg / g - dg * dg / (g * g));
    (e, d1, d2)
}

/// The stretch penalty of an edge with stiffness `k` stretched by `s` mm, and its force and
/// stiffness: `k/2 s^2` while the axial force `|k s|` is below `cap` (N), linear beyond (the
/// force stays at `cap`). No drive can push or pull harder than its grip, so an axial force
/// far above it is an artefact of a solve that could not place the length it was given (a
/// blocked tip under a push-only sequence: 2-1,500 N wall forces from the stretch penalty of
/// over-compressed edges); capping it keeps such states' forces bounded.
#[inline]
fn stretch_energy(k: f64, s: f64, cap: f64) -> (f64, f64, f64) {
    let force = k * s;
    if force.abs() <= cap {
        (0.5 * k * s * s, force, k)
    } else {
        let sc = cap / k;
        (cap * (s.abs() - 0.5 * sc), cap.copysign(s), 0.0)
    }
}

/// The Hessian of a function `h(d)` of a node's radial distance `d` from its wall cylinder's
/// axis (unit radial direction `n`, axis `t`): `h'' n n^T + h' (P - n n^T) / d` with `P` the
/// projection off the axis; `second` = h'', `first` = h'.
#[inline]
fn radial_hessian(n: V3, t: V3, d: f64, second: f64, first: f64) -> [[f64; 3]; 3] {
    let mut blk = [[0.0; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            let pab = (if a == b { 1.0 } else { 0.0 }) - t.get(a) * t.get(b);
            let nn = n.get(a) * n.get(b);
            blk[a][b] = second * nn + first * (pab - nn) / d;
        }
    }
    blk
}

/// Stretch stiffness of edge `e` (nodes e, e+1), N/mm.
#[inline]
fn edge_stiffness(p: &RodProblem, e: usize) -> f64 {
    let l = p.rest_length[e];
    let ei = p.bending_stiffness[e].max(p.bending_stiffness[e + 1]);
    let ea = p
        .params
        .axial_stiffness_n
        .min(p.params.axial_to_bending_ratio * ei / (l * l));
    ea.max(1e-9) / l
}

impl RodSolver {
    /// Queries the lumen for each free node and freezes the wall cylinders.
    fn update_walls<L: Lumen>(
        &mut self,
        p: &RodProblem,
        lumen: &L,
        x: &[V3],
        hints: &mut [LumenHint],
        first: bool,
        joined: bool,
    ) {
        let n = x.len();
        self.walls.resize(n, Wall::default());
        self.query_at.resize(n, V3::ZERO);
        let requery2 = p.params.requery_distance_mm * p.params.requery_distance_mm;
        for i in p.fixed..n {
            if !first && (x[i] - self.query_at[i]).norm2() <= requery2 {
                continue;
            }
            // Local search only: within a solve a node moves continuously from where the
            // substep's guess put it, and a global scan let iterates overshooting a vessel's
            // blind end jump into a vessel beside it; and no change of vessel through a wall
            // since the node's last query in this solve (README, "Tunnelled nodes").
            // The first query of a solve starts where the substep's guess put the node.
            let from = if self.query_valid {
                self.query_at[i]
            } else {
                x[i]
            };
            let hit: LumenHit = guarded_query(
                lumen,
                p.wall,
                (from, hints[i]),
                x[i],
                rod_neighbours(x, hints, i),
                joined,
            );
            self.query_at[i] = x[i];
            hints[i] = hit.hint;
            let finite = hit.radius_mm.is_finite();
            let soft = if finite {
                (hit.radius_mm - p.device_radius[i]).max(MIN_ALLOWANCE_MM)
            } else {
                0.0
            };
            let wp = p.wall.get(lumen.wall_class(hit.hint));
            let (k, yield_mm) = if finite && wp.is_compliant() && i < p.contact_length.len() {
                (
                    wp.stiffness_n_per_mm2 * p.contact_length[i],
                    wp.max_displacement_fraction * hit.radius_mm,
                )
            } else {
                (0.0, 0.0)
            };
            let allowed = soft + yield_mm;
            let mut w = x[i] - hit.center;
            w -= hit.tangent * hit.tangent.dot(w);
            let normal = w.normalized_or(V3::ZERO);
            // A node that the new query finds on or beyond the wall (it switched vessel pieces, or
            // the previous cylinder over-approximated a corner) gets a slightly relaxed wall so the
            // barrier stays finite; the barrier then pushes it back in.
            let g0 = p.params.barrier_distance_mm;
            let allowed = if finite {
                allowed.max(w.norm() + 0.25 * g0)
            } else {
                allowed
            };
            self.walls[i] = Wall {
                center: hit.center,
                tangent: hit.tangent,
                allowed,
                soft,
                k,
                normal,
                finite,
            };
        }
        self.query_valid = true;
    }

    /// Where node `i` was last queried for its wall in the last solve (None before any query).
    pub(crate) fn last_query_point(&self, i: usize) -> Option<V3> {
        if self.query_valid {
            self.query_at.get(i).copied()
        } else {
            None
        }
    }

    /// Whether a free node lies beyond its wall's hard limit (the lumen radius less the
    /// device's, plus a compliant wall's largest yield) by more than the schedule's containment
    /// tolerance, each node re-queried where it is now (as the simulator's containment check
    /// measures); those nodes are moved back inside.
    fn outside_hard_limit<L: Lumen>(
        &self,
        p: &RodProblem,
        lumen: &L,
        x: &mut [V3],
        hints: &mut [LumenHint],
        schedule: &Schedule,
    ) -> bool {
        let tolerance = schedule.containment_tolerance_mm;
        if !tolerance.is_finite() {
            return false;
        }
        let mut outside = false;
        for i in p.fixed..x.len() {
            let hit = guarded_query(
                lumen,
                p.wall,
                (self.query_at[i], hints[i]),
                x[i],
                rod_neighbours(x, hints, i),
                true,
            );
            hints[i] = hit.hint;
            if !hit.radius_mm.is_finite() {
                continue;
            }
            let (_, hard) = allowance(lumen, p.wall, &hit, p.device_radius[i]);
            let r = x[i] - hit.center;
            let d = r.norm();
            if d - hard > tolerance {
                outside = true;
                // Back inside, as the simulator projects its initial guess, so that the next
                // round starts from a state its walls admit; it then re-balances the rod
                // around the moved node, which a projection after the solve cannot.
                let inner = (hard - 0.5 * p.params.barrier_distance_mm).max(0.5 * hard);
                x[i] = hit.center + r * (inner / d);
            }
        }
        outside
    }

    /// Recomputes the Bishop frames of the current iterate and the bending targets.
    fn update_targets(&mut self, p: &RodProblem, x: &[V3]) {
        let n = x.len();
        self.targets.clear();
        self.targets.resize(n, V3::ZERO);
        self.frame.clear();
        self.tangents.clear();
        if n < 2 {
            return;
        }
        // Unit edge tangents (a degenerate edge inherits the previous one) and the Bishop frame
        // carried along them from the clamp.
        let mut t_prev = (x[1] - x[0]).normalized_or(V3::new(0.0, 0.0, 1.0));
        self.tangents.push(t_prev);
        let mut u = p.frame_reference;
        self.frame.push(u);
        for e in 1..n - 1 {
            let t = (x[e + 1] - x[e]).normalized_or(t_prev);
            u = parallel_transport(u, t_prev, t);
            // Transport is a rotation, so u stays a unit normal up to rounding; re-orthonormalise
            // every 16 edges only (a square root and a division per edge saved).
            if e % 16 == 0 {
                u = (u - t * t.dot(u)).normalized_or(t.any_perpendicular());
            }
            self.frame.push(u);
            self.tangents.push(t);
            t_prev = t;
        }
        for j in 1..n - 1 {
            let (a, b) = p.rest_turn[j];
            let theta = (a * a + b * b).sqrt();
            if theta > 1e-12 {
                let t_prev = self.tangents[j - 1];
                let u1 = self.frame[j - 1];
                let u2 = t_prev.cross(u1);
                let dir = (u1 * a + u2 * b) * (1.0 / theta);
                self.targets[j] = t_prev * (theta.cos() - 1.0) + dir * theta.sin();
            }
        }
    }

    /// The per-solve coefficients (see the fields).
    fn precompute(&mut self, p: &RodProblem, n: usize) {
        self.bend_k.clear();
        self.inv_len.clear();
        self.edge_k.clear();
        self.bend_k.push(0.0);
        for j in 1..n - 1 {
            self.bend_k
                .push(p.bending_stiffness[j] / (0.5 * (p.rest_length[j - 1] + p.rest_length[j])));
        }
        for e in 0..n - 1 {
            self.inv_len.push(1.0 / p.rest_length[e]);
            self.edge_k.push(edge_stiffness(p, e));
        }
        // The same additions in the same order as the bending loop of the full assembly did.
        let f = p.fixed;
        let h = &mut self.bending_hessian;
        h.reset(3 * (n - f), HALF_BANDWIDTH);
        for j in 1..n - 1 {
            let k = self.bend_k[j];
            if k == 0.0 {
                continue;
            }
            let (il0, il1) = (self.inv_len[j - 1], self.inv_len[j]);
            let nodes = [j - 1, j, j + 1];
            let c = [il0, -(il0 + il1), il1];
            for a in 0..3 {
                for b in 0..=a {
                    // Bending couples nodes through multiples of the identity: only the three
                    // diagonal entries of each block are non-zero.
                    let v = k * c[a] * c[b];
                    if nodes[a] >= f && nodes[b] >= f {
                        let (ia, ib) = (3 * (nodes[a] - f), 3 * (nodes[b] - f));
                        for r in 0..3 {
                            h.add(ia + r, ib + r, v);
                        }
                    }
                }
            }
        }
    }

    /// The bending residual `D_j(x) - b_j` of vertex `j` (the same expression, in the same order,
    /// wherever energy, gradient or forces need it).
    #[inline]
    fn bend_residual(&self, x: &[V3], j: usize) -> V3 {
        (x[j + 1] - x[j]) * self.inv_len[j]
            - (x[j] - x[j - 1]) * self.inv_len[j - 1]
            - self.targets[j]
    }

    /// Energy with the frozen lagged terms.
    fn energy(&self, p: &RodProblem, x: &[V3]) -> f64 {
        let n = x.len();
        let mut e = 0.0;
        for j in 1..n - 1 {
            let k = self.bend_k[j];
            if k == 0.0 {
                continue;
            }
            let d = self.bend_residual(x, j);
            e += 0.5 * k * d.norm2();
        }
        let first_edge = p.fixed.saturating_sub(1);
        for ed in first_edge..n - 1 {
            let l = p.rest_length[ed];
            let k = self.edge_k[ed];
            let s = (x[ed + 1] - x[ed]).norm() - l;
            e += stretch_energy(k, s, p.params.axial_force_cap_n).0;
        }
        let eps = p.params.friction_smoothing_mm;
        for i in p.fixed..n {
            let dx = x[i] - p.anchor[i];
            e += 0.5 * p.regulariser[i] * dx.norm2();
            let w = &self.walls[i];
            if w.finite {
                let mut r = x[i] - w.center;
                r -= w.tangent * w.tangent.dot(r);
                let d = r.norm();
                let g = w.allowed - d;
                e += barrier(p.params, g).0;
                if w.k > 0.0 {
                    e += w.compliant(d).0;
                }
            }
            let mu_n = p.friction_force[i];
            if mu_n > 0.0 {
                let slip = x[i] - p.friction_anchor[i];
                let y = slip - w.normal * w.normal.dot(slip);
                let ny = y.norm();
                e += mu_n
                    * if ny < eps {
                        0.5 * ny * ny / eps
                    } else {
                        ny - 0.5 * eps
                    };
            }
            if !p.external_force.is_empty() {
                e -= p.external_force[i].dot(x[i]);
            }
        }
        e
    }

    /// Adds block (a, b), a >= b, of node indices (the lower triangle only when a == b).
    fn add_block(&mut self, fixed: usize, a: usize, b: usize, m: &[[f64; 3]; 3]) {
        if a < fixed || b < fixed {
            return;
        }
        self.hessian.add_block3(3 * (a - fixed), 3 * (b - fixed), m);
    }

    fn add_grad(&mut self, fixed: usize, a: usize, g: V3) {
        if a < fixed {
            return;
        }
        let i = 3 * (a - fixed);
        self.gradient[i] += g.x;
        self.gradient[i + 1] += g.y;
        self.gradient[i + 2] += g.z;
    }

    /// Assembles gradient and (PSD-projected) Hessian at `x` with the frozen lagged terms.
    ///
    /// Returns the energy at `x`, accumulated term by term in the same order as
    /// [`RodSolver::energy`] (so bit-identical to it) while the terms are at hand.
    fn assemble(&mut self, p: &RodProblem, x: &[V3]) -> f64 {
        let mut e = 0.0;
        let n = x.len();
        let f = p.fixed;
        let m = 3 * (n - f);
        debug_assert_eq!(self.bending_hessian.n(), m);
        self.hessian.copy_from(&self.bending_hessian);
        self.gradient.clear();
        self.gradient.resize(m, 0.0);
        // Bending (its Hessian is the per-solve constant copied above).
        for j in 1..n - 1 {
            let k = self.bend_k[j];
            if k == 0.0 {
                continue;
            }
            let (il0, il1) = (self.inv_len[j - 1], self.inv_len[j]);
            let d = self.bend_residual(x, j);
            e += 0.5 * k * d.norm2();
            let nodes = [j - 1, j, j + 1];
            let c = [il0, -(il0 + il1), il1];
            for a in 0..3 {
                self.add_grad(f, nodes[a], d * (k * c[a]));
            }
        }
        // Stretch.
        let first_edge = f.saturating_sub(1);
        for ed in first_edge..n - 1 {
            let l = p.rest_length[ed];
            let k = self.edge_k[ed];
            let v = x[ed + 1] - x[ed];
            let len = v.norm();
            // As `normalized_or` computes it, without a second square root.
            let nh = if len > 1e-300 && len.is_finite() {
                v * (1.0 / len)
            } else {
                V3::new(0.0, 0.0, 1.0)
            };
            let (es, force, ka) = stretch_energy(k, len - l, p.params.axial_force_cap_n);
            e += es;
            self.add_grad(f, ed + 1, nh * force);
            self.add_grad(f, ed, nh * (-force));
            // Lateral stiffness of a stretched edge, force / length (its PSD part).
            let lat = if len > l && len > 0.0 {
                force / len
            } else {
                0.0
            };
            let mut blk = [[0.0; 3]; 3];
            for r in 0..3 {
                for c in 0..3 {
                    let id = if r == c { 1.0 } else { 0.0 };
                    blk[r][c] = ka * nh.get(r) * nh.get(c) + lat * (id - nh.get(r) * nh.get(c));
                }
            }
            self.add_block(f, ed, ed, &blk);
            self.add_block(f, ed + 1, ed + 1, &blk);
            let neg = blk.map(|row| row.map(|v| -v));
            self.add_block(f, ed + 1, ed, &neg);
        }
        // Node terms.
        let eps = p.params.friction_smoothing_mm;
        for i in f..n {
            let dx = x[i] - p.anchor[i];
            e += 0.5 * p.regulariser[i] * dx.norm2();
            self.add_grad(f, i, dx * p.regulariser[i]);
            self.add_block_diag(f, i, p.regulariser[i]);
            let w = self.walls[i];
            if w.finite {
                let mut r = x[i] - w.center;
                r -= w.tangent * w.tangent.dot(r);
                let d = r.norm();
                let (eb, db, ddb) = barrier(p.params, w.allowed - d);
                e += eb;
                if db != 0.0 && d > 0.0 {
                    // E = b(g), g = allowed - |r|: grad = -b' n, Hess = b'' n n^T - b' (P - n n^T) / d.
                    let nh = r * (1.0 / d);
                    self.add_grad(f, i, nh * (-db));
                    self.add_block(f, i, i, &radial_hessian(nh, w.tangent, d, ddb, -db));
                }
                let (ec, dc, ddc) = w.compliant(d);
                if dc > 0.0 {
                    // E = c(d): grad = c' n, Hess = c'' n n^T + c' (P - n n^T) / d (both PSD
                    // beyond the lumen radius).
                    let nh = r * (1.0 / d);
                    e += ec;
                    self.add_grad(f, i, nh * dc);
                    self.add_block(f, i, i, &radial_hessian(nh, w.tangent, d, ddc, dc));
                }
            }
            let mu_n = p.friction_force[i];
            if mu_n > 0.0 {
                let slip = x[i] - p.friction_anchor[i];
                let y = slip - w.normal * w.normal.dot(slip);
                let ny = y.norm();
                e += mu_n
                    * if ny < eps {
                        0.5 * ny * ny / eps
                    } else {
                        ny - 0.5 * eps
                    };
                let mut blk = [[0.0; 3]; 3];
                if ny < eps {
                    self.add_grad(f, i, y * (mu_n / eps));
                    for a in 0..3 {
                        for b in 0..3 {
                            let pab = (if a == b { 1.0 } else { 0.0 })
                                - w.normal.get(a) * w.normal.get(b);
                            blk[a][b] = mu_n / eps * pab;
                        }
                    }
                } else {
                    let yh = y * (1.0 / ny);
                    self.add_grad(f, i, yh * mu_n);
                    for a in 0..3 {
                        for b in 0..3 {
                            let pab = (if a == b { 1.0 } else { 0.0 })
                                - w.normal.get(a) * w.normal.get(b);
                            blk[a][b] = mu_n / ny * (pab - yh.get(a) * yh.get(b));
                        }
                    }
                }
                self.add_block(f, i, i, &blk);
            }
            if !p.external_force.is_empty() {
                e -= p.external_force[i].dot(x[i]);
                self.add_grad(f, i, -p.external_force[i]);
            }
        }
        e
    }

    fn add_block_diag(&mut self, fixed: usize, a: usize, v: f64) {
        if a < fixed {
            return;
        }
        let ia = 3 * (a - fixed);
        for r in 0..3 {
            self.hessian.add(ia + r, ia + r, v);
        }
    }

    /// The rod's normal force on its wall per node, N, at `x` (the end of a
    /// [`RodSolver::solve`], on the wall cylinders and bending targets of its last iteration):
    /// the outward normal part of the bending, stretch, regulariser and external forces on a
    /// node within the barrier distance of its wall cylinder, 0 elsewhere and at fixed nodes.
    /// At equilibrium it equals the barrier's pull ([`RodSolver::wall_forces`]); unlike the
    /// barrier's derivative (`kappa g0^2 / g`, unbounded near the wall: 10-60 N at solves that
    /// stopped early with a node micrometres from its cylinder) it is bounded by the bending and
    /// stretch the rod carries. One gradient evaluation, no Hessian.
    pub fn normal_forces(&mut self, p: &RodProblem, x: &[V3], out: &mut [f64]) {
        let n = x.len();
        out.iter_mut().for_each(|o| *o = 0.0);
        if n < 2 || self.walls.len() < n || self.bend_k.len() + 1 < n {
            return;
        }
        let mut f = std::mem::take(&mut self.node_force);
        f.clear();
        f.resize(n, V3::ZERO);
        for j in 1..n - 1 {
            let k = self.bend_k[j];
            if k == 0.0 {
                continue;
            }
            let (il0, il1) = (self.inv_len[j - 1], self.inv_len[j]);
            let d = self.bend_residual(x, j);
            f[j - 1] -= d * (k * il0);
            f[j] += d * (k * (il0 + il1));
            f[j + 1] -= d * (k * il1);
        }
        for ed in p.fixed.saturating_sub(1)..n - 1 {
            let v = x[ed + 1] - x[ed];
            let len = v.norm();
            if len > 1e-300 && len.is_finite() {
                let force = stretch_energy(
                    self.edge_k[ed],
                    len - p.rest_length[ed],
                    p.params.axial_force_cap_n,
                )
                .1;
                let t = v * (force / len);
                f[ed] += t;
                f[ed + 1] -= t;
            }
        }
        let g0 = p.params.barrier_distance_mm;
        for (i, o) in out.iter_mut().enumerate().take(n).skip(p.fixed) {
            let w = &self.walls[i];
            if !w.finite {
                continue;
            }
            let mut r = x[i] - w.center;
            r -= w.tangent * w.tangent.dot(r);
            let d = r.norm();
            let yielding = w.k > 0.0 && d > w.soft;
            if (w.allowed - d >= g0 && !yielding) || d <= 0.0 {
                continue;
            }
            let mut push = f[i] - (x[i] - p.anchor[i]) * p.regulariser[i];
            if !p.external_force.is_empty() {
                push += p.external_force[i];
            }
            let nf = push.dot(r * (1.0 / d));
            if nf.is_finite() && nf > 0.0 {
                *o = nf;
            }
        }
        self.node_force = f;
    }

    /// The contact force per node, N, at the end of a [`RodSolver::solve`]: of the two views of
    /// one reaction, the smaller. The rod's side ([`RodSolver::normal_forces`]) is bounded by its
    /// statics but carries the last iteration's imbalance; the barrier's pull
    /// ([`RodSolver::wall_forces`]) is exact at its gap but unbounded as the gap vanishes. They
    /// agree at equilibrium. The simulator reports it and lags friction's normal force on it:
    /// with the barrier's pull there, friction locked the wire wherever a solve stopped early
    /// near a wall (crate README).
    pub fn contact_forces(&mut self, p: &RodProblem, x: &[V3], out: &mut [f64]) {
        let mut rod = std::mem::take(&mut self.rod_side);
        rod.clear();
        rod.resize(out.len(), 0.0);
        self.normal_forces(p, x, &mut rod);
        self.wall_forces(p, x, out);
        for (o, r) in out.iter_mut().zip(&rod) {
            // Rod side first: `min` of +0 and -0 (the barrier's pull out of its reach is -0) may
            // return either sign, and the state's bit hash sees it; this order is the one the
            // golden hash was taken with.
            *o = r.min(*o);
        }
        self.rod_side = rod;
    }

    /// Wall force per node, N, at the iterate `x` on the wall cylinders the last iteration of
    /// [`RodSolver::solve`] used (the barrier's pull that the solver balanced), 0 where the node
    /// is farther than the barrier distance from its wall or the node is fixed. Evaluating the
    /// barrier on a fresh lumen query instead is wrong: a node that the solver kept just inside
    /// its (relaxed, lagged) cylinder can lie on or slightly beyond the freshly queried wall, and
    /// the barrier gradient there is unbounded (`kappa g0^2 / g`, 2e7 N at a 1e-9 mm gap).
    pub fn wall_forces(&self, p: &RodProblem, x: &[V3], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = 0.0;
            if i < p.fixed || i >= x.len() || i >= self.walls.len() {
                continue;
            }
            let w = &self.walls[i];
            if !w.finite {
                continue;
            }
            let mut r = x[i] - w.center;
            r -= w.tangent * w.tangent.dot(r);
            let d = r.norm();
            let g = w.allowed - d;
            let db = barrier(p.params, g).1;
            if db.is_finite() {
                *o = -db;
                if w.k > 0.0 {
                    // The compliant wall's reaction plus the hard wall's pull beyond its yield.
                    *o += w.compliant_force(d);
                }
            }
        }
    }

    /// Minimises the energy from the initial iterate `x` (fixed nodes already in place).
    /// `hints` are the lumen hints per node, updated in place. Never produces non-finite
    /// positions: on failure `x` is returned at its last finite iterate.
    pub fn solve<L: Lumen>(
        &mut self,
        p: &RodProblem,
        lumen: &L,
        x: &mut [V3],
        hints: &mut [LumenHint],
    ) -> SolveInfo {
        let n = x.len();
        self.query_valid = false;
        if n <= p.fixed || n < 2 {
            return SolveInfo {
                status: SolveStatus::Converged,
                iterations: 0,
                energy: 0.0,
            };
        }
        let m = 3 * (n - p.fixed);
        self.precompute(p, n);
        let bending_scale = self.bend_k.iter().fold(0.0f64, |m, &k| m.max(k));
        let decrement_tolerance = p.params.decrement_tolerance * bending_scale;
        let mut status = SolveStatus::IterationLimit;
        let mut iterations = 0;
        let mut energy = 0.0;
        let schedule = Schedule::of(p);
        // First iteration of the current round (see `CompliantSolve`).
        let mut round_start = 1;
        for _ in 0..schedule.max_iterations {
            iterations += 1;
            let in_round = iterations - round_start;
            if in_round == 0 || in_round < schedule.wall_update_iterations {
                self.update_walls(p, lumen, x, hints, in_round == 0, schedule.joined);
            }
            self.update_targets(p, x);
            let e0 = self.assemble(p, x);
            // Factorise, shifting the diagonal if rounding made it indefinite (re-assembling, which
            // is rare, instead of keeping a copy every iteration).
            let mut shift = 1e-10 * self.hessian.max_diagonal().max(1e-12);
            let mut ok = self.hessian.cholesky_in_place().is_ok();
            let mut tries = 0;
            while !ok && tries < 6 {
                self.assemble(p, x);
                self.hessian.add_diagonal(shift);
                ok = self.hessian.cholesky_in_place().is_ok();
                shift *= 100.0;
                tries += 1;
            }
            if !ok {
                status = SolveStatus::LineSearchStalled;
                break;
            }
            self.direction.clear();
            self.direction.extend(self.gradient.iter().map(|g| -g));
            self.hessian.cholesky_solve(&mut self.direction);
            if self.direction.iter().any(|v| !v.is_finite()) {
                status = SolveStatus::LineSearchStalled;
                break;
            }
            // Trust region on the node displacement.
            let mut max_disp2 = 0.0f64;
            for i in 0..m / 3 {
                let d2 = V3::new(
                    self.direction[3 * i],
                    self.direction[3 * i + 1],
                    self.direction[3 * i + 2],
                )
                .norm2();
                max_disp2 = max_disp2.max(d2);
            }
            // sqrt is monotone and correctly rounded: the same as the largest norm.
            let max_disp = max_disp2.sqrt();
            let mut scale = 1.0;
            if max_disp > p.params.max_step_mm {
                scale = p.params.max_step_mm / max_disp;
            }
            // Largest step that keeps every node strictly inside its frozen wall cylinder.
            let mut alpha_max = scale;
            for i in p.fixed..n {
                let w = &self.walls[i];
                if !w.finite {
                    continue;
                }
                let k = 3 * (i - p.fixed);
                let dv = V3::new(
                    self.direction[k],
                    self.direction[k + 1],
                    self.direction[k + 2],
                );
                let mut r = x[i] - w.center;
                r -= w.tangent * w.tangent.dot(r);
                let q = dv - w.tangent * w.tangent.dot(dv);
                let qq = q.norm2();
                if qq <= 0.0 {
                    continue;
                }
                // |r + a q|^2 <= 2 (|r|^2 + a^2 |q|^2): a node that cannot reach its wall within
                // 1.25 alpha_max cannot lower alpha_max (which only ever decreases) below.
                let rr = r.norm2();
                let a1 = 1.25 * alpha_max;
                if 2.0 * (rr + qq * a1 * a1) < w.allowed * w.allowed {
                    continue;
                }
                let rq = r.dot(q);
                let c = rr - w.allowed * w.allowed;
                let disc = rq * rq - qq * c;
                if disc >= 0.0 {
                    let root = (-rq + disc.sqrt()) / qq;
                    if root > 0.0 {
                        alpha_max = alpha_max.min(0.8 * root);
                    }
                }
            }
            let slope: f64 = self
                .gradient
                .iter()
                .zip(&self.direction)
                .map(|(g, d)| g * d)
                .sum::<f64>()
                * scale;
            energy = e0;
            if slope.is_nan() || slope >= 0.0 {
                if self.outside_hard_limit(p, lumen, x, hints, &schedule) {
                    round_start = iterations + 1;
                    continue;
                }
                status = SolveStatus::Converged;
                break;
            }
            let mut alpha = alpha_max;
            let mut accepted = false;
            self.trial.clear();
            self.trial.extend_from_slice(x);
            for _ in 0..12 {
                for i in p.fixed..n {
                    let k = 3 * (i - p.fixed);
                    self.trial[i] = x[i]
                        + V3::new(
                            self.direction[k],
                            self.direction[k + 1],
                            self.direction[k + 2],
                        ) * alpha;
                }
                let e1 = self.energy(p, &self.trial);
                if e1.is_finite() && e1 <= e0 + 1e-4 * (alpha / scale) * slope {
                    accepted = true;
                    energy = e1;
                    break;
                }
                alpha *= 0.5;
            }
            if !accepted {
                status = SolveStatus::LineSearchStalled;
                break;
            }
            x.copy_from_slice(&self.trial);
            let decrement = -slope / scale;
            if alpha >= 0.5 * scale
                && (max_disp * alpha < p.params.tolerance_mm
                    || (decrement < decrement_tolerance
                        && max_disp * alpha < p.params.decrement_max_step_mm))
            {
                if self.outside_hard_limit(p, lumen, x, hints, &schedule) {
                    round_start = iterations + 1;
                    continue;
                }
                status = SolveStatus::Converged;
                break;
            }
        }
        SolveInfo {
            status,
            iterations,
            energy,
        }
    }
}
