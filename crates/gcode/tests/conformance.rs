//! Acceptance 1: one conformance suite, run against SimMarlin in memory and over a pty.
//! Handshake; 1,000 random step commands whose final firmware position equals the integrated
//! commands within one microstep; move durations within 5 % of the commanded duration wherever
//! the limits allow it.

mod common;

use std::time::Duration;

use common::{Link, connect, sim_position, step_blocking, test_config};
use gcode::{Axis, Clamp, RobotModel, SimConfig, StepCommand};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const STEPS: usize = 1000;
const PERIOD_S: f64 = 1.0 / 7.5;

fn suite(link: Link) {
    let model = RobotModel::study_robot();
    let cfg = SimConfig::from_model(&model);
    let start = [300.0, 0.0, 350.0, 0.0]; // axis order: wire mm, wire deg, catheter mm, catheter deg
    let (mut d, sim) = connect(
        link,
        cfg,
        &sim_position(start[0], start[2], start[1], start[3]),
        test_config(),
    );

    // Handshake: firmware info, capabilities, position adopted from M114.
    let info = d.firmware_info().expect("M115 info");
    assert!(info.get("FIRMWARE_NAME").unwrap().starts_with("Marlin"));
    assert!(
        d.status()
            .capabilities
            .contains(&("EMERGENCY_PARSER".to_string(), true))
    );
    let start_steps = d.commanded_steps();
    assert_eq!(start_steps, [480_000, 0, 560_000, 0]);
    let journal_before = d.journal().len();
    assert!(d.journal().iter().any(|l| l.starts_with("M92 X1600")));
    assert!(d.journal().iter().any(|l| l == "M211 S1"));

    let mut rng = ChaCha8Rng::seed_from_u64(20_260_101);
    let mut integrated = start;
    let mut planned = Vec::with_capacity(STEPS);
    for _ in 0..STEPS {
        let mut v = [0.0; 4];
        for a in Axis::ALL {
            let i = a.index();
            let spec = model.axis(a);
            let noise = rng.random_range(-0.6..0.6) * spec.max_speed_per_s;
            // Pull back towards the start so the walk stays inside the limits and the gap.
            v[i] = (noise - 3.0 * (integrated[i] - start[i]))
                .clamp(-0.7 * spec.max_speed_per_s, 0.7 * spec.max_speed_per_s);
        }
        let cmd = StepCommand {
            velocity: v,
            duration_s: PERIOD_S,
            settle: false,
        };
        let mv = step_blocking(&mut d, &cmd).expect("step accepted");
        assert!(
            mv.clamps
                .iter()
                .all(|c| matches!(c, Clamp::DurationStretched { .. })),
            "unexpected clamp {:?}",
            mv.clamps
        );
        for i in 0..4 {
            integrated[i] += v[i] * PERIOD_S;
        }
        planned.push(mv);
    }
    let rec = d.sync(Duration::from_secs(30)).expect("sync");

    // Final firmware position == integrated commands within one microstep.
    for a in Axis::ALL {
        let i = a.index();
        let spu = model.axis(a).steps_per_unit;
        let fw = rec.firmware_steps[i] as f64 / spu;
        assert!(
            (fw - integrated[i]).abs() <= 1.0 / spu,
            "{link:?} {a}: firmware {fw} vs integrated {}",
            integrated[i]
        );
    }
    assert_eq!(rec.max_mismatch_steps(), 0, "{link:?}: tracked != firmware");

    // Every step was executed once, in order, as journaled.
    let journal: Vec<String> = d.journal().to_vec();
    let executed: Vec<(u32, String)> = sim.with(|s| {
        s.log()
            .executed
            .iter()
            .filter_map(|e| e.line.map(|n| (n, e.text.clone())))
            .collect()
    });
    for (k, (n, text)) in executed.iter().enumerate() {
        assert_eq!(*n as usize, k, "{link:?}: line numbers not consecutive");
        if k > 0 {
            assert_eq!(text, &journal[k - 1]);
        }
    }
    assert_eq!(executed.len(), journal.len() + 1);
    assert!(journal.len() > journal_before + STEPS / 2);

    // Durations: each G1 became one block; compare with the commanded period.
    let blocks = sim.with(|s| s.log().blocks.clone());
    let moves: Vec<_> = planned.iter().filter(|m| m.g1.is_some()).collect();
    assert_eq!(blocks.len(), moves.len(), "{link:?}: one block per G1");
    let mut feasible = 0usize;
    let mut worst = 0.0f64;
    for (b, m) in blocks.iter().zip(&moves) {
        let stretched = m
            .clamps
            .iter()
            .any(|c| matches!(c, Clamp::DurationStretched { .. }));
        if stretched {
            assert!(b.duration_s > PERIOD_S * 0.95);
            continue;
        }
        feasible += 1;
        let err = (b.duration_s - PERIOD_S).abs() / PERIOD_S;
        worst = worst.max(err);
        assert!(
            err <= 0.05,
            "{link:?}: block {b:?} took {} s for a {PERIOD_S} s step",
            b.duration_s
        );
    }
    assert!(
        feasible >= moves.len() * 9 / 10,
        "{link:?}: only {feasible}/{} moves feasible",
        moves.len()
    );
    eprintln!(
        "{link:?}: {} moves, {feasible} within limits, worst duration error {:.4} %, stats {:?}",
        moves.len(),
        worst * 100.0,
        d.status().stats
    );
    drop(d);
    sim.stop();
}

#[test]
fn conformance_in_memory() {
    suite(Link::Memory);
}

#[test]
fn conformance_over_pty() {
    suite(Link::Pty);
}
