//! End-to-end tests of `hmmarl eval`: the expert evaluation's JSON is stable for a fixed seed,
//! the Markdown table is printed, two reports with a known difference compare as they should,
//! bad arguments fail clearly.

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

/// The cells of a GitHub Markdown pipe table, header first; panics unless it is one (every
/// line a row of the header's width, the second line the `---` delimiter row).
fn markdown_cells(table: &str) -> Vec<Vec<String>> {
    let split = |line: &str| -> Vec<String> {
        let inner = line
            .strip_prefix('|')
            .and_then(|l| l.strip_suffix('|'))
            .unwrap_or_else(|| panic!("not a table row: {line:?}"));
        inner.split('|').map(|c| c.trim().to_owned()).collect()
    };
    let lines: Vec<&str> = table.lines().collect();
    let header = split(lines[0]);
    let delimiter = split(lines[1]);
    assert_eq!(delimiter.len(), header.len(), "{table}");
    assert!(
        delimiter
            .iter()
            .all(|c| !c.is_empty() && c.chars().all(|ch| ch == '-' || ch == ':')),
        "{table}"
    );
    let mut rows = vec![header];
    for line in &lines[2..] {
        let row = split(line);
        assert_eq!(row.len(), rows[0].len(), "{table}");
        rows.push(row);
    }
    rows
}

#[test]
fn markdown_table_and_compare() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    // A: the expert on A1 with the study's step limit reaches the target every time (README:
    // 100 % on every sub-task); B: the same episodes cut at 20 steps, far too few to get from
    // the groin to the descending aorta, so they all time out. The same seeds pair them up.
    let base = [
        "eval",
        "--agents",
        "expert",
        "--task",
        "A1",
        "--episodes",
        "3",
    ];
    let mut args = base.to_vec();
    args.extend(["--out", a]);
    let out = hmmarl(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8(out.stdout).unwrap();
    let rows = markdown_cells(&table);
    assert_eq!(
        rows[0][..4],
        ["Task", "Anatomies", "Episodes", "SR (%)"],
        "{table}"
    );
    assert_eq!(
        rows[1][..4],
        ["A1", "patient-01", "3", "100 ± 0"],
        "{table}"
    );
    let mut args = base.to_vec();
    args.extend(["--max-steps", "20", "--json", "--out", b]);
    let out = hmmarl(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let compare = |x: &str, y: &str| -> serde_json::Value {
        let cmp = hmmarl(&["eval", "compare", x, y, "--json"]);
        assert!(
            cmp.status.success(),
            "{}",
            String::from_utf8_lossy(&cmp.stderr)
        );
        serde_json::from_slice(&cmp.stdout).unwrap()
    };
    let v = compare(a, b);
    assert_eq!(v[0]["task"], "A1");
    assert_eq!(v[0]["pairs"], 3);
    // Every pair differs by one success: +100 pp for A - B, a difference no sample noise
    // explains (all three differences equal: p = 0).
    let sr = &v[0]["success"];
    assert_eq!(sr["mean_difference"], 100.0, "{v}");
    assert!(sr["p"].as_f64().unwrap() < 0.05, "{v}");
    // Procedure time needs pairs successful in both, path ratio pairs failed in both: none.
    assert!(v[0]["procedure_time"].is_null(), "{v}");
    assert!(v[0]["path_ratio"].is_null(), "{v}");
    // The difference has a direction: B - A is -100 pp.
    assert_eq!(compare(b, a)[0]["success"]["mean_difference"], -100.0);
    // And no difference where there is none.
    let same = compare(a, a);
    assert_eq!(same[0]["success"]["mean_difference"], 0.0);
    assert_eq!(same[0]["success"]["p"], 1.0);

    let md = hmmarl(&["eval", "compare", a, b]);
    let md = String::from_utf8(md.stdout).unwrap();
    let rows = markdown_cells(&md);
    assert_eq!(
        rows[0][..4],
        ["Task", "Pairs", "SR diff (pp)", "p (SR)"],
        "{md}"
    );
    assert_eq!(rows[1][..6], ["A1", "3", "+100", "0.000", "-", "-"], "{md}");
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
