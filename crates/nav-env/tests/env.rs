//! Episodes on the simulator (patient-01 from the generator): determinism, the observation
//! contract (tracked points only; identical when fed from a tracker `TrackedTip`), reward by the
//! formula, localisation agreement with the 3-D truth on expert-driven steps, start-state cache,
//! randomisation, the vectorised environment, misuse errors.

use nav_env::{
    EnvOptions, Expert, NavEnv, NavError, Randomisation, StepOutput, SubTask, Task, VecEnv,
};
use tracker_ipc::values::{DevicePoints, Source, TrackedTip};
use vessel_tree::VesselTree;
use vessel_tree::generator::{find_preset, generate_preset};

fn patient() -> VesselTree {
    generate_preset(&find_preset("patient-01").unwrap()).unwrap()
}

fn options(max_steps: u32) -> EnvOptions {
    let mut o = EnvOptions::evaluation();
    o.limits.max_steps = max_steps;
    o
}

/// Runs the expert for up to `steps` steps; returns the outputs.
fn drive(env: &mut NavEnv, task: Task, seed: u64, steps: usize) -> (Vec<f32>, Vec<StepOutput>) {
    let mut expert = Expert::new(env.options().expert);
    let first = env.reset(task, seed).unwrap();
    let mut outs = Vec::new();
    for _ in 0..steps {
        let a = env.act_expert(&mut expert).unwrap();
        let o = env.step(&a).unwrap();
        let end = o.terminated || o.truncated;
        outs.push(o);
        if end {
            break;
        }
    }
    (first.to_vec(), outs)
}

#[test]
fn same_seed_same_bits() {
    let tree = patient();
    let mut a = NavEnv::new(tree.clone(), options(1500)).unwrap();
    let mut b = NavEnv::new(tree, options(1500)).unwrap();
    let (fa, oa) = drive(&mut a, Task::A123R, 3, 120);
    let (fb, ob) = drive(&mut b, Task::A123R, 3, 120);
    assert_eq!(fa, fb);
    assert_eq!(oa.len(), ob.len());
    for (x, y) in oa.iter().zip(&ob) {
        assert_eq!(x.observation, y.observation);
        assert_eq!(x.reward.to_bits(), y.reward.to_bits());
        assert_eq!(x.info, y.info);
    }
    // A different seed draws a different target: different observations.
    let (_, oc) = drive(&mut b, Task::A123R, 4, 5);
    assert_ne!(oa[4].observation[12..14], oc[4].observation[12..14]);
}

#[test]
fn observation_reward_and_info_follow_their_definitions() {
    let o = options(1500);
    let mut env = NavEnv::new(patient(), o.clone()).unwrap();
    let mut expert = Expert::new(o.expert);
    let first = env.reset(Task::A12R, 0).unwrap();
    let bounds = env.image_bounds();
    // The box: the projected centerline's bounding box, widened by 10 % of its extent per side.
    // The environment projects the centerline resampled at 1 mm, which may cut a corner of a
    // bend by a fraction of a millimetre; hence the tolerance against the raw points.
    let (mut low, mut high) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for b in env.tree().branches() {
        for p in &b.points_mm {
            let q = o.carm.project(rod_sim::V3::new(p.x, p.y, p.z));
            for axis in 0..2 {
                low[axis] = low[axis].min(q[axis]);
                high[axis] = high[axis].max(q[axis]);
            }
        }
    }
    for axis in 0..2 {
        let margin = 0.1 * (high[axis] - low[axis]);
        assert!(
            (bounds.low[axis] - (low[axis] - margin)).abs() < 0.5,
            "{bounds:?}"
        );
        assert!(
            (bounds.high[axis] - (high[axis] + margin)).abs() < 0.5,
            "{bounds:?}"
        );
    }
    // First step: "previous" points equal the current ones, no previous action.
    assert_eq!(first[0..6], first[6..12]);
    assert_eq!(first[14..18], [0.0; 4]);
    let mut steps: Vec<([f32; 4], StepOutput)> = Vec::new();
    for _ in 0..60 {
        let a = env.act_expert(&mut expert).unwrap();
        steps.push((a, env.step(&a).unwrap()));
    }
    for k in 1..steps.len() {
        let (action, out) = &steps[k];
        let previous = &steps[k - 1].1;
        // What the robot loop would receive: a TrackedTip with f32 image coordinates.
        let pts: Vec<[f32; 2]> = out
            .info
            .tracked
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32])
            .collect();
        let tip = TrackedTip {
            sequence: k as u64,
            capture_time_ns: 0,
            source: Source::Simulation,
            image_size_mm: [400.0, 400.0],
            guidewire: DevicePoints::new(&pts, 1.0).unwrap(),
            catheter: DevicePoints::new(&[], 0.0).unwrap(),
        };
        let p = tip.guidewire.points_mm();
        let tracked = [0, 1, 2].map(|i| [f64::from(p[i][0]), f64::from(p[i][1])]);
        assert_eq!(tracked, out.info.tracked, "the f32 round trip is exact");
        // The observation from its definition (README, "Observation"), not from the builder:
        // each image coordinate mapped linearly onto [-1, 1] across the box, clamped; the
        // points now, the points of the previous step, the target, the previous action.
        let t = out.info.decision.target.point_mm;
        let target = o.carm.project(rod_sim::V3::new(t.x, t.y, t.z));
        let norm = |p: [f64; 2], axis: usize| {
            (2.0 * (p[axis] - bounds.low[axis]) / (bounds.high[axis] - bounds.low[axis]) - 1.0)
                .clamp(-1.0, 1.0)
        };
        let mut expected = Vec::with_capacity(18);
        for p in tracked
            .iter()
            .chain(&previous.info.tracked)
            .chain([&target])
        {
            expected.extend([norm(*p, 0), norm(*p, 1)]);
        }
        expected.extend(action.map(|x| f64::from(x.clamp(-1.0, 1.0))));
        assert_eq!(expected.len(), out.observation.len());
        for (i, (got, want)) in out.observation.iter().zip(&expected).enumerate() {
            assert!(
                (f64::from(*got) - want).abs() < 1e-6,
                "step {k}, value {i}: {got} but the definition gives {want}"
            );
        }
        // Reward by the study's formula from the reported path lengths.
        let expect = -0.00015
            - 0.001 * (out.info.remaining_path_mm - previous.info.remaining_path_mm)
            + if out.info.success { 1.0 } else { 0.0 };
        assert!((out.reward - expect).abs() < 1e-12, "step {k}");
        assert!(out.observation.iter().all(|x| (-1.0..=1.0).contains(x)));
        assert!(out.info.max_wall_force_n >= out.info.wall_force_n);
        assert_eq!(
            out.info.tip_region,
            SubTask::A1,
            "the first 60 steps stay below the A1 target"
        );
        assert_eq!(out.info.active, SubTask::A1);
    }
}

#[test]
fn localisation_agrees_with_the_truth_on_expert_steps() {
    // A1 from the groin, and both whole long tasks: round the arch past the side branches'
    // mouths (where a tip lies in two lumens at once) and up to the internal carotids. And A3R
    // on patient-09, whose internal and external carotids overlap in the image for 15 mm past
    // the fork (without the wire-shape term and the route prior: 93 % on these seeds).
    let cases = [
        ("patient-01", Task::Sub(SubTask::A1)),
        ("patient-01", Task::A123R),
        ("patient-01", Task::A123L),
        ("patient-09", Task::Sub(SubTask::A3R)),
    ];
    for (anatomy, task) in cases {
        let tree = generate_preset(&find_preset(anatomy).unwrap()).unwrap();
        for (noise, needed) in [(0.0, 0.99), (0.5, 0.95)] {
            let mut o = options(1500);
            o.randomisation.tracking_noise_mm = noise;
            let mut env = NavEnv::new(tree.clone(), o).unwrap();
            let (mut steps, mut agree) = (0usize, 0usize);
            for seed in 0..2 {
                let (_, outs) = drive(&mut env, task, seed, 1500);
                assert!(outs.last().unwrap().info.success, "{task:?} seed {seed}");
                steps += outs.len();
                agree += outs.iter().filter(|o| o.info.localisation_agrees).count();
            }
            let rate = agree as f64 / steps as f64;
            assert!(
                rate >= needed,
                "{anatomy} {task:?}, noise {noise} mm: agreement {rate:.4} over {steps} steps"
            );
        }
    }
}

#[test]
fn start_states_are_cached_and_reproducible() {
    let mut o = options(20);
    o.start_state_steps = 150;
    let mut env = NavEnv::new(patient(), o).unwrap();
    let a = env.reset(Task::Sub(SubTask::A3R), 5).unwrap();
    assert_eq!(env.cached_start_states(), 1);
    let sa = env.simulator().unwrap().state().bit_hash();
    let b = env.reset(Task::Sub(SubTask::A3R), 5).unwrap();
    assert_eq!(env.cached_start_states(), 1);
    assert_eq!(a, b);
    assert_eq!(sa, env.simulator().unwrap().state().bit_hash());
    // The devices are inserted (the start is in the right common carotid, far from the sheath).
    assert!(env.simulator().unwrap().state().insertion_mm[0] > 300.0);
}

#[test]
fn randomised_episodes_are_deterministic_per_seed() {
    let mut o = options(30);
    o.randomisation = Randomisation {
        augment_anatomy: true,
        friction_range: Some([0.05, 0.2]),
        stiffness_scale_range: Some([0.8, 1.2]),
        tracking_noise_mm: 0.5,
        tracking_latency_frames: 2,
        dropped_frame_probability: 0.1,
    };
    let tree = patient();
    let mut a = NavEnv::new(tree.clone(), o.clone()).unwrap();
    let mut b = NavEnv::new(tree, o).unwrap();
    let (fa, oa) = drive(&mut a, Task::A12L, 9, 30);
    let (fb, ob) = drive(&mut b, Task::A12L, 9, 30);
    assert_eq!(fa, fb);
    assert_eq!(oa, ob);
    // Latency: with 2 frames of delay the first tracked frames repeat the start.
    assert_eq!(oa[0].info.tracked, oa[1].info.tracked);
}

#[test]
fn vectorised_threads_equal_sequential() {
    let tree = patient();
    let make = || {
        VecEnv::new(
            (0..2)
                .map(|_| NavEnv::new(tree.clone(), options(50)).unwrap())
                .collect(),
        )
    };
    let (mut seq, mut par) = (make(), make());
    let episodes = [(Task::A12R, 1), (Task::A123L, 2)];
    assert_eq!(seq.reset(&episodes).unwrap(), par.reset(&episodes).unwrap());
    for k in 0..15 {
        let actions = [[0.5, 0.3, 0.2, 0.0], [0.6, -0.4, 0.1, 0.0]];
        let a = seq.step(&actions, 1).unwrap();
        let b = par.step(&actions, 2).unwrap();
        assert_eq!(a, b, "step {k}");
    }
    assert!(matches!(
        seq.step(&[[0.0; 4]], 1),
        Err(NavError::Unpaired { .. })
    ));
}

#[test]
fn misuse_is_a_typed_error() {
    let mut env = NavEnv::new(patient(), options(3)).unwrap();
    assert_eq!(env.step(&[0.0; 4]).unwrap_err(), NavError::NoEpisode);
    env.reset(Task::A12R, 0).unwrap();
    for _ in 0..3 {
        env.step(&[1.0, 0.0, 0.0, 0.0]).unwrap();
    }
    // Truncated after 3 steps: stepping on is an error, not a silent continuation.
    assert_eq!(env.step(&[0.0; 4]).unwrap_err(), NavError::NoEpisode);
    let r = env.record().unwrap();
    assert_eq!(r.steps, 3);
    // A NaN action ends the episode as an agent failure.
    env.reset(Task::A12R, 0).unwrap();
    let out = env.step(&[f32::NAN, 0.0, 0.0, 0.0]).unwrap();
    assert!(out.terminated);
    assert_eq!(out.info.failure, Some(nav_env::Failure::Agent));
    let mut o = options(3);
    o.randomisation.dropped_frame_probability = 1.5;
    assert!(matches!(
        NavEnv::new(patient(), o).unwrap_err(),
        NavError::BadConfig { .. }
    ));
}

/// The expert reaches `task`'s target on patient-01 (seed 0) within `steps`, with no failure.
fn expert_reaches(task: Task, steps: usize) {
    let mut env = NavEnv::new(patient(), options(steps as u32)).unwrap();
    let (_, outs) = drive(&mut env, task, 0, steps);
    let last = outs.last().unwrap();
    assert!(
        last.info.success,
        "{task:?} not reached in {} steps (remaining {:.1} mm, failure {:?})",
        outs.len(),
        last.info.remaining_path_mm,
        last.info.failure
    );
    assert!(outs.iter().all(|o| o.info.failure.is_none()));
}

#[test]
fn expert_reaches_the_left_common_carotid_round_the_arch() {
    // A2L: up the descending aorta past the left subclavian (tip turned away from its ostium)
    // into the left common carotid, whose ostium leans back against the direction of travel and
    // is engaged by the scan's pull-back probes.
    expert_reaches(Task::Sub(SubTask::A2L), 800);
}

#[test]
fn expert_reaches_the_right_common_carotid_through_the_bct() {
    // A2R: the brachiocephalic trunk leaves the top of the arch; its mouth is engaged by the
    // scan's 12 mm/s pushing probes (with rod-sim's old lumen search they had to go at full
    // speed, see the README).
    expert_reaches(Task::Sub(SubTask::A2R), 800);
}

#[test]
fn expert_runs_the_whole_right_long_task_with_the_tsm() {
    // A123R: femoral access to the right internal carotid, three sub-tasks chained by the TSM.
    expert_reaches(Task::A123R, 1500);
}

fn preset(name: &str) -> VesselTree {
    generate_preset(&find_preset(name).unwrap()).unwrap()
}

#[test]
fn several_anatomies_draw_one_per_episode_and_one_matches_its_own_env() {
    let trees = vec![patient(), preset("patient-04"), preset("phantom")];
    let mut multi = NavEnv::with_anatomies(trees, options(40)).unwrap();
    assert_eq!(multi.anatomies(), ["patient-01", "patient-04", "phantom"]);
    let drawn: Vec<usize> = (0..24)
        .map(|s| {
            multi.reset(Task::A12R, s).unwrap();
            multi.episode_anatomy().unwrap()
        })
        .collect();
    // Every anatomy comes up, and the draw is a function of the seed.
    assert!((0..3).all(|i| drawn.contains(&i)), "{drawn:?}");
    let mut again = NavEnv::with_anatomies(
        vec![patient(), preset("patient-04"), preset("phantom")],
        options(40),
    )
    .unwrap();
    for (s, &i) in drawn.iter().enumerate() {
        again.reset(Task::A12R, s as u64).unwrap();
        assert_eq!(again.episode_anatomy(), Some(i));
    }
    // The episode on the drawn anatomy is that anatomy's own environment's episode, bit for bit
    // (the draw uses a stream of its own), and its record names it.
    let seed = drawn.iter().position(|&i| i == 1).unwrap() as u64;
    let mut solo = NavEnv::new(preset("patient-04"), options(40)).unwrap();
    let (fm, om) = drive(&mut multi, Task::A12R, seed, 40);
    let (fs, os) = drive(&mut solo, Task::A12R, seed, 40);
    assert_eq!(fm, fs);
    assert_eq!(om, os);
    assert_eq!(multi.record().unwrap(), solo.record().unwrap());
    assert_eq!(multi.record().unwrap().anatomy, "patient-04");
    // reset_on picks the anatomy; an index past the list is a typed error.
    multi.reset_on(Task::A12R, seed, 2).unwrap();
    assert_eq!(multi.anatomy(), "phantom");
    assert!(matches!(
        multi.reset_on(Task::A12R, 0, 3),
        Err(NavError::Unpaired { .. })
    ));
    assert!(matches!(
        NavEnv::with_anatomies(Vec::new(), options(40)),
        Err(NavError::Unpaired { .. })
    ));
}

#[test]
fn reset_info_and_final_observation() {
    let mut env = NavEnv::new(patient(), options(30)).unwrap();
    let first = env.reset(Task::Sub(SubTask::A2R), 5).unwrap();
    let info = env.info().unwrap().clone();
    assert_eq!(info.step, 0);
    assert_eq!(info.path_ratio, 1.0);
    assert!(info.remaining_path_mm > 50.0);
    assert_eq!((info.wall_force_n, info.max_wall_force_n), (0.0, 0.0));
    assert_eq!((info.tip_region, info.active), (SubTask::A2R, SubTask::A2R));
    assert!(info.localisation_agrees && !info.success && info.failure.is_none());
    assert_eq!(Some(&info.decision), env.decision());
    assert_eq!(env.observation(), Some(&first));
    let mut expert = Expert::new(env.options().expert);
    let mut last = None;
    while last
        .as_ref()
        .is_none_or(|o: &StepOutput| !(o.terminated || o.truncated))
    {
        let a = env.act_expert(&mut expert).unwrap();
        let o = env.step(&a).unwrap();
        assert_eq!(env.info(), Some(&o.info));
        assert_eq!(env.observation(), Some(&o.observation));
        last = Some(o);
    }
    let record = env.record().unwrap();
    assert_eq!(
        record.final_observation.as_deref(),
        Some(&last.unwrap().observation[..])
    );
}

#[test]
fn rendered_frame_shows_the_devices_and_the_target() {
    use nav_env::render::{CATHETER, GUIDEWIRE, TARGET, TRACKED};
    let mut env = NavEnv::new(patient(), options(30)).unwrap();
    assert_eq!(env.render(64, 64).unwrap_err(), NavError::NoEpisode);
    env.reset(Task::Sub(SubTask::A2R), 0).unwrap();
    let frame = env.render(300, 400).unwrap();
    assert_eq!(
        (frame.width, frame.height, frame.rgb.len()),
        (300, 400, 300 * 400 * 3)
    );
    let count = |c: [u8; 3]| {
        (0..frame.height)
            .flat_map(|y| (0..frame.width).map(move |x| (x, y)))
            .filter(|&(x, y)| frame.get(x, y) == c)
            .count()
    };
    assert!(count(GUIDEWIRE) > 50 && count(CATHETER) > 20);
    assert!(count(TARGET) > 10 && count(TRACKED) > 10);
    // The tracked tip's dot is where the view maps the tracked tip.
    let view = env.render_view(300, 400).unwrap();
    let tip = view.pixel(env.info().unwrap().tracked[0]);
    assert_eq!(frame.get(tip[0] as u32, tip[1] as u32), TRACKED);
    // Deterministic, and the anatomy layer is the frame without the overlay.
    assert_eq!(env.render(300, 400).unwrap(), frame);
    let layer = env.render_anatomy(&view);
    assert_eq!(layer.get(0, 0), frame.get(0, 0));
    assert!(matches!(
        env.render(8, 400),
        Err(NavError::BadConfig { .. })
    ));
}
