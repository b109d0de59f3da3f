//! Task catalogue: names, stage sequences, the 20 points per region, the fixed split, seeded
//! episode draws, bad anatomies.

mod common;

use common::{test_parts, test_tree};
use nav_env::catalogue::{EVAL_TARGETS, POINTS_PER_REGION, REGION_SEED, TRAIN_TARGETS};
use nav_env::{Catalogue, NavError, Split, SubTask, Task};

#[test]
fn tasks_parse_and_chain_sub_tasks() {
    assert_eq!("A123R".parse::<Task>().unwrap(), Task::A123R);
    assert_eq!("a2l".parse::<Task>().unwrap(), Task::Sub(SubTask::A2L));
    assert_eq!(
        Task::A123L.stages(),
        &[SubTask::A1, SubTask::A2L, SubTask::A3L]
    );
    assert_eq!(Task::A23R.stages(), &[SubTask::A2R, SubTask::A3R]);
    assert_eq!(Task::all().len(), 11);
    assert!(matches!(
        "A4".parse::<Task>(),
        Err(NavError::UnknownTask { .. })
    ));
    for t in Task::all() {
        assert_eq!(t.name().parse::<Task>().unwrap(), t);
        // Consecutive stages hand over: each stage starts where the previous one's target is.
        for w in t.stages().windows(2) {
            assert_eq!(w[1].start_region(), Some(w[0].target_region()));
        }
    }
}

#[test]
fn twenty_points_per_region_from_vessel_tree_sampling() {
    let tree = test_tree();
    let c = Catalogue::new(&tree).unwrap();
    let rcca = c.region("rcca").unwrap();
    assert_eq!(rcca.len(), POINTS_PER_REGION);
    let expect = tree.sample_region("rcca", 20, REGION_SEED).unwrap();
    for (p, l) in rcca.iter().zip(&expect) {
        assert_eq!(p.arc_mm, l.arclength_mm);
        // Region rcca is 20..80 mm of a straight branch from (20, 0, 302) going up, radius 4.
        assert!((20.0..=80.0).contains(&p.arc_mm));
        assert!((p.point_mm.z - (302.0 + p.arc_mm)).abs() < 1e-9);
        assert_eq!(p.radius_mm, 4.0);
        assert_eq!(p.branch, "rcca");
    }
    // Points spread over the interval (not all in one place).
    let (lo, hi) = rcca.iter().fold((f64::MAX, f64::MIN), |(a, b), p| {
        (a.min(p.arc_mm), b.max(p.arc_mm))
    });
    assert!(hi - lo > 30.0);
    // A1 has no start region; the other five regions are all there.
    assert_eq!(c.regions.len(), 5);
    // Pure function of the anatomy.
    assert_eq!(c, Catalogue::new(&tree).unwrap());
}

#[test]
fn split_is_fixed_disjoint_and_complete() {
    let mut all: Vec<usize> = TRAIN_TARGETS.iter().chain(&EVAL_TARGETS).copied().collect();
    all.sort();
    assert_eq!(all, (0..20).collect::<Vec<_>>());
    let c = Catalogue::new(&test_tree()).unwrap();
    for seed in 0..200 {
        let e = c.episode(Task::A123R, Split::Eval, seed);
        assert!(e.targets.iter().all(|t| EVAL_TARGETS.contains(&t.index)));
        let t = c.episode(Task::A123R, Split::Train, seed);
        assert!(t.targets.iter().all(|t| TRAIN_TARGETS.contains(&t.index)));
    }
}

#[test]
fn episodes_are_reproducible_from_the_seed() {
    let c = Catalogue::new(&test_tree()).unwrap();
    let a = c.episode(Task::A23L, Split::Eval, 42);
    assert_eq!(a, c.episode(Task::A23L, Split::Eval, 42));
    assert_eq!(a.targets.len(), 2);
    assert_eq!(a.targets[0].branch, "lcca");
    assert_eq!(a.targets[1].branch, "lica");
    assert_eq!(a.start.as_ref().unwrap().branch, "aorta");
    assert!(c.episode(Task::A12R, Split::Eval, 1).start.is_none());
    // Different seeds draw different episodes (over 50 seeds, many distinct ones).
    let mut distinct: Vec<_> = (0..50)
        .map(|s| {
            let e = c.episode(Task::A23L, Split::Eval, s);
            (
                e.start.unwrap().index,
                e.targets[0].index,
                e.targets[1].index,
            )
        })
        .collect();
    distinct.sort();
    distinct.dedup();
    assert!(distinct.len() > 30, "{}", distinct.len());
}

#[test]
fn a_missing_region_is_a_named_error() {
    let mut parts = test_parts();
    parts.regions.retain(|r| r.name != "lica");
    let t = parts.build().unwrap();
    assert_eq!(
        Catalogue::new(&t).unwrap_err(),
        NavError::MissingRegion {
            anatomy: "nav-test".into(),
            region: "lica".into(),
            task: "A3L".into()
        }
    );
}
