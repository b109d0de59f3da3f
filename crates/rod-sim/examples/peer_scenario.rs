//! Scenario (b) of the benchmarks (a single 120-node wire in a curved tube) for the side-by-side
//! comparison with PyElastica and MuJoCo (`bench/peers/run.py`).
//!
//! Runs `--steps N` control steps of `scenarios::bench_action` from the placed start state,
//! `--repeat R` times (each from a fresh scenario; the timing is the best and the mean over the
//! repeats, setup excluded), and prints one JSON object on stdout: timing, the final proximal
//! state, the start and final node positions (mm) and the solver statuses seen.
//!
//! ```text
//! cargo run --release -p rod-sim --example peer_scenario -- --steps 45 --repeat 5
//! ```

use rod_sim::scenarios::{bench_action, wire_in_curved_tube};
use rod_sim::{DeviceId, V3};
use std::fmt::Write as _;
use std::time::Instant;

fn parse_args() -> Result<(u64, u32), String> {
    let mut steps = 45u64;
    let mut repeat = 5u32;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().ok_or_else(|| format!("{name} needs a value"));
        match a.as_str() {
            "--steps" => {
                let v = value("--steps")?;
                steps = v.parse().map_err(|e| format!("--steps {v:?}: {e}"))?;
            }
            "--repeat" => {
                let v = value("--repeat")?;
                repeat = v.parse().map_err(|e| format!("--repeat {v:?}: {e}"))?;
                if repeat == 0 {
                    return Err("--repeat must be >= 1".into());
                }
            }
            other => {
                return Err(format!(
                    "unknown argument {other:?} (use --steps N --repeat R)"
                ));
            }
        }
    }
    Ok((steps, repeat))
}

fn nodes_json(nodes: &[V3]) -> String {
    let mut s = String::from("[");
    for (i, p) in nodes.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        let _ = write!(s, "[{:.6},{:.6},{:.6}]", p.x, p.y, p.z);
    }
    s.push(']');
    s
}

fn main() {
    let (steps, repeat) = match parse_args() {
        Ok(v) => v,
        Err(e) => {
            eprintln!("peer_scenario: {e}");
            std::process::exit(2);
        }
    };
    let mut times = Vec::with_capacity(repeat as usize);
    let mut result = None;
    for _ in 0..repeat {
        let mut sim = wire_in_curved_tube();
        let start = sim.device_nodes(DeviceId::Guidewire).to_vec();
        let mut statuses: Vec<String> = Vec::new();
        let mut iterations = 0u64;
        let t0 = Instant::now();
        for k in 0..steps {
            let r = sim.step(&bench_action(k));
            iterations += u64::from(r.iterations);
            let st = format!("{:?}", r.status);
            if !statuses.contains(&st) {
                statuses.push(st);
            }
        }
        times.push(t0.elapsed().as_secs_f64());
        result = Some((sim, start, statuses, iterations));
    }
    let (sim, start, statuses, iterations) = result.expect("repeat >= 1");
    let best = times.iter().copied().fold(f64::INFINITY, f64::min);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let id = DeviceId::Guidewire;
    let status_list: Vec<String> = statuses.iter().map(|s| format!("{s:?}")).collect();
    println!(
        "{{\"engine\":\"rod-sim\",\"steps\":{steps},\"repeat\":{repeat},\"control_dt_s\":{},\
         \"wall_s_best\":{best:.6},\"wall_s_mean\":{mean:.6},\"steps_per_s_best\":{:.3},\
         \"steps_per_s_mean\":{:.3},\"newton_iterations\":{iterations},\"statuses\":[{}],\
         \"insertion_mm\":{:.6},\"rotation_deg\":{:.6},\"start_nodes\":{},\"nodes\":{}}}",
        sim.params().control_dt_s,
        steps as f64 / best,
        steps as f64 / mean,
        status_list.join(","),
        sim.insertion_mm(id),
        sim.rotation_deg(id),
        nodes_json(&start),
        nodes_json(sim.device_nodes(id)),
    );
}
