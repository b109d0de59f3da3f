//! Issue 18's ridge jam under a learned policy, end to end: an A2R agent (trained with the
//! generated anatomies at 1,000-step episodes, `assets/train/hm-marl-10-gen-long.toml`; the
//! exported weights in `tests/fixtures/ridge-a2r/`) loops the wire through the left subclavian's
//! and left common carotid's mouths on patient-04 (seed 2, compliant wall, drive slip). Where
//! no old node around it lies in the arch, rule 5 of rod-sim's tunnel guard (README, "Tunnelled
//! nodes") keeps a re-gridded node's carotid piece beside a subclavian node, the barrier holds the
//! pair across the ridge from step 1,356 on and the episode reports 480.6 N (edges stretched
//! 4.7 x, every solve converged). Taking the common parent there removed it (2.6 N) but made the
//! expert miss A123R on a generated Type III arch (`tests/arch_types.rs`), so the fix is not in;
//! the test stays as the reproduction, ignored until rod-sim holds it (issue 18).

use control::PolicyAgent;
use nav_env::eval::{Controller, agents_for, run_episode};
use nav_env::{EnvOptions, Mode, NavEnv, SubTask, Task};

#[test]
#[ignore = "issue 18: the ridge jam is not fixed yet (480.6 N; rod-sim README, \"Not solved\")"]
fn the_looped_wire_over_the_ridge_stays_below_the_force_bound() {
    let dir = std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/ridge-a2r"
    ));
    let anatomy = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/vessels/patient-04.json"
    );
    let tree = vessel_tree::VesselTree::load(anatomy).unwrap();
    let mut options = EnvOptions::evaluation().with_walls_and_slip(true, true);
    options.mode = Mode::Hm;
    let mut env = NavEnv::new(tree, options).unwrap();
    let task = Task::Sub(SubTask::A2R);
    let mut agents = agents_for(Mode::Hm, task, |name| {
        PolicyAgent::load(&dir, name).map(|a| Box::new(a) as Box<dyn tsm::Agent>)
    })
    .unwrap();
    let record = run_episode(&mut env, task, 2, &mut Controller::Agents(&mut agents)).unwrap();
    // The wire does loop through both mouths and back (the episode times out on the full
    // 1,500 steps), so the jam's configuration is reached, not avoided.
    assert_eq!(record.steps, 1500, "{record:?}");
    // Issue 18's bound: the stepper robot's drives grip at 2-4 N, and a converged rod pressed by
    // them reports tens of newtons at most (rod-sim README, "Bounds").
    assert!(
        record.max_wall_force_n.is_finite() && record.max_wall_force_n < 100.0,
        "largest wall force {} N",
        record.max_wall_force_n
    );
}
