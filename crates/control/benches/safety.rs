//! Latency of the safety filter per tick: p50 / p99 / max over 10,000 ticks (criterion reports
//! means and medians; a real-time loop cares about the tail, so this harness times each call).
//!
//!     cargo bench -p control --bench safety            # table
//!     cargo bench -p control --bench safety -- --json  # one JSON object
//!
//! Ticks come from a seeded random walk of agent commands near the limits, so about half of
//! them need the QP (the rest pass unchanged); both kinds are reported apart and together.

use std::hint::black_box;
use std::time::Instant;

use control::safety::{FilterInput, FilterOutcome, OperatorBound, SafetyFilter, SafetyLimits};
use gcode::RobotModel;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const TICKS: usize = 10_000;
const DT: f64 = 1.0 / 7.5;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[k]
}

fn main() {
    let json = std::env::args().any(|a| a == "--json");
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robot/study-robot.toml"
    );
    let robot = RobotModel::load(std::path::Path::new(path)).expect("robot model");
    let limits = SafetyLimits::from_robot(&robot, [40.0, 180.0, 40.0, 180.0], [1500.0, 900.0]);
    let mut filter = SafetyFilter::new(limits).expect("filter");
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut position = [300.0, 0.0, 280.0, 0.0];
    let mut previous = [0.0; 4];
    let (mut passed, mut solved, mut held) = (Vec::new(), Vec::new(), Vec::new());
    // Warm-up: first calls touch cold caches and clarabel's lazily sized buffers.
    for _ in 0..200 {
        let input = FilterInput {
            desired: [50.0, 200.0, -50.0, 0.0],
            previous,
            position,
            dt_s: DT,
            operator: OperatorBound::Free,
        };
        black_box(filter.filter(&input));
    }
    for _ in 0..TICKS {
        let desired: [f64; 4] = [
            rng.random_range(-60.0..60.0),
            rng.random_range(-250.0..250.0),
            rng.random_range(-60.0..60.0),
            rng.random_range(-250.0..250.0),
        ];
        let input = FilterInput {
            desired,
            previous,
            position,
            dt_s: DT,
            operator: OperatorBound::Free,
        };
        let t0 = Instant::now();
        let out = black_box(filter.filter(black_box(&input)));
        let us = t0.elapsed().as_secs_f64() * 1e6;
        match out {
            FilterOutcome::Passed(_) => passed.push(us),
            FilterOutcome::Limited { .. } => solved.push(us),
            FilterOutcome::Hold(_) => held.push(us),
        }
        let v = out.speeds();
        for i in 0..4 {
            position[i] += v[i] * DT;
        }
        // Keep the walk in the middle of the travel so every constraint family comes up.
        if position[0] > 700.0 || position[2] > 700.0 {
            position[0] = 300.0;
            position[2] = 280.0;
        }
        previous = v;
    }
    let mut all: Vec<f64> = passed.iter().chain(&solved).chain(&held).copied().collect();
    for v in [&mut passed, &mut solved, &mut held, &mut all] {
        v.sort_by(f64::total_cmp);
    }
    let row = |name: &str, v: &[f64]| {
        (
            name.to_string(),
            v.len(),
            percentile(v, 50.0),
            percentile(v, 99.0),
            v.last().copied().unwrap_or(f64::NAN),
        )
    };
    let rows = [
        row("all", &all),
        row("passed", &passed),
        row("qp", &solved),
        row("held", &held),
    ];
    if json {
        let body: Vec<String> = rows
            .iter()
            .map(|(n, c, p50, p99, max)| {
                // JSON has no NaN: a kind with no ticks reports nulls.
                let num = |v: f64| {
                    if v.is_finite() {
                        format!("{v:.3}")
                    } else {
                        "null".to_string()
                    }
                };
                format!(
                    "\"{n}\": {{\"ticks\": {c}, \"p50_us\": {}, \"p99_us\": {}, \"max_us\": {}}}",
                    num(*p50),
                    num(*p99),
                    num(*max)
                )
            })
            .collect();
        println!("{{\"bench\": \"safety_filter\", {}}}", body.join(", "));
    } else {
        println!("safety filter, {TICKS} ticks (us per tick)");
        println!(
            "{:<8} {:>6} {:>9} {:>9} {:>9}",
            "kind", "ticks", "p50", "p99", "max"
        );
        for (n, c, p50, p99, max) in rows {
            println!("{n:<8} {c:>6} {p50:>9.2} {p99:>9.2} {max:>9.2}");
        }
    }
}
