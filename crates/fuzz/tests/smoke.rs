//! Every fuzz target on a short run (`make test`: seconds), and the long runs by hand:
//!
//! ```sh
//! HMMARL_FUZZ_INPUTS=1000000 cargo test --release -p hmmarl-fuzz --test smoke -- --nocapture --test-threads 1
//! ```
//!
//! Any panic, broken invariant or input slower than the hang limit fails the test; the inputs
//! that did are written to `target/fuzz-findings/<target>/` for a reproduction.

use std::time::Duration;

use hmmarl_fuzz::{Report, fuzz, targets};

fn inputs() -> u64 {
    std::env::var("HMMARL_FUZZ_INPUTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3_000)
}

fn save(report: &Report) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../target/fuzz-findings")
        .join(report.target);
    for (kind, list) in [
        ("panic", &report.panics),
        ("broken", &report.broken),
        ("slow", &report.slow),
    ] {
        for (i, f) in list.iter().enumerate() {
            let _ = std::fs::create_dir_all(&dir);
            let _ = std::fs::write(dir.join(format!("{kind}-{i}.bin")), &f.input);
            let _ = std::fs::write(dir.join(format!("{kind}-{i}.txt")), &f.message);
        }
    }
}

#[test]
fn every_target_survives_its_inputs() {
    // `HMMARL_FUZZ_WRITE_SEEDS=DIR`: write the seed corpora for cargo-fuzz and stop.
    if let Ok(dir) = std::env::var("HMMARL_FUZZ_WRITE_SEEDS") {
        targets::write_seeds(std::path::Path::new(&dir)).unwrap();
        return;
    }
    let n = inputs();
    let seed = std::env::var("HMMARL_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let only = std::env::var("HMMARL_FUZZ_TARGET").ok();
    let mut failed = Vec::new();
    for t in targets::all() {
        if only.as_deref().is_some_and(|o| o != t.name) {
            continue;
        }
        // A second per input is a hang for these small inputs (the slowest take milliseconds).
        let r = fuzz(&t, n, seed, Duration::from_secs(1));
        eprintln!("{}", r.summary());
        save(&r);
        if !r.clean() {
            let first = r
                .panics
                .iter()
                .chain(&r.broken)
                .chain(&r.slow)
                .next()
                .map(|f| f.message.clone())
                .unwrap_or_default();
            failed.push(format!("{}: {first}", r.summary()));
        }
        // Mutation must reach both answers, or the target tests nothing.
        assert!(r.accepted > 0 && r.rejected > 0, "{}", r.summary());
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}
