//! Acceptance 4: a golden hash of the state bits after a fixed 500-step two-device scenario,
//! and snapshot -> restore -> continue == uninterrupted continue, bit for bit.

mod common;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rod_sim::{Action, DeviceAction, DeviceSet, SimParams, Simulator, TubeNetwork};

/// Scripted actions: mostly advancing, with rotation and occasional retraction, from a seed.
fn actions(n: usize, seed: u64) -> Vec<Action> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| Action {
            guidewire: DeviceAction {
                translation_mm_s: rng.random_range(-15.0..40.0),
                rotation_deg_s: rng.random_range(-180.0..180.0),
            },
            catheter: DeviceAction {
                translation_mm_s: rng.random_range(-15.0..40.0),
                rotation_deg_s: rng.random_range(-90.0..90.0),
            },
        })
        .collect()
}

fn sim() -> Simulator<TubeNetwork> {
    Simulator::new(
        common::y_bifurcation(),
        DeviceSet::preset("paper").unwrap(),
        SimParams::default(),
    )
}

/// Golden value of `SimState::bit_hash` after the 500 steps below (x86_64, Rust's std libm calls).
/// Changing the physics changes it on purpose: update it in the same commit, saying why.
/// Last change: no edge between two vessels that are neither one nor parent and child may cross
/// the tissue between them, and a node re-gridded between two such vessels takes a vessel next
/// to its neighbour's (README, "Tunnelled nodes", rules 4 and 5; this scenario's Y has two
/// sibling children; was 0xbadc_0a4d_43cc_4b6e). Before that: the stretch penalty's axial force
/// capped at 20 N (`SolverParams::axial_force_cap_n`; was 0xfca5_1fb7_a600_4db7). The drive slip
/// and the compliant wall (rigid here) left it unchanged.
const GOLDEN: u64 = 0x4002_940b_972d_6805;

#[test]
fn golden_hash_after_500_steps() {
    let mut s = sim();
    for a in actions(500, 7) {
        let r = s.step(&a);
        assert!(r.max_penetration_mm.is_finite());
    }
    let h = s.state().bit_hash();
    assert_eq!(
        h, GOLDEN,
        "state hash {h:#018x} differs from the golden value"
    );
}

#[test]
fn snapshot_restore_continue_equals_continue() {
    let acts = actions(200, 11);
    let mut a = sim();
    for act in &acts[..100] {
        a.step(act);
    }
    let snap = a.snapshot();
    for act in &acts[100..] {
        a.step(act);
    }
    let mut b = sim();
    b.restore(&snap).unwrap();
    for act in &acts[100..] {
        b.step(act);
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(a.state().bit_hash(), b.state().bit_hash());
    // And a second identical run from scratch gives the same bits.
    let mut c = sim();
    for act in &acts {
        c.step(act);
    }
    assert_eq!(c.state().bit_hash(), a.state().bit_hash());
}

/// Golden value of the same 500 steps against the compliant arterial wall, whose solves run the
/// `CompliantSolve` schedule (frozen walls, containment rounds, balls at the joints).
/// Last change: the edge rules against tunnelled nodes, as for [`GOLDEN`] (README, "Tunnelled
/// nodes", rules 4 and 5; was 0x4da7_21bf_e07f_55c6). Before that: unconverged substeps split
/// in two and solved again (`SimParams::split_depth` 2; was 0xbc1c_3255_78a5_11db; rules 1-3
/// against tunnelled nodes left it and [`GOLDEN`] unchanged), and the schedule (was the rigid
/// wall's lagged one).
const GOLDEN_COMPLIANT: u64 = 0x7f9e_a516_fad9_a5cb;

#[test]
fn golden_hash_after_500_steps_with_the_compliant_wall() {
    let mut devices = DeviceSet::preset("paper").unwrap();
    devices.wall = rod_sim::WallModel::arterial();
    let run = || {
        let mut s = Simulator::new(
            common::y_bifurcation(),
            devices.clone(),
            SimParams::default(),
        );
        for a in actions(500, 7) {
            let r = s.step(&a);
            assert!(r.max_penetration_mm.is_finite());
        }
        s.state().bit_hash()
    };
    let h = run();
    assert_eq!(h, run(), "two runs differ");
    assert_eq!(
        h, GOLDEN_COMPLIANT,
        "state hash {h:#018x} differs from the golden value"
    );
}
