//! Criterion benchmarks of issue 3, item 8: control steps of (a) both devices ~700 mm along the
//! femoral-to-RCCA route of patient-01 and (b) a single 120-node wire in a curved tube.

use criterion::{Criterion, criterion_group, criterion_main};
use rod_sim::scenarios;
use rod_sim::{DeviceSet, TubeNetwork};
use std::hint::black_box;
use std::time::Duration;

fn patient01() -> TubeNetwork {
    let preset = vessel_tree::generator::find_preset("patient-01").expect("preset");
    let tree = vessel_tree::generator::generate_preset(&preset).expect("generate");
    TubeNetwork::from_vessel_tree(&tree)
}

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("control_step");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1));
    let mut a = scenarios::two_devices_to_carotid(
        patient01(),
        DeviceSet::preset("realistic").unwrap(),
        700.0,
        "rica",
    )
    .expect("route");
    let mut k = 0u64;
    g.bench_function("a_two_devices_700mm_patient01", |b| {
        b.iter(|| {
            k += 1;
            black_box(a.step(&scenarios::bench_action(k)))
        })
    });
    let mut s = scenarios::wire_in_curved_tube();
    let mut k = 0u64;
    g.bench_function("b_wire_120_nodes_curved_tube", |b| {
        b.iter(|| {
            k += 1;
            black_box(s.step(&scenarios::bench_action(k)))
        })
    });
    g.finish();
}

criterion_group!(sim, benches);
criterion_main!(sim);
