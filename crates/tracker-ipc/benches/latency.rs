//! Publish -> receive latency of tip samples across two processes, busy-wait and blocking wait.
//!
//! `cargo bench -p tracker-ipc` runs this (harness = false). The process re-executes itself as
//! the publisher (`TRACKER_IPC_BENCH_ROLE=publisher`), which stamps each sample with
//! CLOCK_REALTIME just before sending, at 1 kHz until told to stop; the subscriber stamps on receipt. The difference is
//! the one-way latency (same machine, same clock). Printed: p50, p99 and max per wait mode.

use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tracker_ipc::transport::{TipPublisher, TipSubscriber};
use tracker_ipc::{Delivery, DevicePoints, IpcSettings, Source, TrackedTip, ipc, now_ns};

const ROLE: &str = "TRACKER_IPC_BENCH_ROLE";
const PREFIX: &str = "TRACKER_IPC_BENCH_PREFIX";
const ROOT: &str = "TRACKER_IPC_BENCH_ROOT";
const SAMPLES_PER_MODE: u64 = 2000;
const WARMUP: u64 = 100;
const PERIOD: Duration = Duration::from_millis(1);

fn frame(i: u64) -> TrackedTip {
    TrackedTip {
        sequence: i,
        capture_time_ns: 1,
        source: Source::Camera,
        image_size_mm: [200.0, 150.0],
        guidewire: DevicePoints::new(&[[10.0, 20.0], [9.0, 21.0], [8.0, 22.0]], 0.9).unwrap(),
        catheter: DevicePoints::new(&[[5.0, 30.0]], 0.5).unwrap(),
    }
}

fn settings_from_env() -> IpcSettings {
    IpcSettings::isolated(
        &std::env::var(PREFIX).unwrap(),
        std::path::Path::new(&std::env::var(ROOT).unwrap()),
    )
}

fn publisher_main() {
    let settings = settings_from_env();
    let publ = TipPublisher::<ipc::Service>::new(&settings, &settings.tip_service).unwrap();
    assert!(publ.wait_for_subscribers(1, Duration::from_secs(20)));
    // Publish until the subscriber has enough and closes our stdin (samples it misses while
    // busy are gaps, not a stall).
    let stop = Arc::new(AtomicBool::new(false));
    let stop_reader = Arc::clone(&stop);
    std::thread::spawn(move || {
        let mut rest = Vec::new();
        let _ = std::io::Read::read_to_end(&mut std::io::stdin(), &mut rest);
        stop_reader.store(true, Ordering::Relaxed);
    });
    let mut i = 0;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(PERIOD);
        let mut tip = frame(i);
        tip.capture_time_ns = now_ns();
        publ.publish(&tip).unwrap();
        i += 1;
    }
}

fn collect(sub: &mut TipSubscriber<ipc::Service>, n: u64, busy: bool) -> Vec<f64> {
    let mut latencies_us = Vec::with_capacity(n as usize);
    while (latencies_us.len() as u64) < n {
        let delivery = if busy {
            sub.wait_busy(Duration::from_secs(10))
        } else {
            sub.wait(Duration::from_secs(10))
        }
        .unwrap();
        match delivery {
            Delivery::Sample(r) => {
                let now = now_ns();
                latencies_us.push(now.saturating_sub(r.value.capture_time_ns) as f64 / 1e3)
            }
            other => panic!("benchmark lost the publisher: {other:?}"),
        }
    }
    latencies_us.sort_by(f64::total_cmp);
    latencies_us
}

fn pct(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    if std::env::var(ROLE).as_deref() == Ok("publisher") {
        publisher_main();
        return;
    }
    tracker_ipc::iceoryx2::prelude::set_log_level(tracker_ipc::iceoryx2::prelude::LogLevel::Error);
    let root = std::env::temp_dir().join(format!("hmmarl-bench-{}", std::process::id()));
    let prefix = format!("hmbench{}_", std::process::id());
    let settings = IpcSettings::isolated(&prefix, &root);
    let _cleanup = Cleanup(settings.clone());
    let mut sub = TipSubscriber::<ipc::Service>::new(
        &settings,
        &settings.tip_service,
        Duration::from_secs(10),
    )
    .unwrap();
    let mut child = Command::new(std::env::current_exe().unwrap())
        .env(ROLE, "publisher")
        .env(PREFIX, &prefix)
        .env(ROOT, &root)
        .stdin(Stdio::piped())
        .spawn()
        .expect("spawn publisher");
    println!(
        "tracker-ipc latency, publish -> receive across two processes (ipc::Service, {} B samples, 1 kHz)",
        size_of::<tracker_ipc::TipSample>()
    );
    for (name, busy) in [("busy-wait", true), ("blocking wait (event)", false)] {
        collect(&mut sub, WARMUP, busy);
        let l = collect(&mut sub, SAMPLES_PER_MODE, busy);
        println!(
            "  {name:<22} n={SAMPLES_PER_MODE}  p50 {:>7.2} us  p99 {:>7.2} us  max {:>8.2} us",
            pct(&l, 0.5),
            pct(&l, 0.99),
            l[l.len() - 1]
        );
    }
    let stats = sub.stats();
    println!(
        "  received {} missing {} out-of-order {}",
        stats.received, stats.missing, stats.out_of_order
    );
    drop(child.stdin.take());
    child.wait().unwrap();
}

/// Removes the bench's iceoryx2 domain on exit, also after a panic.
struct Cleanup(IpcSettings);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = self.0.remove_domain_segment();
        let _ = std::fs::remove_dir_all(&self.0.root_path);
    }
}
