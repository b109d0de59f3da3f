//! Point-query benchmarks on a realistic tree: `nearest`, `best_containing`,
//! `best_containing_near` (local search from the previous step's segment) and `inside_lumen`.
//!
//! Run: `cargo bench -p vessel-tree --bench queries`. Uses `assets/vessels/patient-01.json` when
//! it exists, and always the hand-made 21-branch tree of the tests.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use vessel_tree::{SegmentRef, VesselTree};

#[path = "../tests/core_support/mod.rs"]
mod core_support;

/// 1024 query points spread over all branches (inside the lumen, near the wall and just
/// outside) and, for each, the hint a physics step would pass: the answer at a point 0.5 mm away.
fn workload(t: &VesselTree) -> Vec<(Point3<f64>, SegmentRef)> {
    let total: f64 = (0..t.branches().len()).map(|b| t.length_mm(b)).sum();
    let mut out = Vec::with_capacity(1024);
    let offsets = [
        (0.0, 0.0),
        (0.5, 0.2),
        (-0.3, -0.8),
        (0.95, 0.1),
        (1.05, 0.0),
        (0.2, 0.6),
        (-0.7, 0.4),
        (0.1, -0.1),
    ];
    let mut k = 0usize;
    while out.len() < 1024 {
        // Walk the branches in proportion to their length (golden-ratio stepping).
        let x = (k as f64 * 0.618_033_988_749_894_9).fract() * total;
        let mut acc = 0.0;
        let mut b = 0;
        while b + 1 < t.branches().len() && acc + t.length_mm(b) < x {
            acc += t.length_mm(b);
            b += 1;
        }
        let s = x - acc;
        let f = t.frame_at(b, s);
        let (_, r) = t.point_at(b, s);
        let (u, v) = offsets[k % offsets.len()];
        let p = f.point + f.normal * (u * r) + f.binormal * (v * r);
        let hint = t
            .best_containing(&(p + Vector3::new(0.3, -0.3, 0.3)))
            .segment;
        out.push((p, hint));
        k += 1;
    }
    out
}

fn bench_tree(c: &mut Criterion, label: &str, t: &VesselTree) {
    let work = workload(t);
    let local = work
        .iter()
        .filter(|(p, h)| t.near_search_is_local(p, *h))
        .count();
    eprintln!(
        "{label}: {} branches, {} segments, {:.1} neighbours per segment, local certificate on {local}/1024 points",
        t.branches().len(),
        t.segment_count(),
        t.mean_neighbour_count()
    );
    best_batch(label, &work, t);
    let mut g = c.benchmark_group(label);
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    g.bench_function("nearest", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(t.nearest(black_box(&work[i].0)))
        })
    });
    g.bench_function("best_containing", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(t.best_containing(black_box(&work[i].0)))
        })
    });
    g.bench_function("best_containing_near", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(t.best_containing_near(black_box(&work[i].0), work[i].1))
        })
    });
    g.bench_function("inside_lumen", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(t.inside_lumen(black_box(&work[i].0)))
        })
    });
    g.finish();
}

/// Per-query time of the fastest of 300 batches of 1024 queries. The minimum filters out
/// preemption on a shared machine (criterion's mean does not), so it is the figure to compare
/// across runs on the 2-core VM.
fn best_batch(label: &str, work: &[(Point3<f64>, SegmentRef)], t: &VesselTree) {
    fn time(
        work: &[(Point3<f64>, SegmentRef)],
        f: impl Fn(&Point3<f64>, SegmentRef) -> f64,
    ) -> f64 {
        let mut best = f64::INFINITY;
        for _ in 0..300 {
            let start = Instant::now();
            let mut acc = 0.0;
            for (p, h) in work {
                acc += f(black_box(p), *h);
            }
            black_box(acc);
            best = best.min(start.elapsed().as_secs_f64() / work.len() as f64);
        }
        best * 1e9
    }
    let n = time(work, |p, _| t.nearest(p).distance_mm);
    let b = time(work, |p, _| t.best_containing(p).distance_mm);
    let l = time(work, |p, h| t.best_containing_near(p, h).distance_mm);
    let i = time(work, |p, _| if t.inside_lumen(p) { 1.0 } else { 0.0 });
    eprintln!(
        "{label} best-batch ns/query: nearest {n:.0}, best_containing {b:.0}, best_containing_near {l:.0}, inside_lumen {i:.0}"
    );
}

/// Building a tree (validation plus caches: arc lengths, frames, BVH, neighbour lists) and the
/// JSON round trip, which generators and augmentation pay once per anatomy.
fn construction(c: &mut Criterion) {
    let parts = core_support::realistic_parts();
    let tree = parts.clone().build().unwrap();
    let text = tree.to_json_string();
    let mut g = c.benchmark_group("synthetic-21-build");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    g.bench_function("from_parts", |b| {
        b.iter(|| black_box(parts.clone().build().unwrap()))
    });
    g.bench_function("from_json_str", |b| {
        b.iter(|| black_box(VesselTree::from_json_str(&text, "bench").unwrap()))
    });
    g.bench_function("to_json_string", |b| {
        b.iter(|| black_box(tree.to_json_string()))
    });
    g.finish();
}

fn queries(c: &mut Criterion) {
    let synthetic = core_support::realistic_tree();
    bench_tree(c, "synthetic-21", &synthetic);
    let patient = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/vessels/patient-01.json"
    );
    if let Ok(t) = VesselTree::load(patient) {
        bench_tree(c, "patient-01", &t);
    }
}

criterion_group!(benches, queries, construction);
criterion_main!(benches);
