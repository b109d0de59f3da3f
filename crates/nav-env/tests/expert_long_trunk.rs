//! The expert where a long brachiocephalic trunk bows the wire: on the held-out Type III arch
//! heldout-21 and the augmented patient-08 the shaft bows into the ascending aorta while the tip
//! enters the right common carotid. At the old approach slack limit (60 mm) the expert pulled
//! the tip out of the carotid's first 15 mm again and again (A23R 0 of 50 episodes on both); at
//! the default 70 mm it gets through (crates/nav-env README, "The expert's slack limits").

use nav_env::{EnvOptions, Expert, ExpertConfig, NavEnv, Task};

fn heldout(name: &str) -> vessel_tree::VesselTree {
    vessel_tree::VesselTree::load(format!(
        "{}/../../assets/vessels/heldout/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

/// (success, steps) of the expert with `config` on A23R, evaluation episode `episode`.
fn a23r(tree: vessel_tree::VesselTree, config: ExpertConfig, episode: u64) -> (bool, u32) {
    let mut options = EnvOptions::evaluation();
    options.expert = config;
    let mut env = NavEnv::new(tree, options).unwrap();
    let mut expert = Expert::new(config);
    env.reset(Task::A23R, episode).unwrap();
    loop {
        let a = env.act_expert(&mut expert).unwrap();
        let o = env.step(&a).unwrap();
        assert!(o.info.failure.is_none(), "{:?}", o.info.failure);
        if o.terminated || o.truncated {
            return (o.info.success, o.info.step);
        }
    }
}

#[test]
fn at_the_default_slack_limit_the_expert_reaches_the_internal_carotid_past_a_long_trunk() {
    assert_eq!(ExpertConfig::default().slack_limit_mm, 70.0);
    for name in ["heldout-21", "heldout-patient-08-aug"] {
        let (success, steps) = a23r(heldout(name), ExpertConfig::default(), 0);
        assert!(success, "{name}: A23R not reached in {steps} steps");
    }
}

#[test]
fn at_the_old_60_mm_slack_limit_the_expert_pulls_out_of_the_carotid() {
    // The same episode at 60 mm fails: the test above is about the limit, not luck.
    let tighter = ExpertConfig {
        slack_limit_mm: 60.0,
        ..ExpertConfig::default()
    };
    let (success, steps) = a23r(heldout("heldout-21"), tighter, 0);
    assert!(!success, "reached in {steps} steps at 60 mm");
}
