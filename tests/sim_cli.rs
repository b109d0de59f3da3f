//! End-to-end tests of `hmmarl sim` (acceptance 10: malformed inputs name the file and line).

use std::process::Command;

fn hmmarl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hmmarl"))
}

/// A small vessel tree file: femoral-like straight root and one child, in the vessel format.
fn anatomy(dir: &std::path::Path) -> std::path::PathBuf {
    let preset = vessel_tree::generator::find_preset("patient-01").unwrap();
    let tree = vessel_tree::generator::generate_preset(&preset).unwrap();
    let p = dir.join("patient.json");
    tree.save(&p).unwrap();
    p
}

#[test]
fn run_replays_a_script_and_writes_a_trace() {
    let dir = tempfile::tempdir().unwrap();
    let anat = anatomy(dir.path());
    let acts = dir.path().join("a.csv");
    std::fs::write(
        &acts,
        "wire_translation_mm_s,wire_rotation_deg_s,catheter_translation_mm_s,catheter_rotation_deg_s\n\
         40,0,30,0\n40,90,30,0\n# pause\n0,0,0,0\n",
    )
    .unwrap();
    let out = dir.path().join("trace.csv");
    let o = hmmarl()
        .args(["sim", "run", "--anatomy"])
        .arg(&anat)
        .arg("--actions")
        .arg(&acts)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let trace = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = trace.lines().collect();
    assert_eq!(lines.len(), 4, "header + 3 steps");
    let wire_ins: f64 = lines[2].split(',').nth(3).unwrap().parse().unwrap();
    assert!(
        (wire_ins - 80.0 / 7.5).abs() < 1e-9,
        "wire inserted {wire_ins}"
    );
}

#[test]
fn malformed_action_script_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let anat = anatomy(dir.path());
    let acts = dir.path().join("bad.csv");
    std::fs::write(&acts, "10,0,0,0\n10,zero,0,0\n").unwrap();
    let o = hmmarl()
        .args(["sim", "run", "--anatomy"])
        .arg(&anat)
        .arg("--actions")
        .arg(&acts)
        .arg("--out")
        .arg(dir.path().join("t.csv"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.csv:2") && err.contains("zero"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn malformed_device_file_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let anat = anatomy(dir.path());
    let acts = dir.path().join("a.csv");
    std::fs::write(&acts, "10,0,0,0\n").unwrap();
    let text = include_str!("../assets/devices/realistic.toml")
        .replace("tip_spacing_mm = 1.0", "tip_spacing_mm = 5.0");
    let dev = dir.path().join("dev.toml");
    std::fs::write(&dev, &text).unwrap();
    let line = text
        .lines()
        .position(|l| l.starts_with("tip_spacing_mm = 5.0"))
        .unwrap()
        + 1;
    let o = hmmarl()
        .args(["sim", "run", "--anatomy"])
        .arg(&anat)
        .arg("--actions")
        .arg(&acts)
        .arg("--out")
        .arg(dir.path().join("t.csv"))
        .arg("--devices")
        .arg(&dev)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("dev.toml:{line}")) && err.contains("tip_spacing_mm"),
        "{err}"
    );
    // An unknown key is a syntax-level error with its line.
    let text2 = include_str!("../assets/devices/realistic.toml").replace(
        "length_mm = 1800.0",
        "length_mm = 1800.0\nlenght_cm = 180.0",
    );
    std::fs::write(&dev, &text2).unwrap();
    let o = hmmarl()
        .args(["sim", "run", "--anatomy"])
        .arg(&anat)
        .arg("--actions")
        .arg(&acts)
        .arg("--out")
        .arg(dir.path().join("t.csv"))
        .arg("--devices")
        .arg(&dev)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    let line2 = text2
        .lines()
        .position(|l| l.starts_with("lenght_cm"))
        .unwrap()
        + 1;
    assert!(
        !o.status.success()
            && err.contains(&format!("dev.toml:{line2}"))
            && err.contains("lenght_cm"),
        "{err}"
    );
}

#[test]
fn bench_prints_json_figures() {
    let o = hmmarl()
        .args(["sim", "bench", "--json", "--steps", "20"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(s.trim()).unwrap();
    assert!(
        v["a_two_devices_patient01"]["steps_per_s"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    assert!(v["b_wire_in_curved_tube"]["nodes"].as_u64().unwrap() >= 120);
}

/// `hmmarl sim run` on an action script with this text: (success, stderr, trace lines).
fn run_actions(text: &str) -> (bool, String, usize) {
    let dir = tempfile::tempdir().unwrap();
    let anat = anatomy(dir.path());
    let acts = dir.path().join("acts.csv");
    std::fs::write(&acts, text).unwrap();
    let out = dir.path().join("trace.csv");
    let o = hmmarl()
        .args(["sim", "run", "--anatomy"])
        .arg(&anat)
        .arg("--actions")
        .arg(&acts)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let lines = std::fs::read_to_string(&out).map_or(0, |t| t.lines().count());
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        lines,
    )
}

#[test]
fn undocumented_header_or_words_on_the_first_line_are_errors_not_skipped() {
    for (first, column, cell) in [
        ("nan,nan,nan,nan", 1, "nan"),
        ("wire_mm_s,wire_deg_s,cath_mm_s,cath_deg_s", 1, "wire_mm_s"),
        ("10,0,fast,0", 3, "fast"),
    ] {
        let (ok, err, _) = run_actions(&format!("{first}\n10,0,0,0\n"));
        assert!(!ok, "`{first}` was accepted");
        assert!(err.contains("acts.csv:1: column"), "{err}");
        assert!(err.contains(&format!("column {column}")), "{err}");
        assert!(err.contains(&format!("`{cell}`")), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // Non-finite values are errors on any line.
    let (ok, err, _) = run_actions("10,0,0,0\n10,inf,0,0\n");
    assert!(!ok);
    assert!(
        err.contains("acts.csv:2: column 2 (wire_rotation_deg_s): `inf` is not a finite number"),
        "{err}"
    );
    // The documented header is accepted, with spaces after the commas too.
    let (ok, err, lines) = run_actions(
        "wire_translation_mm_s, wire_rotation_deg_s, catheter_translation_mm_s, catheter_rotation_deg_s\n10,0,0,0\n",
    );
    assert!(ok, "{err}");
    assert_eq!(lines, 2, "header + 1 step");
}

#[test]
fn empty_action_script_is_an_error() {
    for text in [
        "",
        "# only a comment\n\n",
        "wire_translation_mm_s,wire_rotation_deg_s,catheter_translation_mm_s,catheter_rotation_deg_s\n",
    ] {
        let (ok, err, _) = run_actions(text);
        assert!(!ok, "{text:?} was accepted");
        assert!(
            err.contains("no actions in") && err.contains("acts.csv"),
            "{err}"
        );
    }
}

#[test]
fn clipped_speed_warns_once_per_axis_with_the_count() {
    let (ok, err, lines) = run_actions("50,0,0,0\n60,200,0,0\n10,0,0,0\n-45,0,0,0\n");
    assert!(ok, "{err}");
    assert_eq!(lines, 5);
    let wire: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("wire_translation_mm_s"))
        .collect();
    assert_eq!(wire.len(), 1, "{err}");
    assert!(
        wire[0].contains("limit of 40 mm/s in 3 of 4 steps (first at line 1)"),
        "{err}"
    );
    let rot: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("wire_rotation_deg_s"))
        .collect();
    assert_eq!(rot.len(), 1, "{err}");
    assert!(
        rot[0].contains("in 1 of 4 steps (first at line 2)"),
        "{err}"
    );
    assert!(!err.contains("catheter_"), "{err}");
}

#[test]
fn device_file_type_error_uses_file_terms_not_loader_types() {
    let dir = tempfile::tempdir().unwrap();
    let anat = anatomy(dir.path());
    let acts = dir.path().join("a.csv");
    std::fs::write(&acts, "10,0,0,0\n").unwrap();
    let base = include_str!("../assets/devices/realistic.toml");
    for (text, want) in [
        (
            base.replacen("[guidewire.stiffness]", "stiffness = 3\n[guidewire.x]", 1),
            "expected a table",
        ),
        (
            base.replacen("length_mm = 1800.0", "length_mm = \"long\"", 1),
            "expected a number",
        ),
    ] {
        let dev = dir.path().join("dev.toml");
        std::fs::write(&dev, &text).unwrap();
        let o = hmmarl()
            .args(["sim", "run", "--anatomy"])
            .arg(&anat)
            .arg("--actions")
            .arg(&acts)
            .arg("--out")
            .arg(dir.path().join("t.csv"))
            .arg("--devices")
            .arg(&dev)
            .output()
            .unwrap();
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("dev.toml:") && err.contains(want), "{err}");
        for internal in ["struct", "f64", "Stiffness", "DeviceParams"] {
            assert!(!err.contains(internal), "{err}");
        }
    }
}
