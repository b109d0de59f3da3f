//! The expert against the compliant arterial wall where it used to fail: patient-08's right
//! side, where slow pushing probes slid off the brachiocephalic trunk's ostium at every angle
//! for the whole episode (A2R 0 % over 50 episodes) until scans after two failed ones pushed at
//! twice the speed (crates/nav-env README, "Expert").

use nav_env::{EnvOptions, Expert, NavEnv, SubTask, Task};

#[test]
fn expert_enters_patient_08s_trunk_with_the_compliant_wall() {
    let tree = vessel_tree::VesselTree::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/vessels/patient-08.json"
    ))
    .unwrap();
    let mut options = EnvOptions::evaluation();
    options.devices.wall = rod_sim::WallModel::arterial();
    let mut env = NavEnv::new(tree, options).unwrap();
    for episode in [0, 1] {
        let mut expert = Expert::new(env.options().expert);
        env.reset(Task::Sub(SubTask::A2R), episode).unwrap();
        loop {
            let a = env.act_expert(&mut expert).unwrap();
            let o = env.step(&a).unwrap();
            if o.terminated || o.truncated {
                assert!(
                    o.info.success,
                    "episode {episode}: A2R not reached ({:.1} mm left)",
                    o.info.remaining_path_mm
                );
                assert!(expert.retracts() >= 2, "the slow scans did not fail first");
                break;
            }
        }
    }
}
