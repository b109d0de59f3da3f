//! The expert on generated anatomies of every arch type the generator makes: Type I, II and III,
//! and bovine arches (the LCCA leaving the brachiocephalic trunk 0-10 mm past its origin, so the
//! left route runs arch -> BCT -> LCCA). The shipped anatomies are all Type I/II and none is bovine, so these are the
//! only tests of the left route through the trunk. Seeds and the figures on more of them:
//! crates/nav-env README, "Expert on every arch type".

use nav_env::{EnvOptions, Expert, NavEnv, Task};
use vessel_tree::ArchType;
use vessel_tree::generator::{GeneratorParams, generate};

fn anatomy(arch_type: ArchType, bovine: bool, seed: u64) -> vessel_tree::VesselTree {
    let mut p = GeneratorParams::new(format!("arch-{arch_type:?}-{bovine}-{seed}"), seed);
    p.arch_type = arch_type;
    p.bovine = bovine;
    generate(&p).unwrap()
}

/// Runs the expert through `task` (evaluation split, episode seed `episode`, the study's
/// 1500-step limit) and returns (success, steps, remaining path in mm).
fn run(env: &mut NavEnv, task: Task, episode: u64) -> (bool, usize, f64) {
    let mut expert = Expert::new(env.options().expert);
    env.reset(task, episode).unwrap();
    let mut steps = 0;
    loop {
        let a = env.act_expert(&mut expert).unwrap();
        let o = env.step(&a).unwrap();
        steps += 1;
        assert!(o.info.failure.is_none(), "{task:?}: {:?}", o.info.failure);
        if o.terminated || o.truncated {
            return (o.info.success, steps, o.info.remaining_path_mm);
        }
    }
}

/// The expert reaches the final target of the right and the left femoral-to-ICA tasks (which
/// contain every stage of the other long tasks) on each seed's anatomy.
fn expert_reaches_both_sides(arch_type: ArchType, bovine: bool, seeds: &[u64]) {
    expert_reaches(arch_type, bovine, seeds, &[Task::A123R, Task::A123L]);
}

fn expert_reaches(arch_type: ArchType, bovine: bool, seeds: &[u64], tasks: &[Task]) {
    for &seed in seeds {
        let tree = anatomy(arch_type, bovine, seed);
        assert_eq!(tree.arch_type(), Some(arch_type));
        assert_eq!(tree.bovine(), bovine);
        let lcca = tree.branch_id("lcca").unwrap();
        let lcca_parent = tree.parent(lcca).map(|p| tree.branch(p).name.clone());
        let expected_parent = if bovine { "bct" } else { "aortic_arch" };
        assert_eq!(lcca_parent.as_deref(), Some(expected_parent));
        let mut env = NavEnv::new(tree, EnvOptions::evaluation()).unwrap();
        for &task in tasks {
            let (success, steps, remaining) = run(&mut env, task, 0);
            assert!(
                success,
                "{arch_type:?} bovine={bovine} seed {seed}: {task:?} not reached in {steps} \
                 steps ({remaining:.1} mm left)"
            );
        }
    }
}

#[test]
fn expert_on_type_i_arches() {
    expert_reaches_both_sides(ArchType::TypeI, false, &[1001, 1002]);
}

#[test]
fn expert_on_type_ii_arches() {
    expert_reaches_both_sides(ArchType::TypeII, false, &[1001, 1002]);
}

#[test]
fn expert_on_type_iii_arches() {
    expert_reaches_both_sides(ArchType::TypeIII, false, &[1001, 1002]);
}

#[test]
fn expert_on_bovine_arches() {
    // Bovine Type I: the LCCA leaves the trunk 0-10 mm past the BCT's origin, outside the arch
    // (the generator before issue 19 put its ostium inside the arch's lumen; seed 1003's then
    // defeated the expert's old rules, A23L and A123L 0 % of 20 episodes).
    expert_reaches_both_sides(ArchType::TypeI, true, &[1001, 1003]);
}

#[test]
fn expert_on_bovine_type_ii_and_iii_arches() {
    // The right route only: on bovine Type II and III arches the expert does not engage the
    // LCCA on the trunk (README, "Expert on every arch type"); the left side is the ignored
    // test below.
    expert_reaches(ArchType::TypeII, true, &[1001], &[Task::A123R]);
    expert_reaches(ArchType::TypeIII, true, &[1001], &[Task::A123R]);
}

/// The open part of issue 19: fails today (A123L not reached on bovine Type II seed 1001 and
/// Type III seed 1001); run with `--ignored` when working on the expert.
#[test]
#[ignore = "the expert does not yet engage a bovine LCCA on Type II/III arches (README)"]
fn expert_reaches_the_left_side_of_bovine_type_ii_and_iii_arches() {
    expert_reaches(ArchType::TypeII, true, &[1001], &[Task::A123L]);
    expert_reaches(ArchType::TypeIII, true, &[1001], &[Task::A123L]);
}
