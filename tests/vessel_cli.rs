//! End-to-end tests of `hmmarl vessel ...`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn hmmarl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hmmarl"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run hmmarl")
}

fn ok(args: &[&str]) -> String {
    let out = hmmarl(args);
    assert!(
        out.status.success(),
        "hmmarl {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Fails with exactly one `error:` line and no panic.
fn fails(args: &[&str]) -> String {
    let out = hmmarl(args);
    assert!(!out.status.success(), "hmmarl {args:?} should fail");
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.starts_with("error"), "{err}");
    err
}

fn shipped() -> Vec<String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/vessels");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .map(|p| p.display().to_string())
        .collect();
    files.sort();
    files
}

#[test]
fn stats_of_the_shipped_anatomies_table_and_json() {
    let files = shipped();
    assert_eq!(files.len(), 11);
    let mut args = vec!["vessel", "stats"];
    args.extend(files.iter().map(String::as_str));
    let table = ok(&args);
    assert!(
        table.contains("patient-01") && table.contains("phantom") && table.contains("mean"),
        "{table}"
    );
    assert!(
        table.contains("11 anatomies; arch types: type_i 9, type_ii 2"),
        "{table}"
    );
    // The table is Markdown (docs paste it): a header, the `---` row, 11 anatomies, mean, sd,
    // every row as wide as the header.
    let rows: Vec<Vec<&str>> = table
        .lines()
        .filter(|l| l.starts_with('|'))
        .map(|l| l.trim_matches('|').split('|').map(str::trim).collect())
        .collect();
    assert_eq!(rows.len(), 15, "{table}");
    assert_eq!(rows[0][..4], ["anatomy", "arch", "bov", "tortR"], "{table}");
    assert!(
        rows[1]
            .iter()
            .all(|c| !c.is_empty() && c.chars().all(|ch| ch == '-'))
    );
    assert!(rows.iter().all(|r| r.len() == rows[0].len()), "{table}");
    assert_eq!(rows[13][0], "mean");
    assert_eq!(rows[14][0], "sd");

    let patients: Vec<&str> = files
        .iter()
        .map(String::as_str)
        .filter(|f| f.contains("patient-"))
        .collect();
    let mut args = vec!["vessel", "stats", "--json"];
    args.extend(&patients);
    let v: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
    assert_eq!(v["files"].as_array().unwrap().len(), 10);
    let s = &v["summary"];
    let r_mean = s["right_tortuosity"]["mean"].as_f64().unwrap();
    let r_sd = s["right_tortuosity"]["sd"].as_f64().unwrap();
    let l_mean = s["left_tortuosity"]["mean"].as_f64().unwrap();
    let l_sd = s["left_tortuosity"]["sd"].as_f64().unwrap();
    assert!(
        (r_mean - 1.19).abs() <= 0.02 && (r_sd - 0.07).abs() <= 0.03,
        "{s}"
    );
    assert!(
        (l_mean - 1.14).abs() <= 0.02 && (l_sd - 0.05).abs() <= 0.03,
        "{s}"
    );
    assert_eq!(s["arch_types"]["type_i"], 8);
    assert_eq!(s["arch_types"]["type_ii"], 2);
    assert!(v["files"][0]["path_lengths"].as_array().unwrap().len() >= 5);
    assert!(
        v["files"][0]["file"]
            .as_str()
            .unwrap()
            .ends_with("patient-01.json")
    );
}

#[test]
fn generate_augment_plot_mesh_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| -> PathBuf { dir.path().join(name) };
    let tree = p("t.json");
    let tree_s = tree.to_str().unwrap();
    let out = ok(&[
        "vessel",
        "generate",
        "--seed",
        "4",
        "--arch-type",
        "2",
        "--bovine",
        "-o",
        tree_s,
    ]);
    assert!(out.contains("type_ii bovine"), "{out}");
    let again = p("t2.json");
    ok(&[
        "vessel",
        "generate",
        "--seed",
        "4",
        "--arch-type",
        "2",
        "--bovine",
        "--name",
        "t",
        "-o",
        again.to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read(&tree).unwrap(),
        std::fs::read(&again).unwrap()
    );
    // Preset reproduces the shipped file.
    let preset = p("patient-03.json");
    ok(&[
        "vessel",
        "generate",
        "--preset",
        "patient-03",
        "-o",
        preset.to_str().unwrap(),
    ]);
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/vessels/patient-03.json");
    assert_eq!(
        std::fs::read(&preset).unwrap(),
        std::fs::read(shipped).unwrap()
    );

    let aug = p("aug.json");
    let out = ok(&[
        "vessel",
        "augment",
        tree_s,
        "--seed",
        "9",
        "-o",
        aug.to_str().unwrap(),
    ]);
    assert!(out.contains("rotation"), "{out}");
    ok(&["vessel", "stats", aug.to_str().unwrap()]);

    let png = p("t.png");
    ok(&[
        "vessel",
        "plot",
        tree_s,
        "-o",
        png.to_str().unwrap(),
        "--plane",
        "sagittal",
    ]);
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");

    let stl = p("t.stl");
    let out = ok(&[
        "vessel",
        "mesh",
        tree_s,
        "-o",
        stl.to_str().unwrap(),
        "--voxel-mm",
        "3",
    ]);
    assert!(out.contains("watertight: true"), "{out}");
    let bytes = std::fs::read(&stl).unwrap();
    let n = u32::from_le_bytes(bytes[80..84].try_into().unwrap()) as usize;
    assert_eq!(bytes.len(), 84 + 50 * n);
    let obj = p("t.obj");
    ok(&[
        "vessel",
        "mesh",
        tree_s,
        "-o",
        obj.to_str().unwrap(),
        "--voxel-mm",
        "3",
    ]);
    assert!(std::fs::read_to_string(&obj).unwrap().contains("\nf "));
}

fn curve_file(path: &Path, system: &str, points: &[[f64; 3]], radius: f64) {
    let cps: Vec<String> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            format!(
                "{{\"id\": \"{i}\", \"position\": [{}, {}, {}]}}",
                p[0], p[1], p[2]
            )
        })
        .collect();
    let radii: Vec<String> = points.iter().map(|_| radius.to_string()).collect();
    let text = format!(
        "{{\"@schema\": \"https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.0.json#\", \"markups\": [{{\"type\": \"Curve\", \"coordinateSystem\": \"{system}\", \"controlPoints\": [{}], \"measurements\": [{{\"name\": \"Radius\", \"controlPointValues\": [{}]}}]}}]}}",
        cps.join(", "),
        radii.join(", ")
    );
    std::fs::write(path, text).unwrap();
}

#[test]
fn import_then_fuse_neck_and_body() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let line = |from: [f64; 3], to: [f64; 3], n: usize| -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                let f = i as f64 / (n - 1) as f64;
                [
                    from[0] + (to[0] - from[0]) * f,
                    from[1] + (to[1] - from[1]) * f,
                    from[2] + (to[2] - from[2]) * f,
                ]
            })
            .collect()
    };
    // Neck scan: arch, BCT, RCCA, RICA, LCCA, LICA (LPS).
    curve_file(
        &p("arch.mrk.json"),
        "LPS",
        &line([-30.0, 0.0, 0.0], [30.0, 20.0, 0.0], 40),
        12.0,
    );
    curve_file(
        &p("bct.mrk.json"),
        "LPS",
        &line([-20.0, 3.0, 0.0], [-30.0, 0.0, 40.0], 41),
        5.5,
    );
    curve_file(
        &p("rcca.mrk.json"),
        "LPS",
        &line([-30.0, 0.0, 40.0], [-30.0, 0.0, 150.0], 111),
        3.5,
    );
    curve_file(
        &p("rica.mrk.json"),
        "LPS",
        &line([-30.0, 0.0, 150.0], [-28.0, 5.0, 230.0], 81),
        2.5,
    );
    curve_file(
        &p("lcca.mrk.json"),
        "LPS",
        &line([0.0, 10.0, 0.0], [28.0, 0.0, 150.0], 151),
        3.5,
    );
    curve_file(
        &p("lica.mrk.json"),
        "LPS",
        &line([28.0, 0.0, 150.0], [28.0, 5.0, 230.0], 81),
        2.5,
    );
    let neck = p("neck.json");
    let names = ["aortic_arch=", "bct=", "rcca=", "rica=", "lcca=", "lica="];
    let files = ["arch", "bct", "rcca", "rica", "lcca", "lica"];
    let args_owned: Vec<String> = names
        .iter()
        .zip(files)
        .map(|(n, f)| format!("{n}{}", p(&format!("{f}.mrk.json")).display()))
        .collect();
    let mut args = vec!["vessel", "import"];
    args.extend(args_owned.iter().map(String::as_str));
    args.extend(["-o", neck.to_str().unwrap()]);
    let out = ok(&args);
    assert!(out.contains("centerline set with 6 branches"), "{out}");
    // Body scan in RAS: descending aorta (top radius 8 mm), abdominal aorta, right iliac/femoral.
    curve_file(
        &p("desc.mrk.json"),
        "RAS",
        &line([0.0, 0.0, 500.0], [0.0, 0.0, 300.0], 101),
        8.0,
    );
    curve_file(
        &p("abd.mrk.json"),
        "RAS",
        &line([0.0, 0.0, 300.0], [0.0, 0.0, 200.0], 51),
        7.0,
    );
    curve_file(
        &p("rcia.mrk.json"),
        "RAS",
        &line([0.0, 0.0, 200.0], [30.0, 0.0, 150.0], 40),
        4.0,
    );
    curve_file(
        &p("rcfa.mrk.json"),
        "RAS",
        &line([30.0, 0.0, 150.0], [35.0, 0.0, 100.0], 40),
        3.5,
    );
    let body = p("body.json");
    let pairs = [
        ("descending_thoracic_aorta", "desc"),
        ("abdominal_aorta", "abd"),
        ("right_common_iliac", "rcia"),
        ("right_common_femoral", "rcfa"),
    ];
    let args_owned: Vec<String> = pairs
        .iter()
        .map(|(n, f)| format!("{n}={}", p(&format!("{f}.mrk.json")).display()))
        .collect();
    let mut args = vec!["vessel", "import"];
    args.extend(args_owned.iter().map(String::as_str));
    args.extend(["-o", body.to_str().unwrap()]);
    ok(&args);
    let fused = p("fused.json");
    let out = ok(&[
        "vessel",
        "fuse",
        "--neck",
        neck.to_str().unwrap(),
        "--body",
        body.to_str().unwrap(),
        "-o",
        fused.to_str().unwrap(),
    ]);
    assert!(out.contains("scaled x1.5000"), "{out}");
    let stats: serde_json::Value =
        serde_json::from_str(&ok(&["vessel", "stats", "--json", fused.to_str().unwrap()])).unwrap();
    assert!(stats["files"][0]["right_tortuosity"].as_f64().unwrap() > 1.0);
    // The body's radii were scaled by 1.5: descending 8 -> 12 mm.
    let tree: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&fused).unwrap()).unwrap();
    let desc = tree["branches"]
        .as_array()
        .unwrap()
        .iter()
        .find(|b| b["name"] == "descending_thoracic_aorta")
        .unwrap();
    assert!((desc["radii_mm"][0].as_f64().unwrap() - 12.0).abs() < 1e-9);
}

#[test]
fn bad_input_is_one_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.json");
    let err = fails(&["vessel", "stats", missing.to_str().unwrap()]);
    assert!(err.contains("nope.json"), "{err}");
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"format\": \"hmmarl-vessel-tree\", ").unwrap();
    let err = fails(&["vessel", "stats", bad.to_str().unwrap()]);
    assert!(err.contains("bad.json"), "{err}");
    fails(&[
        "vessel",
        "generate",
        "--preset",
        "patient-99",
        "-o",
        dir.path().join("x.json").to_str().unwrap(),
    ]);
    fails(&[
        "vessel",
        "generate",
        "--seed",
        "1",
        "--arch-type",
        "7",
        "-o",
        dir.path().join("x.json").to_str().unwrap(),
    ]);
    let shipped = shipped();
    let err = fails(&[
        "vessel",
        "plot",
        &shipped[0],
        "-o",
        dir.path().join("x.png").to_str().unwrap(),
        "--plane",
        "oblique",
    ]);
    assert!(err.contains("oblique"), "{err}");
    let err = fails(&[
        "vessel",
        "mesh",
        &shipped[0],
        "-o",
        dir.path().join("x.ply").to_str().unwrap(),
    ]);
    assert!(err.contains("x.ply"), "{err}");
    let mrk = dir.path().join("c.mrk.json");
    std::fs::write(&mrk, "{\"@schema\": \"https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#\", \"markups\": [{\"type\": \"Curve\", \"controlPoints\": [{\"position\": [0, 0, 0]}, {\"position\": [0, 0, 1]}], \"measurements\": []}]}").unwrap();
    let err = fails(&[
        "vessel",
        "import",
        mrk.to_str().unwrap(),
        "-o",
        dir.path().join("o.json").to_str().unwrap(),
    ]);
    assert!(
        err.contains("c.mrk.json") && err.contains("Radius"),
        "{err}"
    );
}

// ---- issue 16 (hardening) --------------------------------------------------------------

/// A valid-looking tree whose tip branch ends at `tip_end` (mm).
fn small_tree(tip_end: &str) -> String {
    format!(
        r#"{{"format": "hmmarl-vessel-tree", "version": 1, "name": "far", "arch_type": null,
  "bovine": false, "coordinate_system": "LPS", "units": "mm",
  "insertion": {{"branch": "trunk", "point_mm": [0.0, 0.0, 1.0], "direction": [0.0, 0.0, 1.0]}},
  "branches": [
    {{"name": "trunk", "parent": null, "takeoff_mm": 0.0,
     "points_mm": [[0.0, 0.0, 0.0], [0.0, 0.0, 100.0]], "radii_mm": [10.0, 10.0]}},
    {{"name": "tip", "parent": "trunk", "takeoff_mm": 60.0,
     "points_mm": [[0.0, 0.0, 60.0], {tip_end}], "radii_mm": [1.5, 1.5]}}
  ],
  "regions": []}}
"#
    )
}

#[test]
fn mesh_plot_and_stats_of_a_tree_with_1e300_coordinates_fail_naming_the_point_without_panic() {
    let dir = tempfile::tempdir().unwrap();
    let tree = dir.path().join("far.json");
    std::fs::write(&tree, small_tree("[0.0, 1e300, 60.0]")).unwrap();
    let t = tree.to_str().unwrap();
    let stl = dir.path().join("far.stl");
    let png = dir.path().join("far.png");
    for args in [
        vec!["vessel", "mesh", t, "-o", stl.to_str().unwrap()],
        vec!["vessel", "plot", t, "-o", png.to_str().unwrap()],
        vec!["vessel", "stats", t],
    ] {
        let err = fails(&args);
        assert!(
            err.contains("far.json: branch \"tip\" point 1: coordinate y = 1e300 mm")
                && err.contains("anatomical bounds")
                && !err.contains("pixels_per_mm"),
            "{args:?}: {err}"
        );
    }
    assert!(!stl.exists() && !png.exists());
    // At the bound itself the tree is valid and meshes.
    std::fs::write(&tree, small_tree("[0.0, 0.0, 5000.0]")).unwrap();
    let out = ok(&[
        "vessel",
        "mesh",
        t,
        "-o",
        stl.to_str().unwrap(),
        "--voxel-mm",
        "2",
    ]);
    assert!(out.contains("watertight: true"), "{out}");
}

#[test]
fn import_of_1e300_coordinates_fails_naming_the_file_and_control_point() {
    let dir = tempfile::tempdir().unwrap();
    let mrk = dir.path().join("aorta.mrk.json");
    curve_file(
        &mrk,
        "LPS",
        &[[0.0, 0.0, 0.0], [0.0, 1e300, 10.0], [0.0, 0.0, 20.0]],
        5.0,
    );
    let err = fails(&[
        "vessel",
        "import",
        mrk.to_str().unwrap(),
        "-o",
        dir.path().join("o.json").to_str().unwrap(),
    ]);
    assert!(
        err.contains("aorta.mrk.json: markup #0")
            && err.contains("control point 1")
            && err.contains("5000"),
        "{err}"
    );
}

#[test]
fn import_rejects_a_missing_or_unsupported_markups_schema() {
    let dir = tempfile::tempdir().unwrap();
    let mrk = dir.path().join("c.mrk.json");
    curve_file(&mrk, "LPS", &[[0.0, 0.0, 0.0], [0.0, 0.0, 10.0]], 5.0);
    let v1 = std::fs::read_to_string(&mrk).unwrap();
    let out = dir.path().join("o.json");
    for (text, expect) in [
        (v1.replace("v1.0.0.json", "v2.0.0.json"), "version 2.0.0"),
        (
            v1.replacen("\"@schema\"", "\"schema\"", 1),
            "no \"@schema\" field",
        ),
    ] {
        std::fs::write(&mrk, text).unwrap();
        let err = fails(&[
            "vessel",
            "import",
            mrk.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(
            err.contains("c.mrk.json")
                && err.contains(expect)
                && err.contains("markups-schema-v1.0.3.json#"),
            "{err}"
        );
    }
    assert!(!out.exists());
}

#[test]
fn import_warns_of_mirrored_sides_unknown_names_and_missing_branches_and_parents_siblings_right() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let seg = |from: [f64; 3], to: [f64; 3], n: usize| -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                let f = i as f64 / (n - 1) as f64;
                std::array::from_fn(|k| from[k] + (to[k] - from[k]) * f)
            })
            .collect()
    };
    // RAS coordinates (the right iliac at +x) labelled LPS; the left iliac starts a hair off the
    // bifurcation, on the right iliac's axis, where the nearest centerline is the right iliac's.
    curve_file(
        &p("abd.mrk.json"),
        "LPS",
        &seg([0.0, 0.0, 0.0], [0.0, 0.0, -100.0], 51),
        8.0,
    );
    curve_file(
        &p("rcia.mrk.json"),
        "LPS",
        &seg([0.0, 0.0, -100.0], [40.0, 0.0, -140.0], 41),
        4.0,
    );
    curve_file(
        &p("lcia.mrk.json"),
        "LPS",
        &seg([0.01, 0.0, -100.01], [-40.0, 0.0, -140.0], 41),
        4.0,
    );
    curve_file(
        &p("side.mrk.json"),
        "LPS",
        &seg([40.0, 0.0, -140.0], [45.0, 0.0, -180.0], 21),
        3.0,
    );
    let out = p("pelvis.json");
    let args_owned = [
        format!("abdominal_aorta={}", p("abd.mrk.json").display()),
        format!("right_common_iliac={}", p("rcia.mrk.json").display()),
        format!("left_common_iliac={}", p("lcia.mrk.json").display()),
        format!("Right_External_Iliac={}", p("side.mrk.json").display()),
    ];
    let mut args = vec!["vessel", "import"];
    args.extend(args_owned.iter().map(String::as_str));
    args.extend(["-o", out.to_str().unwrap()]);
    let run = hmmarl(&args);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: \"left_common_iliac\" (mean x -")
            && stderr.contains("lies to the right of \"right_common_iliac\"")
            && stderr.contains("mirrored"),
        "{stderr}"
    );
    assert!(
        stderr.contains(
            "warning: branch \"Right_External_Iliac\" is not a standard branch name (did you mean \"right_external_iliac\"?)"
        ),
        "{stderr}"
    );
    assert!(
        stderr.contains("warning: standard branches missing: ascending_aorta, aortic_arch, descending_thoracic_aorta, right_external_iliac, right_common_femoral,"),
        "{stderr}"
    );
    let set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let parent = |name: &str| {
        set["branches"]
            .as_array()
            .unwrap()
            .iter()
            .find(|b| b["name"] == name)
            .unwrap()["parent"]
            .clone()
    };
    assert_eq!(parent("left_common_iliac"), "abdominal_aorta");
    assert_eq!(parent("Right_External_Iliac"), "right_common_iliac");
}

/// The generated training anatomies (`assets/vessels/train-gen/`, assets/vessels/README.md)
/// regenerate byte for byte from the seed in their name and the arch type and bovine flag they
/// store, and none comes from a seed reserved for the held-out set.
#[test]
fn generated_training_anatomies_regenerate_byte_for_byte_from_unreserved_seeds() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/vessels/train-gen");
    let tmp = tempfile::tempdir().unwrap();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 30, "{files:?}");
    let mut kinds = std::collections::BTreeMap::new();
    for file in &files {
        let shipped = std::fs::read(file).unwrap();
        let json: serde_json::Value = serde_json::from_slice(&shipped).unwrap();
        let name = json["name"].as_str().unwrap();
        assert_eq!(Some(name), file.file_stem().and_then(|s| s.to_str()));
        let seed: u64 = name.strip_prefix("gen-").unwrap().parse().unwrap();
        assert!(
            !vessel_tree::generator::heldout::is_reserved_seed(seed),
            "{name}: seed {seed} is reserved for the held-out set"
        );
        let arch = json["arch_type"].as_str().unwrap().replace('_', "-");
        let bovine = json["bovine"].as_bool().unwrap();
        *kinds.entry((arch.clone(), bovine)).or_insert(0) += 1;
        let out = tmp.path().join(format!("{name}.json"));
        let seed = seed.to_string();
        let mut args = vec![
            "vessel",
            "generate",
            "--seed",
            &seed,
            "--arch-type",
            &arch,
            "-o",
            out.to_str().unwrap(),
        ];
        if bovine {
            args.push("--bovine");
        }
        ok(&args);
        assert!(
            std::fs::read(&out).unwrap() == shipped,
            "{name} does not regenerate byte for byte"
        );
    }
    // Five of each arch type, plain and bovine.
    assert_eq!(kinds.len(), 6, "{kinds:?}");
    assert!(kinds.values().all(|&n| n == 5), "{kinds:?}");
}
