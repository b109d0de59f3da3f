//! End-to-end tests of `hmmarl eval`: the expert evaluation's JSON is stable for a fixed seed,
//! the Markdown table is printed, reports compare with themselves, bad arguments fail clearly.

use std::process::Command;

fn hmmarl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hmmarl"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the hmmarl binary runs")
}

const SHORT: [&str; 12] = [
    "eval",
    "--agents",
    "expert",
    "--mode",
    "hm",
    "--task",
    "A12R",
    "--episodes",
    "2",
    "--max-steps",
    "40",
    "--json",
];

#[test]
fn expert_json_is_stable_for_a_fixed_seed() {
    let a = hmmarl(&SHORT);
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let b = hmmarl(&SHORT);
    assert_eq!(a.stdout, b.stdout, "same seed, same report");
    let v: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    assert_eq!(v["format"], "hmmarl-eval-1");
    let episodes = v["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 2);
    assert_eq!(episodes[0]["seed"], 0);
    assert_eq!(episodes[1]["seed"], 1);
    assert_eq!(episodes[0]["task"], "A12R");
    assert_eq!(episodes[0]["anatomy"], "patient-01");
    assert!(episodes[0]["steps"].as_u64().unwrap() <= 40);
    assert_eq!(v["summaries"][0]["episodes"], 2);
    // Another seed gives another report.
    let mut other = SHORT.to_vec();
    other.extend(["--seed", "7"]);
    let c = hmmarl(&other);
    assert!(c.status.success());
    assert_ne!(a.stdout, c.stdout);
}

#[test]
fn the_mouth_wide_lumen_search_is_a_recorded_physics_switch() {
    // A2R from the descending aorta: with rod-sim's mouth-wide search the expert's probes
    // enter the brachiocephalic trunk differently, so the episode differs, and the report says
    // which search ran.
    let args = [
        "eval",
        "--agents",
        "expert",
        "--task",
        "A2R",
        "--episodes",
        "1",
        "--max-steps",
        "300",
        "--json",
    ];
    let on = hmmarl(&args);
    assert!(
        on.status.success(),
        "{}",
        String::from_utf8_lossy(&on.stderr)
    );
    let mut without = args.to_vec();
    without.push("--no-mouth-search");
    let off = hmmarl(&without);
    assert!(
        off.status.success(),
        "{}",
        String::from_utf8_lossy(&off.stderr)
    );
    let (off, on): (serde_json::Value, serde_json::Value) = (
        serde_json::from_slice(&off.stdout).unwrap(),
        serde_json::from_slice(&on.stdout).unwrap(),
    );
    assert_eq!(off["mouth_search"], false);
    assert_eq!(on["mouth_search"], true);
    assert_ne!(off["episodes"], on["episodes"]);
}

#[test]
fn markdown_table_and_compare() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("a.json");
    let mut args = SHORT[..11].to_vec();
    let path = report.to_str().unwrap();
    args.extend(["--task", "A1", "--out", path]);
    let out = hmmarl(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(
        table.starts_with("| Task | Anatomies | Episodes | SR (%)"),
        "{table}"
    );
    assert!(table.contains("| A12R | patient-01 | 2 |"), "{table}");
    assert!(table.contains("| A1 | patient-01 | 2 |"), "{table}");
    // A report compared with itself: every difference is zero.
    let cmp = hmmarl(&["eval", "compare", path, path, "--json"]);
    assert!(
        cmp.status.success(),
        "{}",
        String::from_utf8_lossy(&cmp.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&cmp.stdout).unwrap();
    assert_eq!(v[0]["task"], "A12R");
    assert_eq!(v[0]["pairs"], 2);
    assert_eq!(v[0]["success"]["p"], 1.0);
    let md = hmmarl(&["eval", "compare", path, path]);
    assert!(
        String::from_utf8(md.stdout)
            .unwrap()
            .starts_with("| Task | Pairs |")
    );
}

#[test]
fn bad_arguments_fail_with_one_clear_line() {
    let out = hmmarl(&["eval", "--task", "A4", "--episodes", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown task `A4`"), "{err}");
    let out = hmmarl(&[
        "eval",
        "--anatomy",
        "nobody",
        "--episodes",
        "1",
        "--task",
        "A1",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nobody"));
    let out = hmmarl(&[
        "eval",
        "--agents",
        "/no/such/dir",
        "--task",
        "A1",
        "--episodes",
        "1",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/dir"));
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"format\": 3}").unwrap();
    let p = bad.to_str().unwrap();
    let out = hmmarl(&["eval", "compare", p, p]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.json"));
}
