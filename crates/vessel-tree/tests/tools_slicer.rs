//! 3D Slicer markups import on synthetic files.

use std::fmt::Write as _;

use vessel_tree::VesselTree;
use vessel_tree::model::names;
use vessel_tree::slicer::{self, ImportWarning, SlicerError};

/// A markups curve file as VMTK Extract Centerline writes it (trimmed to the fields we read plus
/// a few we ignore).
/// A named curve: name, points, radii.
type NamedCurve<'a> = (&'a str, Vec<[f64; 3]>, Vec<f64>);

fn markups(system: &str, curves: &[NamedCurve]) -> String {
    let mut s = String::from(
        "{\"@schema\": \"https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.0.json#\",\n \"markups\": [",
    );
    for (ci, (name, pts, radii)) in curves.iter().enumerate() {
        if ci > 0 {
            s.push(',');
        }
        let _ = write!(
            s,
            "{{\"type\": \"Curve\", \"name\": \"{name}\", \"coordinateSystem\": \"{system}\", \"coordinateUnits\": \"mm\", \"locked\": true, \"controlPoints\": ["
        );
        for (i, p) in pts.iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            let _ = write!(
                s,
                "{{\"id\": \"{i}\", \"label\": \"{name}-{i}\", \"position\": [{}, {}, {}], \"orientation\": [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0], \"positionStatus\": \"defined\"}}",
                p[0], p[1], p[2]
            );
        }
        let values: Vec<String> = radii.iter().map(|r| r.to_string()).collect();
        let _ = write!(
            s,
            "], \"measurements\": [{{\"name\": \"length\", \"enabled\": true, \"value\": 1.0}}, {{\"name\": \"Radius\", \"enabled\": false, \"units\": \"mm\", \"controlPointValues\": [{}]}}], \"display\": {{\"visibility\": true}}}}",
            values.join(", ")
        );
    }
    s.push_str("]}\n");
    s
}

fn line(from: [f64; 3], step: [f64; 3], n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|i| {
            [
                from[0] + step[0] * i as f64,
                from[1] + step[1] * i as f64,
                from[2] + step[2] * i as f64,
            ]
        })
        .collect()
}

#[test]
fn ras_file_with_two_branches_imports_in_lps() {
    let trunk = line([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 21);
    // The child is written outlet-to-inlet (reversed): it must be flipped to start at the trunk.
    let mut child = line([1.0, 2.0, 10.0], [1.0, 0.0, 0.0], 11);
    child.reverse();
    let text = markups(
        "RAS",
        &[
            ("Trunk", trunk, vec![5.0; 21]),
            ("Side Branch", child, vec![2.0; 11]),
        ],
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.mrk.json");
    std::fs::write(&path, text).unwrap();
    let curves = slicer::read_markups(&path).unwrap();
    assert_eq!(curves.len(), 2);
    // RAS (1, 2, 10) is LPS (-1, -2, 10).
    assert_eq!(
        curves[1].points_mm.last().unwrap(),
        &nalgebra::Point3::new(-1.0, -2.0, 10.0)
    );
    let named: Vec<_> = curves
        .into_iter()
        .map(|c| (slicer::branch_name_from(&c.name), c))
        .collect();
    assert_eq!(named[1].0, "side_branch");
    let branches = slicer::curves_to_branches(named).unwrap();
    assert_eq!(branches[1].parent.as_deref(), Some("trunk"));
    assert_eq!(
        branches[1].points_mm[0],
        nalgebra::Point3::new(-1.0, -2.0, 10.0)
    );
    assert!((branches[1].takeoff_mm - 10.0).abs() < 1e-9);
    assert_eq!(branches[1].radii_mm[0], 2.0);
}

#[test]
fn lps_is_kept_and_duplicates_are_dropped() {
    let mut pts = line([1.0, 2.0, 3.0], [0.0, 1.0, 0.0], 5);
    pts.insert(2, pts[2]);
    let text = markups("LPS", &[("a", pts, vec![1.0; 6])]);
    let c = slicer::parse_markups(&text, "a.mrk.json").unwrap();
    assert_eq!(c[0].points_mm.len(), 5);
    assert_eq!(c[0].points_mm[0], nalgebra::Point3::new(1.0, 2.0, 3.0));
}

#[test]
fn malformed_files_give_errors_naming_file_and_point() {
    let ok = line([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 4);
    // Radius count mismatch.
    let text = markups("LPS", &[("c", ok.clone(), vec![1.0; 3])]);
    let e = slicer::parse_markups(&text, "x.mrk.json").unwrap_err();
    assert!(
        matches!(
            e,
            SlicerError::RadiusCount {
                points: 4,
                values: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().starts_with("x.mrk.json"));
    // Negative radius at point 2.
    let text = markups("LPS", &[("c", ok.clone(), vec![1.0, 1.0, -1.0, 1.0])]);
    let e = slicer::parse_markups(&text, "x.mrk.json").unwrap_err();
    assert!(matches!(e, SlicerError::BadRadius { point: 2, .. }), "{e}");
    assert!(e.to_string().contains("control point 2"));
    // Unknown coordinate system.
    let text = markups("XYZ", &[("c", ok.clone(), vec![1.0; 4])]);
    assert!(matches!(
        slicer::parse_markups(&text, "x").unwrap_err(),
        SlicerError::CoordinateSystem { .. }
    ));
    // Two-component position.
    let text =
        markups("LPS", &[("c", ok.clone(), vec![1.0; 4])]).replacen("[0, 0, 1]", "[0, 0]", 1);
    let e = slicer::parse_markups(&text, "x").unwrap_err();
    assert!(matches!(e, SlicerError::BadPoint { point: 1, .. }), "{e}");
    // No radius measurement.
    let text =
        markups("LPS", &[("c", ok.clone(), vec![1.0; 4])]).replace("\"Radius\"", "\"Other\"");
    assert!(matches!(
        slicer::parse_markups(&text, "x").unwrap_err(),
        SlicerError::MissingRadius { .. }
    ));
    // Not JSON.
    let e = slicer::parse_markups("{\"markups\": [", "x").unwrap_err();
    assert!(matches!(e, SlicerError::Json { line: 1, .. }), "{e}");
    // Only a point list.
    let e = slicer::parse_markups(
        &format!(
            "{{\"@schema\": \"{}\", \"markups\": [{{\"type\": \"Fiducial\"}}]}}",
            slicer::MARKUPS_SCHEMA
        ),
        "x",
    )
    .unwrap_err();
    assert!(matches!(e, SlicerError::NoCurve { .. }), "{e}");
    // A curve far away from every earlier curve.
    let far = line([100.0, 0.0, 0.0], [0.0, 1.0, 0.0], 4);
    let a = slicer::parse_markups(&markups("LPS", &[("a", ok, vec![1.0; 4])]), "a").unwrap();
    let b = slicer::parse_markups(&markups("LPS", &[("b", far, vec![1.0; 4])]), "b").unwrap();
    let e =
        slicer::curves_to_branches(vec![("a".into(), a[0].clone()), ("b".into(), b[0].clone())])
            .unwrap_err();
    assert!(matches!(e, SlicerError::Detached { .. }), "{e}");
    let e =
        slicer::curves_to_branches(vec![("a".into(), a[0].clone()), ("a".into(), a[0].clone())])
            .unwrap_err();
    assert!(matches!(e, SlicerError::DuplicateName { .. }), "{e}");
}

/// Every shipped anatomy's parents are what `names::standard_parents` says (the table the import
/// trusts over geometric noise), and the shipped right/left pairs pass the side check.
#[test]
fn standard_parents_match_the_shipped_anatomies() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/vessels");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let tree = VesselTree::load(&path).unwrap();
        for b in tree.branches() {
            let allowed = names::standard_parents(&b.name)
                .unwrap_or_else(|| panic!("{}: {} is not standard", path.display(), b.name));
            match &b.parent {
                None => assert!(allowed.is_empty(), "{}", b.name),
                Some(p) => assert!(
                    allowed.contains(&p.as_str()),
                    "{}: {} <- {p}",
                    path.display(),
                    b.name
                ),
            }
        }
        let warnings = slicer::import_warnings(tree.branches());
        assert!(warnings.is_empty(), "{}: {warnings:?}", path.display());
        checked += 1;
    }
    assert_eq!(checked, 11);
    assert_eq!(names::ALL.len(), 19);
    assert_eq!(names::standard_parents("vertebral"), None);
}

/// A right and a left common iliac from the end of an abdominal aorta; `mirror` negates x (what
/// RAS coordinates read as LPS look like).
fn pelvis(names: [&str; 3], mirror: bool) -> Vec<vessel_tree::Branch> {
    let sx = if mirror { -1.0 } else { 1.0 };
    let curves = [
        (
            names[0],
            line([0.0, 0.0, 0.0], [0.0, 0.0, -1.0], 101),
            vec![8.0; 101],
        ),
        (
            names[1],
            line([0.0, 0.0, -100.0], [-sx, 0.0, -1.0], 41),
            vec![4.0; 41],
        ),
        (
            names[2],
            line([0.0, 0.0, -100.0], [sx, 0.0, -1.0], 41),
            vec![4.0; 41],
        ),
    ];
    let text = markups("LPS", &curves);
    let parsed = slicer::parse_markups(&text, "pelvis.mrk.json").unwrap();
    slicer::curves_to_branches(parsed.into_iter().map(|c| (c.name.clone(), c)).collect()).unwrap()
}

#[test]
fn import_warnings_name_mirrored_sides_unknown_names_and_missing_branches() {
    let good = pelvis(
        [
            names::ABDOMINAL_AORTA,
            names::RIGHT_COMMON_ILIAC,
            names::LEFT_COMMON_ILIAC,
        ],
        false,
    );
    let w = slicer::import_warnings(&good);
    // Only the missing rest of the anatomy.
    assert_eq!(w.len(), 1, "{w:?}");
    let ImportWarning::MissingStandard { missing } = &w[0] else {
        panic!("{w:?}");
    };
    assert_eq!(missing.len(), 16);
    assert!(missing.contains(&names::RCCA) && !missing.contains(&names::LEFT_COMMON_ILIAC));
    let msg = w[0].to_string();
    assert!(
        msg.starts_with("standard branches missing: ascending_aorta, aortic_arch, "),
        "{msg}"
    );

    let mirrored = pelvis(
        [
            names::ABDOMINAL_AORTA,
            names::RIGHT_COMMON_ILIAC,
            names::LEFT_COMMON_ILIAC,
        ],
        true,
    );
    let w = slicer::import_warnings(&mirrored);
    let m: Vec<_> = w
        .iter()
        .filter(|w| matches!(w, ImportWarning::Mirrored { .. }))
        .collect();
    assert_eq!(m.len(), 1, "{w:?}");
    assert!(matches!(
        m[0],
        ImportWarning::Mirrored { right: "right_common_iliac", left: "left_common_iliac", right_x_mm, left_x_mm }
            if *right_x_mm > 0.0 && *left_x_mm < 0.0
    ));
    let msg = m[0].to_string();
    assert!(msg.contains("mirrored") && msg.contains("RAS"), "{msg}");

    let wrong = pelvis(
        ["Abdominal_Aorta", "right_comon_iliac", "median_sacral"],
        false,
    );
    let w = slicer::import_warnings(&wrong);
    assert_eq!(
        w[..3],
        [
            ImportWarning::UnknownName {
                branch: "Abdominal_Aorta".into(),
                suggestion: Some(names::ABDOMINAL_AORTA)
            },
            ImportWarning::UnknownName {
                branch: "right_comon_iliac".into(),
                suggestion: Some(names::RIGHT_COMMON_ILIAC)
            },
            ImportWarning::UnknownName {
                branch: "median_sacral".into(),
                suggestion: None
            },
        ]
    );
    assert_eq!(
        w[0].to_string(),
        "branch \"Abdominal_Aorta\" is not a standard branch name (did you mean \"abdominal_aorta\"?)"
    );
    assert!(matches!(&w[3], ImportWarning::MissingStandard { missing } if missing.len() == 19));
    assert_eq!(
        slicer::closest_standard_name("Left Common Carotid Artery"),
        Some(names::LCCA)
    );
    assert_eq!(slicer::closest_standard_name("RCCA"), Some(names::RCCA));
    assert_eq!(slicer::closest_standard_name("vertebral"), None);
    // An abbreviation one letter from another vessel's is not taken for it.
    assert_eq!(
        slicer::closest_standard_name("LCIA"),
        Some(names::LEFT_COMMON_ILIAC)
    );
    assert_eq!(slicer::closest_standard_name("lxca"), None);
}

#[test]
fn bovine_lcca_takes_the_bct_and_a_detached_standard_child_is_an_error() {
    let text = markups(
        "LPS",
        &[
            (
                "aortic_arch",
                line([-30.0, 0.0, 0.0], [1.0, 0.0, 0.0], 61),
                vec![12.0; 61],
            ),
            (
                "bct",
                line([-20.0, 0.0, 0.0], [0.0, 0.0, 1.0], 41),
                vec![6.0; 41],
            ),
            // Leaves the BCT 10 mm up, inside the arch's lumen too (10 mm from its axis).
            (
                "lcca",
                line([-20.0, 0.0, 10.0], [1.0, 0.0, 1.0], 30),
                vec![3.5; 30],
            ),
            // Starts 30 mm from the LCCA: outside its standard parent, the LCCA.
            (
                "lica",
                line([0.0, 40.0, 40.0], [0.0, 0.0, 1.0], 10),
                vec![2.5; 10],
            ),
        ],
    );
    let mut curves: Vec<_> = slicer::parse_markups(&text, "neck.mrk.json")
        .unwrap()
        .into_iter()
        .map(|c| (c.name.clone(), c))
        .collect();
    let lica = curves.pop().unwrap();
    let b = slicer::curves_to_branches(curves.clone()).unwrap();
    assert_eq!(b[2].parent.as_deref(), Some("bct"));
    assert!((b[2].takeoff_mm - 10.0).abs() < 1e-9);
    curves.push(lica);
    let e = slicer::curves_to_branches(curves).unwrap_err();
    assert!(
        matches!(&e, SlicerError::Detached { branch, nearest, .. } if branch == "lica" && nearest == "lcca"),
        "{e}"
    );
}
