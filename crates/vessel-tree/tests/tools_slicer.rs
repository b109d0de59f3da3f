//! 3D Slicer markups import on synthetic files.

use std::fmt::Write as _;

use vessel_tree::slicer::{self, SlicerError};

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
    let e = slicer::parse_markups("{\"markups\": [{\"type\": \"Fiducial\"}]}", "x").unwrap_err();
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
