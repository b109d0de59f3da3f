//! Task catalogue: names, stage sequences, the 20 points per region, the fixed split, seeded
//! episode draws, bad anatomies.

mod common;

use common::test_tree;
use nav_env::catalogue::{EVAL_TARGETS, POINTS_PER_REGION, TRAIN_TARGETS};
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
fn twenty_evenly_spaced_points_per_region() {
    let c = Catalogue::new(&test_tree()).unwrap();
    let rcca = c.region("rcca").unwrap();
    assert_eq!(rcca.len(), POINTS_PER_REGION);
    // Region 20..80 mm in 20 slices of 3 mm: centres at 21.5, 24.5, ...
    assert!((rcca[0].arc_mm - 21.5).abs() < 1e-12);
    assert!((rcca[19].arc_mm - 78.5).abs() < 1e-12);
    // rcca runs straight up from (20, 0, 302): arc 21.5 -> z = 323.5.
    assert!((rcca[0].point_mm.z - 323.5).abs() < 1e-9);
    assert_eq!(rcca[0].radius_mm, 4.0);
    // A1 has no start region; the other regions are all there.
    assert_eq!(c.regions.len(), 5);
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
fn bad_anatomies_are_named_errors() {
    let mut t = test_tree();
    t.regions.retain(|r| r.name != "lica");
    assert_eq!(
        Catalogue::new(&t).unwrap_err(),
        NavError::MissingRegion {
            anatomy: "nav-test".into(),
            region: "lica".into(),
            task: "A3L".into()
        }
    );
    let mut t = test_tree();
    t.regions[2].end_mm = 500.0;
    assert!(
        matches!(Catalogue::new(&t).unwrap_err(), NavError::BadRegion { ref region, .. } if region == "rcca")
    );
    let mut t = test_tree();
    t.branches[2].radii_mm.pop();
    assert!(matches!(
        Catalogue::new(&t).unwrap_err(),
        NavError::Tree { .. }
    ));
}
