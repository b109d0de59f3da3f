//! Costs on the control path: framing a line, parsing replies, planning a step, and one
//! simulated firmware round trip (no threads, no I/O).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use gcode::protocol::{frame_numbered, parse_reply};
use gcode::{MotionPlanner, RobotModel, SimConfig, SimMarlin, StepCommand};

fn benches(c: &mut Criterion) {
    c.bench_function("frame_numbered G1", |b| {
        b.iter(|| frame_numbered(black_box(12345), black_box("G1 X1.25 A-3.375 F1234.5678")))
    });
    let m114 =
        "X:300.00 Y:350.00 Z:0.00 A:-12.34 B:720.00 Count X:480000 Y:560000 Z:0 A:-110 B:6400";
    c.bench_function("parse_reply M114", |b| {
        b.iter(|| parse_reply(black_box(m114)))
    });
    c.bench_function("parse_reply ok", |b| {
        b.iter(|| parse_reply(black_box("ok N12 P15 B3")))
    });
    let model = RobotModel::study_robot();
    let mut planner = MotionPlanner::new(model.clone());
    planner.set_position_steps([480_000, 0, 560_000, 0], [300.0, 0.0, 350.0, 0.0]);
    let mut sign = 1.0;
    c.bench_function("MotionPlanner::plan", |b| {
        b.iter(|| {
            sign = -sign;
            planner.plan(black_box(&StepCommand {
                velocity: [sign * 20.0, sign * 90.0, -sign * 10.0, 45.0 * sign],
                duration_s: 1.0 / 7.5,
                settle: false,
            }))
        })
    });
    let mut sim = SimMarlin::new(SimConfig::from_model(&model));
    sim.receive(frame_numbered(1, "G91").as_bytes());
    sim.advance(0.0);
    let mut line = 2u32;
    let mut t = 0.0;
    c.bench_function("SimMarlin G1 round trip", |b| {
        b.iter(|| {
            let dir = if line.is_multiple_of(2) { "1" } else { "-1" };
            sim.receive(frame_numbered(line, &format!("G1 X{dir} F600")).as_bytes());
            t += 1.0;
            sim.advance(t);
            line += 1;
            black_box(sim.take_output())
        })
    });
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(std::time::Duration::from_millis(200))
        .measurement_time(std::time::Duration::from_millis(600));
    targets = benches
}
criterion_main!(group);
