//! Reward and termination against hand-computed cases.

use nalgebra::Point3;
use nav_env::reward::{episode_end, target_reached};
use nav_env::{EpisodeEnd, EpisodeLimits, Failure, RewardConfig};

#[test]
fn study_reward_by_hand() {
    let r = RewardConfig::default();
    // Approaching by 5 mm: -0.00015 + 0.005.
    assert!((r.reward(100.0, 95.0, false) - 0.00485).abs() < 1e-15);
    // Moving away by 2 mm: -0.00015 - 0.002.
    assert!((r.reward(95.0, 97.0, false) - (-0.00215)).abs() < 1e-15);
    // Standing still and reaching: -0.00015 + 1.
    assert!((r.reward(3.0, 3.0, true) - 0.99985).abs() < 1e-15);
    // Configurable coefficients (stEVE's: -0.005 per step, 0.001 per mm).
    let s = RewardConfig {
        step_penalty: 0.005,
        path_coefficient_per_mm: 0.001,
        target_bonus: 1.0,
    };
    assert!((s.reward(10.0, 0.0, true) - (1.0 - 0.005 + 0.01)).abs() < 1e-15);
}

#[test]
fn target_sphere_boundary_is_inside() {
    let c = Point3::new(10.0, 0.0, 0.0);
    assert!(target_reached(&Point3::new(13.0, 4.0, 0.0), &c, 5.0));
    assert!(!target_reached(&Point3::new(13.0, 4.0001, 0.0), &c, 5.0));
    assert!(target_reached(&c, &c, 0.1));
}

#[test]
fn termination_and_truncation() {
    let l = EpisodeLimits::TRAIN;
    assert_eq!(l.max_steps, 200);
    assert_eq!(EpisodeLimits::EVAL.max_steps, 1500);
    assert_eq!(episode_end(false, None, 199, l), None);
    let t = episode_end(false, None, 200, l).unwrap();
    assert_eq!(t, EpisodeEnd::Timeout);
    assert!(t.truncated() && !t.terminated());
    // Reaching on the last step is a success, not a timeout; success wins over failure.
    assert_eq!(episode_end(true, None, 200, l), Some(EpisodeEnd::Success));
    assert_eq!(
        episode_end(true, Some(Failure::Simulator), 5, l),
        Some(EpisodeEnd::Success)
    );
    let f = episode_end(false, Some(Failure::LeftTree), 5, l).unwrap();
    assert!(f.terminated() && !f.truncated());
}
