//! The JSON file format: round trips, canonical bytes, and one test per malformed-file error.

mod core_support;

use nalgebra::{Point3, Vector3};
use vessel_tree::{FileErrorKind, TreeError, VesselTree};

/// A valid file: trunk (z 0 -> 100, r 10), side (from trunk at 60 mm, -x, r 3), tip (from side at
/// 20 mm, +y, r 1.5).
const BASE: &str = r#"{
  "format": "hmmarl-vessel-tree",
  "version": 1,
  "name": "base",
  "arch_type": "type_ii",
  "bovine": false,
  "coordinate_system": "LPS",
  "units": "mm",
  "insertion": {"branch": "trunk", "point_mm": [0.0, 0.0, 1.0], "direction": [0.0, 0.0, 1.0]},
  "branches": [
    {"name": "trunk", "parent": null, "takeoff_mm": 0.0,
     "points_mm": [[0.0, 0.0, 0.0], [0.0, 0.0, 50.0], [0.0, 0.0, 100.0]],
     "radii_mm": [10.0, 10.0, 10.0]},
    {"name": "side", "parent": "trunk", "takeoff_mm": 60.0,
     "points_mm": [[0.0, 0.0, 60.0], [-25.0, 0.0, 60.0], [-50.0, 0.0, 60.0]],
     "radii_mm": [3.0, 3.0, 3.0]},
    {"name": "tip", "parent": "side", "takeoff_mm": 20.0,
     "points_mm": [[-20.0, 0.0, 60.0], [-20.0, 10.0, 60.0]],
     "radii_mm": [1.5, 1.5]}
  ],
  "regions": [
    {"name": "insertion", "branch": "trunk", "start_mm": 0.0, "end_mm": 10.0},
    {"name": "tip_all", "branch": "tip", "start_mm": 0.0, "end_mm": 10.0}
  ]
}
"#;

const FILE: &str = "patient-x.json";

/// `BASE` with `from` replaced by `to` (which must occur exactly once).
fn edit(from: &str, to: &str) -> String {
    assert_eq!(
        BASE.matches(from).count(),
        1,
        "edit target {from:?} must be unique"
    );
    BASE.replace(from, to)
}

/// Parses `text`, expects a tree error, checks the message names the file, and returns it.
fn tree_err(text: &str) -> (TreeError, String) {
    let e = VesselTree::from_json_str(text, FILE).expect_err("must be rejected");
    let msg = e.to_string();
    assert!(msg.starts_with("patient-x.json: "), "{msg}");
    match e.kind {
        FileErrorKind::Tree(t) => (t, msg),
        other => panic!("expected a tree error, got {other:?}"),
    }
}

fn file_err(text: &str) -> (FileErrorKind, String) {
    let e = VesselTree::from_json_str(text, FILE).expect_err("must be rejected");
    let msg = e.to_string();
    assert!(msg.starts_with("patient-x.json: "), "{msg}");
    (e.kind, msg)
}

#[test]
fn base_is_valid() {
    let t = VesselTree::from_json_str(BASE, FILE).unwrap();
    assert_eq!(t.name(), "base");
    assert_eq!(t.arch_type(), Some(vessel_tree::ArchType::TypeII));
    assert_eq!(t.branches().len(), 3);
    assert_eq!(t.branch_id("tip"), Some(2));
    assert_eq!(t.parent(2), Some(1));
    assert_eq!(t.children(0), &[1]);
    assert_eq!(t.length_mm(1), 50.0);
    assert_eq!(t.arc_lengths(0), &[0.0, 50.0, 100.0]);
    assert_eq!(t.region("tip_all").unwrap().branch, "tip");
}

#[test]
fn round_trip_save_load_is_exact() {
    let mut parts = core_support::y_parts();
    // Awkward floats: shortest round-trip formatting must preserve every bit.
    parts.branches[1].points_mm[3].y = 0.1 + 0.2;
    parts.branches[1].radii_mm[5] = 3.0 + 1e-13;
    parts.branches[2].points_mm[7].x = 1.0 / 3.0;
    parts.arch_type = Some(vessel_tree::ArchType::TypeIII);
    parts.bovine = true;
    let tree = parts.build().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("y.json");
    tree.save(&path).unwrap();
    let back = VesselTree::load(&path).unwrap();
    assert_eq!(back, tree);
    assert_eq!(
        back.branch(1).points_mm[3].y.to_bits(),
        (0.1f64 + 0.2).to_bits()
    );
    // Canonical: writing the loaded tree gives the same bytes.
    assert_eq!(
        back.to_json_string(),
        std::fs::read_to_string(&path).unwrap()
    );
}

#[test]
fn writer_is_deterministic_and_canonical() {
    let a = core_support::y_tree().to_json_string();
    let b = core_support::y_tree().to_json_string();
    assert_eq!(a, b);
    assert!(a.starts_with("{\n  \"format\": \"hmmarl-vessel-tree\",\n  \"version\": 1,\n"));
    assert!(
        a.contains("        [0.0, 0.0, 1.0],\n"),
        "one point per line"
    );
    assert!(a.ends_with("}\n"));
    // Re-parsing the base and writing it is stable under a second round.
    let t = VesselTree::from_json_str(BASE, FILE).unwrap();
    let once = t.to_json_string();
    let twice = VesselTree::from_json_str(&once, FILE)
        .unwrap()
        .to_json_string();
    assert_eq!(once, twice);
}

#[test]
fn readme_example_is_canonical() {
    let readme = include_str!("../../../assets/vessels/README.md");
    let start = readme.find("```json\n").expect("README has a JSON example") + 8;
    let end = start + readme[start..].find("```").unwrap();
    let example = &readme[start..end];
    let tree = VesselTree::from_json_str(example, "README example").unwrap();
    assert_eq!(
        tree.to_json_string(),
        example,
        "the README example is in canonical layout"
    );
}

#[test]
fn missing_file_is_an_io_error_naming_the_path() {
    let e = VesselTree::load("/nonexistent/dir/patient-99.json").unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Io(_)));
    assert!(
        e.to_string()
            .starts_with("/nonexistent/dir/patient-99.json: "),
        "{e}"
    );
}

// ---- file-level errors ------------------------------------------------------------------

#[test]
fn syntax_error_reports_line_and_column() {
    let (k, msg) = file_err(&edit("\"bovine\": false,", "\"bovine\": false,,"));
    match k {
        FileErrorKind::Json { line, .. } => assert_eq!(line, 6),
        other => panic!("{other:?}"),
    }
    assert!(msg.contains("line 6 column"), "{msg}");
}

#[test]
fn nan_literal_is_a_syntax_error() {
    let (k, _) = file_err(&edit("[-25.0, 0.0, 60.0]", "[-25.0, NaN, 60.0]"));
    assert!(matches!(k, FileErrorKind::Json { line: 15, .. }), "{k:?}");
}

#[test]
fn unknown_field_is_rejected() {
    let (k, msg) = file_err(&edit(
        "\"takeoff_mm\": 60.0,",
        "\"takeoff_mm\": 60.0, \"colour\": 1,",
    ));
    assert!(matches!(k, FileErrorKind::Json { .. }));
    assert!(msg.contains("unknown field `colour`"), "{msg}");
    let (_, msg) = file_err(&edit(
        "\"bovine\": false,",
        "\"bovine\": false, \"extra\": 0,",
    ));
    assert!(msg.contains("unknown field `extra`"), "{msg}");
}

#[test]
fn missing_field_is_rejected() {
    let (k, msg) = file_err(&edit("\"bovine\": false,\n", ""));
    assert!(matches!(k, FileErrorKind::Json { .. }));
    assert!(msg.contains("missing field `bovine`"), "{msg}");
}

#[test]
fn wrong_format_is_rejected() {
    let (k, msg) = file_err(&edit("\"hmmarl-vessel-tree\"", "\"stl\""));
    assert!(matches!(k, FileErrorKind::Format { ref found } if found == "stl"));
    assert!(msg.contains("format \"stl\""), "{msg}");
}

#[test]
fn unknown_version_is_rejected() {
    // A future version may have other fields: the version error must come first.
    let text = edit("\"version\": 1,", "\"version\": 2, \"new_field\": true,");
    let (k, msg) = file_err(&text);
    assert!(
        matches!(
            k,
            FileErrorKind::Version {
                found: 2,
                supported: 1
            }
        ),
        "{k:?}"
    );
    assert!(msg.contains("version 2 is not supported"), "{msg}");
}

#[test]
fn other_coordinate_system_or_units_are_rejected() {
    let (k, _) = file_err(&edit("\"LPS\"", "\"RAS\""));
    assert!(matches!(
        k,
        FileErrorKind::Convention {
            field: "coordinate_system",
            ..
        }
    ));
    let (k, msg) = file_err(&edit("\"units\": \"mm\"", "\"units\": \"cm\""));
    assert!(matches!(
        k,
        FileErrorKind::Convention { field: "units", .. }
    ));
    assert!(msg.contains("units \"cm\""), "{msg}");
}

// ---- tree errors, one per variant -------------------------------------------------------

#[test]
fn non_positive_radius() {
    let (e, msg) = tree_err(&edit("[3.0, 3.0, 3.0]", "[3.0, -1.0, 3.0]"));
    assert_eq!(
        e,
        TreeError::NonPositiveRadius {
            branch: "side".into(),
            point: 1,
            radius_mm: -1.0
        }
    );
    assert_eq!(
        msg,
        "patient-x.json: branch \"side\" point 1: radius -1.0 mm is not positive"
    );
    let (e, _) = tree_err(&edit("[1.5, 1.5]", "[1.5, 0.0]"));
    assert!(matches!(e, TreeError::NonPositiveRadius { point: 1, .. }));
}

#[test]
fn coordinate_out_of_range() {
    let (e, msg) = tree_err(&edit("[-20.0, 10.0, 60.0]", "[-20.0, 10.0, -5000.5]"));
    assert_eq!(
        e,
        TreeError::CoordinateOutOfRange {
            branch: "tip".into(),
            point: 1,
            axis: 'z',
            value: -5000.5
        }
    );
    assert_eq!(
        msg,
        "patient-x.json: branch \"tip\" point 1: coordinate z = -5000.5 mm is outside the \
         anatomical bounds (|coordinate| <= 5000.0 mm)"
    );
}

#[test]
fn radius_out_of_range() {
    let (e, msg) = tree_err(&edit("[10.0, 10.0, 10.0]", "[10.0, 50.5, 10.0]"));
    assert_eq!(
        e,
        TreeError::RadiusOutOfRange {
            branch: "trunk".into(),
            point: 1,
            radius_mm: 50.5
        }
    );
    assert_eq!(
        msg,
        "patient-x.json: branch \"trunk\" point 1: radius 50.5 mm is outside the anatomical \
         bounds (0 < radius <= 50.0 mm)"
    );
}

#[test]
fn duplicate_name() {
    let (e, msg) = tree_err(&edit("\"name\": \"tip\"", "\"name\": \"side\""));
    assert_eq!(
        e,
        TreeError::DuplicateName {
            branch: "side".into(),
            index: 2,
            first_index: 1
        }
    );
    assert!(
        msg.contains("branch \"side\" (#2): duplicate name"),
        "{msg}"
    );
}

#[test]
fn empty_name() {
    let (e, _) = tree_err(&edit("\"name\": \"tip\"", "\"name\": \"\""));
    assert_eq!(e, TreeError::EmptyName { index: 2 });
}

#[test]
fn too_few_points() {
    let (e, msg) = tree_err(&edit(
        "[[-20.0, 0.0, 60.0], [-20.0, 10.0, 60.0]],\n     \"radii_mm\": [1.5, 1.5]",
        "[[-20.0, 0.0, 60.0]],\n     \"radii_mm\": [1.5]",
    ));
    assert_eq!(
        e,
        TreeError::TooFewPoints {
            branch: "tip".into(),
            count: 1
        }
    );
    assert!(msg.contains("1 centerline point(s)"), "{msg}");
}

#[test]
fn points_radii_length_mismatch() {
    let (e, msg) = tree_err(&edit("[1.5, 1.5]", "[1.5, 1.5, 1.5]"));
    assert_eq!(
        e,
        TreeError::LengthMismatch {
            branch: "tip".into(),
            points: 2,
            radii: 3
        }
    );
    assert!(msg.contains("2 points but 3 radii"), "{msg}");
}

#[test]
fn zero_length_segment() {
    let (e, msg) = tree_err(&edit("[-25.0, 0.0, 60.0]", "[0.0, 0.0, 60.0]"));
    assert_eq!(
        e,
        TreeError::ZeroLengthSegment {
            branch: "side".into(),
            point: 0
        }
    );
    assert!(
        msg.contains("branch \"side\" point 0: zero-length segment"),
        "{msg}"
    );
}

#[test]
fn unknown_parent() {
    let (e, msg) = tree_err(&edit("\"parent\": \"side\"", "\"parent\": \"sid\""));
    assert_eq!(
        e,
        TreeError::UnknownParent {
            branch: "tip".into(),
            parent: "sid".into()
        }
    );
    assert!(
        msg.contains("branch \"tip\": unknown parent \"sid\""),
        "{msg}"
    );
}

#[test]
fn missing_root() {
    let (e, _) = tree_err(&edit("\"parent\": null", "\"parent\": \"tip\""));
    assert_eq!(e, TreeError::MissingRoot);
}

#[test]
fn several_roots() {
    let (e, msg) = tree_err(&edit("\"parent\": \"side\"", "\"parent\": null"));
    assert_eq!(
        e,
        TreeError::SeveralRoots {
            first: "trunk".into(),
            second: "tip".into()
        }
    );
    assert!(msg.contains("\"trunk\" and \"tip\""), "{msg}");
}

#[test]
fn parent_cycle() {
    // side -> tip -> side, with trunk still the root.
    let (e, msg) = tree_err(&edit("\"parent\": \"trunk\"", "\"parent\": \"tip\""));
    assert_eq!(
        e,
        TreeError::Cycle {
            branch: "side".into(),
            cycle: vec!["side".into(), "tip".into(), "side".into()]
        }
    );
    assert!(msg.contains("parent cycle side -> tip -> side"), "{msg}");
}

#[test]
fn parent_listed_after_child() {
    // Swap the order of side and tip.
    let side = "    {\"name\": \"side\", \"parent\": \"trunk\", \"takeoff_mm\": 60.0,\n     \"points_mm\": [[0.0, 0.0, 60.0], [-25.0, 0.0, 60.0], [-50.0, 0.0, 60.0]],\n     \"radii_mm\": [3.0, 3.0, 3.0]},\n";
    let tip = "    {\"name\": \"tip\", \"parent\": \"side\", \"takeoff_mm\": 20.0,\n     \"points_mm\": [[-20.0, 0.0, 60.0], [-20.0, 10.0, 60.0]],\n     \"radii_mm\": [1.5, 1.5]}\n";
    let swapped = edit(
        &format!("{side}{tip}"),
        &format!(
            "{},\n{}\n",
            tip.trim_end().trim_end_matches('}').to_owned() + "}",
            side.trim_end().trim_end_matches(',')
        ),
    );
    let (e, msg) = tree_err(&swapped);
    assert_eq!(
        e,
        TreeError::ParentAfterChild {
            branch: "tip".into(),
            index: 1,
            parent: "side".into(),
            parent_index: 2
        }
    );
    assert!(msg.contains("is listed after it"), "{msg}");
}

#[test]
fn root_takeoff_not_zero() {
    let (e, _) = tree_err(&edit(
        "\"parent\": null, \"takeoff_mm\": 0.0",
        "\"parent\": null, \"takeoff_mm\": 5.0",
    ));
    assert_eq!(
        e,
        TreeError::RootTakeoff {
            branch: "trunk".into(),
            takeoff_mm: 5.0
        }
    );
}

#[test]
fn takeoff_outside_parent() {
    let (e, msg) = tree_err(&edit("\"takeoff_mm\": 20.0", "\"takeoff_mm\": 55.0"));
    assert_eq!(
        e,
        TreeError::TakeoffOutsideParent {
            branch: "tip".into(),
            parent: "side".into(),
            takeoff_mm: 55.0,
            parent_length_mm: 50.0
        }
    );
    assert!(
        msg.contains("take-off at 55.0 mm is outside parent \"side\" (0 to 50.0 mm)"),
        "{msg}"
    );
    let (e, _) = tree_err(&edit("\"takeoff_mm\": 20.0", "\"takeoff_mm\": -1.0"));
    assert!(matches!(e, TreeError::TakeoffOutsideParent { .. }));
}

#[test]
fn takeoff_off_the_parent_centerline() {
    // tip starts at x = -20 but claims to leave side at 30 mm (x = -30): 10 mm away, radius 3.
    let (e, msg) = tree_err(&edit("\"takeoff_mm\": 20.0", "\"takeoff_mm\": 30.0"));
    assert_eq!(
        e,
        TreeError::TakeoffOffParent {
            branch: "tip".into(),
            parent: "side".into(),
            takeoff_mm: 30.0,
            distance_mm: 10.0,
            radius_mm: 3.0
        }
    );
    assert!(
        msg.contains("branch \"tip\" point 0: 10.0 mm from parent \"side\""),
        "{msg}"
    );
    // Within the radius is fine: 2 mm off the centerline, radius 3.
    let ok = edit("\"takeoff_mm\": 20.0", "\"takeoff_mm\": 22.0");
    VesselTree::from_json_str(&ok, FILE).unwrap();
}

#[test]
fn insertion_unknown_branch() {
    let (e, _) = tree_err(&edit(
        "\"branch\": \"trunk\", \"point_mm\"",
        "\"branch\": \"femoral\", \"point_mm\"",
    ));
    assert_eq!(
        e,
        TreeError::InsertionUnknownBranch {
            branch: "femoral".into()
        }
    );
}

#[test]
fn insertion_outside_lumen() {
    let (e, msg) = tree_err(&edit(
        "\"point_mm\": [0.0, 0.0, 1.0]",
        "\"point_mm\": [12.0, 0.0, 1.0]",
    ));
    assert_eq!(
        e,
        TreeError::InsertionOutsideLumen {
            branch: "trunk".into(),
            distance_mm: 12.0,
            radius_mm: 10.0
        }
    );
    assert!(
        msg.contains("insertion: point is 12.0 mm from branch \"trunk\""),
        "{msg}"
    );
}

#[test]
fn insertion_direction_not_unit() {
    let (e, _) = tree_err(&edit(
        "\"direction\": [0.0, 0.0, 1.0]",
        "\"direction\": [0.0, 0.0, 2.0]",
    ));
    assert_eq!(e, TreeError::InsertionDirection { norm: 2.0 });
    let (e, _) = tree_err(&edit(
        "\"direction\": [0.0, 0.0, 1.0]",
        "\"direction\": [0.0, 0.0, 0.0]",
    ));
    assert_eq!(e, TreeError::InsertionDirection { norm: 0.0 });
}

#[test]
fn region_unknown_branch() {
    let (e, msg) = tree_err(&edit("\"branch\": \"tip\"", "\"branch\": \"lica\""));
    assert_eq!(
        e,
        TreeError::RegionUnknownBranch {
            region: "tip_all".into(),
            branch: "lica".into()
        }
    );
    assert!(
        msg.contains("region \"tip_all\": unknown branch \"lica\""),
        "{msg}"
    );
}

#[test]
fn region_interval_outside_branch() {
    let (e, msg) = tree_err(&edit(
        "\"start_mm\": 0.0, \"end_mm\": 10.0}\n",
        "\"start_mm\": 0.0, \"end_mm\": 10.5}\n",
    ));
    assert_eq!(
        e,
        TreeError::RegionInterval {
            region: "tip_all".into(),
            branch: "tip".into(),
            start_mm: 0.0,
            end_mm: 10.5,
            length_mm: 10.0
        }
    );
    assert!(
        msg.contains("interval 0.0 to 10.5 mm is not within branch \"tip\""),
        "{msg}"
    );
    // Reversed interval.
    let (e, _) = tree_err(&edit(
        "\"start_mm\": 0.0, \"end_mm\": 10.0}\n",
        "\"start_mm\": 6.0, \"end_mm\": 5.0}\n",
    ));
    assert!(matches!(e, TreeError::RegionInterval { .. }));
}

#[test]
fn duplicate_region() {
    let (e, _) = tree_err(&edit("\"name\": \"tip_all\"", "\"name\": \"insertion\""));
    assert_eq!(
        e,
        TreeError::DuplicateRegion {
            region: "insertion".into()
        }
    );
}

#[test]
fn empty_region_name() {
    let (e, _) = tree_err(&edit("\"name\": \"tip_all\"", "\"name\": \"\""));
    assert_eq!(e, TreeError::EmptyRegionName { index: 1 });
}

// NaN and infinity cannot be written in JSON (see `nan_literal_is_a_syntax_error`), so the
// non-finite variants are reached through `from_parts`, which generators and importers use.

#[test]
fn non_finite_coordinate() {
    let mut parts = core_support::y_parts();
    parts.branches[1].points_mm[4].z = f64::NAN;
    let e = parts.build().unwrap_err();
    assert!(
        matches!(e, TreeError::NonFiniteCoordinate { ref branch, point: 4, axis: 'z', .. } if branch == "right")
    );
    assert_eq!(
        e.to_string(),
        "branch \"right\" point 4: coordinate z = NaN is not finite"
    );
}

#[test]
fn non_finite_radius() {
    let mut parts = core_support::y_parts();
    parts.branches[3].radii_mm[2] = f64::INFINITY;
    let e = parts.build().unwrap_err();
    assert_eq!(
        e,
        TreeError::NonFiniteRadius {
            branch: "twig".into(),
            point: 2,
            radius_mm: f64::INFINITY
        }
    );
    assert_eq!(
        e.to_string(),
        "branch \"twig\" point 2: radius inf mm is not finite"
    );
}

#[test]
fn insertion_non_finite() {
    let mut parts = core_support::y_parts();
    parts.insertion.point_mm = Point3::new(0.0, f64::NAN, 1.0);
    assert!(matches!(
        parts.build().unwrap_err(),
        TreeError::InsertionNonFinite { axis: 'y', .. }
    ));
    let mut parts = core_support::y_parts();
    parts.insertion.direction = Vector3::new(f64::NAN, 0.0, 1.0);
    assert!(matches!(
        parts.build().unwrap_err(),
        TreeError::InsertionDirection { .. }
    ));
}

#[test]
fn into_parts_and_build_round_trip() {
    let t = core_support::y_tree();
    let again = t.clone().into_parts().build().unwrap();
    assert_eq!(again, t);
    assert_eq!(t.to_parts(), core_support::y_parts());
}

#[test]
fn round_trip_is_bit_exact_on_a_tortuous_tree() {
    // Thousands of computed (awkward) coordinates: the parser must read back the exact bits
    // (serde_json's float_roundtrip), or take-offs at the very end of a parent fail validation.
    let tree = core_support::realistic_tree();
    let back = VesselTree::from_json_str(&tree.to_json_string(), "realistic").unwrap();
    for (a, b) in tree.branches().iter().zip(back.branches()) {
        for (p, q) in a.points_mm.iter().zip(&b.points_mm) {
            for k in 0..3 {
                assert_eq!(p[k].to_bits(), q[k].to_bits(), "branch {}", a.name);
            }
        }
        for (r, s) in a.radii_mm.iter().zip(&b.radii_mm) {
            assert_eq!(r.to_bits(), s.to_bits());
        }
        assert_eq!(a.takeoff_mm.to_bits(), b.takeoff_mm.to_bits());
    }
    assert_eq!(back, tree);
}

#[test]
fn arclengths_a_hair_beyond_the_end_are_accepted() {
    // side is 50 mm long; a take-off and a region end 1e-7 mm beyond it pass (rounding of
    // arc lengths summed in another order), 1e-3 mm does not.
    let text = edit("\"takeoff_mm\": 20.0", "\"takeoff_mm\": 50.0000001").replace(
        "[[-20.0, 0.0, 60.0], [-20.0, 10.0, 60.0]]",
        "[[-50.0, 0.0, 60.0], [-50.0, 10.0, 60.0]]",
    );
    VesselTree::from_json_str(&text, FILE).unwrap();
    let text = edit("\"takeoff_mm\": 20.0", "\"takeoff_mm\": 50.001").replace(
        "[[-20.0, 0.0, 60.0], [-20.0, 10.0, 60.0]]",
        "[[-50.0, 0.0, 60.0], [-50.0, 10.0, 60.0]]",
    );
    let (e, _) = tree_err(&text);
    assert!(matches!(e, TreeError::TakeoffOutsideParent { .. }), "{e:?}");
    let text = edit(
        "\"start_mm\": 0.0, \"end_mm\": 10.0}\n",
        "\"start_mm\": 0.0, \"end_mm\": 10.0000001}\n",
    );
    VesselTree::from_json_str(&text, FILE).unwrap();
}

#[test]
fn not_an_object_is_rejected_plainly() {
    let (k, msg) = file_err("[1, 2, 3]");
    assert!(matches!(k, FileErrorKind::Json { line: 1, .. }), "{k:?}");
    assert!(
        msg.contains("expected a JSON object (a vessel tree)"),
        "{msg}"
    );
    let (k, _) = file_err("");
    assert!(matches!(k, FileErrorKind::Json { .. }));
}
