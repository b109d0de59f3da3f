//! Issue 18's property: adversarial action sequences of 1,500 steps (full-speed push-only with a
//! wandering wire rotation, uniformly random commands, and a full-speed push followed by a slow
//! retraction of both devices with the wire spinning: the pattern of the learned policies that
//! reached 16,000 N, rod-sim README) on several anatomies, with the rigid and the compliant
//! wall, keep every value finite, every node inside the tree, and every per-node wall force
//! below a stated bound.
//!
//! The bound: a node's wall force is at most the rod's normal force on it, made of the axial
//! forces of its two edges (each capped at `SolverParams::axial_force_cap_n` = 20 N) and its
//! bending terms; 100 N is twice the cap plus a margin for bending (the forces these sequences
//! reach, and reached before the cap: rod-sim README, "Drive slip").

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rod_sim::{Action, DeviceSet, SimParams, Simulator, SolveStatus, TubeNetwork, WallModel};

const STEPS: usize = 1500;
const BOUND_N: f64 = 100.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Pattern {
    PushOnly,
    Random,
    /// 750 steps push-only, then 750 retracting both at 0.15 of full speed, the wire spinning.
    PushThenPull,
}

fn run(anatomy: &str, pattern: Pattern, wall: WallModel, seed: u64, grip: [f64; 2]) {
    let path = format!(
        "{}/../../assets/vessels/{anatomy}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let tree = vessel_tree::VesselTree::load(&path).unwrap();
    let net = TubeNetwork::from_vessel_tree(&tree);
    let mut devices = DeviceSet::preset("realistic").unwrap();
    devices.wall = wall;
    let params = SimParams {
        drive_grip_n: grip,
        ..SimParams::default()
    };
    assert_eq!(params.solver.axial_force_cap_n, 20.0);
    let mut sim = Simulator::new(net.clone(), devices, params);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut worst = 0.0f64;
    let mut worst_at = (0, SolveStatus::Converged);
    for k in 0..STEPS {
        let mut u = || rng.random_range(-1.0..=1.0f64);
        let a = match pattern {
            Pattern::PushOnly => [1.0, 0.25 * u(), 1.0, 0.0],
            Pattern::Random => [u(), u(), u(), u()],
            Pattern::PushThenPull if k < STEPS / 2 => [1.0, 0.25 * u(), 1.0, 0.0],
            Pattern::PushThenPull => [-0.15, 1.0, -0.15, 0.0],
        };
        let r = sim.step(&Action::from_speeds([
            40.0 * a[0],
            180.0 * a[1],
            40.0 * a[2],
            180.0 * a[3],
        ]));
        let walls = if wall.is_compliant() {
            "compliant"
        } else {
            "rigid"
        };
        let what = format!("{anatomy}, {pattern:?}, {walls} wall, step {k}");
        assert!(
            r.max_contact_force_n.is_finite(),
            "{what}: force not finite"
        );
        assert!(
            r.max_contact_force_n <= BOUND_N,
            "{what}: wall force {} N",
            r.max_contact_force_n
        );
        assert!(
            r.max_penetration_mm <= 0.1,
            "{what}: penetration {}",
            r.max_penetration_mm
        );
        let st = sim.state();
        assert!(
            st.nodes.iter().all(|p| p.is_finite()),
            "{what}: node not finite"
        );
        assert!(
            st.contact_force_n
                .iter()
                .all(|f| f.is_finite() && *f <= BOUND_N)
        );
        if r.max_contact_force_n > worst {
            worst = r.max_contact_force_n;
            worst_at = (k, r.status);
        }
    }
    // Every node inside the (yielded) tree, checked against the whole network at the end.
    for (i, p) in sim.nodes().iter().enumerate() {
        assert!(
            net.global_clearance_yielded(*p, &wall) > -0.2,
            "{anatomy}: node {i} outside the tree"
        );
    }
    let walls = if wall.is_compliant() {
        "compliant"
    } else {
        "rigid"
    };
    let (k, status) = worst_at;
    eprintln!(
        "{anatomy}, {pattern:?}, {walls} wall: largest wall force {worst:.2} N (step {k}, {status:?})"
    );
}

#[test]
fn push_only_sequences_stay_bounded_with_rigid_walls() {
    for anatomy in ["patient-01", "patient-07", "phantom"] {
        run(anatomy, Pattern::PushOnly, WallModel::RIGID, 7, [0.0; 2]);
    }
}

#[test]
fn push_only_sequences_stay_bounded_with_compliant_walls() {
    // With the study robot's drive slip too.
    for anatomy in ["patient-02", "phantom"] {
        run(
            anatomy,
            Pattern::PushOnly,
            WallModel::arterial(),
            7,
            rod_sim::STUDY_ROBOT_GRIP_N,
        );
    }
}

#[test]
fn random_sequences_stay_bounded() {
    for (anatomy, wall) in [
        ("patient-02", WallModel::RIGID),
        ("patient-07", WallModel::arterial()),
    ] {
        run(anatomy, Pattern::Random, wall, 11, [0.0; 2]);
    }
}

#[test]
fn retracting_a_jammed_device_stays_bounded() {
    // The compliant wall with the drive slip (the physical setting: without the slip a drive
    // that cannot slip pulls a held device until its capped edges stretch, rod-sim README), and
    // the rigid wall without it.
    for anatomy in ["patient-01", "phantom"] {
        run(
            anatomy,
            Pattern::PushThenPull,
            WallModel::arterial(),
            5,
            rod_sim::STUDY_ROBOT_GRIP_N,
        );
    }
    run(
        "patient-01",
        Pattern::PushThenPull,
        WallModel::RIGID,
        5,
        [0.0; 2],
    );
}
