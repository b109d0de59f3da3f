//! End-to-end tests of `hmmarl policy inspect | bench` on the golden policy files of
//! policy-runtime and on broken copies of them.

use std::path::PathBuf;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_hmmarl");

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("crates/policy-runtime/tests/golden")
        .join(name)
}

fn hmmarl(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("run hmmarl")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8(bytes.to_vec()).expect("UTF-8 output")
}

#[test]
fn inspect_prints_architecture_and_provenance() {
    let file = golden("lstm32_relu64x64.safetensors");
    let out = hmmarl(&["policy", "inspect", file.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    for needle in [
        "format: hmmarl-policy version 1",
        "architecture: obs 18 (normalised) -> LSTM 32 -> MLP [64, 64] relu -> action 4 (tanh)",
        "lstm: 1 layer, hidden size 32",
        "action: 4 values = tanh(mean) * scale + offset",
        "action scale: [35, 3.14, 35, 3.14]",
        "task: A1",
        "anatomies: golden",
        "exploration steps: 0",
        "commit: golden",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in:\n{stdout}");
    }
    // 4*32*(18+32+2) + 64*(32+1) + 64*(64+1) + 2*4*(64+1) + 2*18
    assert!(stdout.contains("parameters: 13484 (f32)"), "{stdout}");
}

#[test]
fn inspect_feed_forward_policy() {
    let file = golden("mlp_tanh48x32x16.safetensors");
    let out = hmmarl(&["policy", "inspect", file.to_str().unwrap()]);
    assert!(out.status.success());
    let stdout = text(&out.stdout);
    assert!(stdout.contains("lstm: none"), "{stdout}");
    assert!(
        stdout.contains("action: 2 values = mean * scale + offset"),
        "{stdout}"
    );
}

/// The one line on stderr of a failed run.
fn single_error_line(out: &Output) -> String {
    assert!(!out.status.success(), "a bad file was accepted");
    let stderr = text(&out.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "expected one line, got:\n{stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    lines[0].to_owned()
}

#[test]
fn inspect_on_a_truncated_file_prints_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(golden("lstm24_elu40.safetensors")).unwrap();
    let bad = dir.path().join("cut.safetensors");
    std::fs::write(&bad, &bytes[..bytes.len() - 10]).unwrap();
    let line = single_error_line(&hmmarl(&["policy", "inspect", bad.to_str().unwrap()]));
    assert!(line.contains("cut.safetensors"), "{line}");
    assert!(line.contains("is invalid: the file is truncated"), "{line}");
}

#[test]
fn inspect_on_garbage_and_missing_files() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not a policy at all, just text").unwrap();
    let line = single_error_line(&hmmarl(&["policy", "inspect", junk.to_str().unwrap()]));
    assert!(
        line.contains("junk.safetensors") && line.contains("header length"),
        "{line}"
    );

    let missing = dir.path().join("missing.safetensors");
    let line = single_error_line(&hmmarl(&["policy", "inspect", missing.to_str().unwrap()]));
    assert!(line.contains("cannot read policy file") && line.contains("missing.safetensors"));
}

#[test]
fn bench_json_reports_timings() {
    let file = golden("lstm32_relu64x64.safetensors");
    let out = hmmarl(&[
        "policy",
        "bench",
        file.to_str().unwrap(),
        "--json",
        "--steps",
        "500",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(report["steps"], 500);
    assert_eq!(report["parameters"], 13484);
    for key in [
        "mean_us",
        "median_us",
        "p99_us",
        "min_us",
        "acts_per_second",
    ] {
        let value = report[key].as_f64().unwrap_or(-1.0);
        assert!(value > 0.0, "{key} = {value}");
    }
    assert!(report["min_us"].as_f64() <= report["p99_us"].as_f64());
}

#[test]
fn bench_text_and_bad_arguments() {
    let file = golden("lstm16_nomlp.safetensors");
    let out = hmmarl(&["policy", "bench", file.to_str().unwrap(), "--steps", "100"]);
    assert!(out.status.success());
    assert!(text(&out.stdout).contains("over 100 steps"));
    let out = hmmarl(&["policy", "bench", file.to_str().unwrap(), "--steps", "0"]);
    assert!(single_error_line(&out).contains("--steps"));
}
