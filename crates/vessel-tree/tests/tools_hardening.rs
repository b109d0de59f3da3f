//! Regressions of issue 16 (hardening), one test per defect: anatomically implausible
//! coordinates and radii, the parent of sibling curves in the 3D Slicer import, and the markups
//! `@schema` check. These use only the public API that existed before the fixes, so that each
//! test can be run against the old code to see it fail.

use std::fmt::Write as _;

use nalgebra::{Point3, Vector3};
use vessel_tree::mesh;
use vessel_tree::plot::{self, PlotOptions};
use vessel_tree::slicer;
use vessel_tree::{Branch, Insertion, Region, VesselTree};

/// A trunk (z 0 -> 100, r 10), a side branch (from 60 mm, -x, r 3) and a tip on the side branch
/// whose last point is `tip_end`; the trunk's middle radius is `trunk_radius`.
fn tree_json(tip_end: [f64; 3], trunk_radius: f64) -> String {
    format!(
        r#"{{
  "format": "hmmarl-vessel-tree", "version": 1, "name": "bounds", "arch_type": null,
  "bovine": false, "coordinate_system": "LPS", "units": "mm",
  "insertion": {{"branch": "trunk", "point_mm": [0.0, 0.0, 1.0], "direction": [0.0, 0.0, 1.0]}},
  "branches": [
    {{"name": "trunk", "parent": null, "takeoff_mm": 0.0,
     "points_mm": [[0.0, 0.0, 0.0], [0.0, 0.0, 50.0], [0.0, 0.0, 100.0]],
     "radii_mm": [10.0, {trunk_radius:?}, 10.0]}},
    {{"name": "side", "parent": "trunk", "takeoff_mm": 60.0,
     "points_mm": [[0.0, 0.0, 60.0], [-25.0, 0.0, 60.0], [-50.0, 0.0, 60.0]],
     "radii_mm": [3.0, 3.0, 3.0]}},
    {{"name": "tip", "parent": "side", "takeoff_mm": 20.0,
     "points_mm": [[-20.0, 0.0, 60.0], [{:?}, {:?}, {:?}]],
     "radii_mm": [1.5, 1.5]}}
  ],
  "regions": []
}}
"#,
        tip_end[0], tip_end[1], tip_end[2]
    )
}

#[test]
fn tree_with_1e300_coordinate_or_60_mm_radius_is_rejected_naming_branch_and_point() {
    let e = VesselTree::from_json_str(&tree_json([-20.0, 1e300, 60.0], 10.0), "far.json")
        .expect_err("a coordinate of 1e300 mm is not anatomy");
    let msg = e.to_string();
    assert!(
        msg.starts_with("far.json: branch \"tip\" point 1: coordinate y = 1e300 mm")
            && msg.contains("anatomical bounds")
            && msg.contains("5000.0 mm"),
        "{msg}"
    );
    let e = VesselTree::from_json_str(&tree_json([-20.0, 10.0, 60.0], 60.0), "wide.json")
        .expect_err("a 60 mm radius is not anatomy");
    let msg = e.to_string();
    assert!(
        msg.starts_with("wide.json: branch \"trunk\" point 1: radius 60.0 mm")
            && msg.contains("50.0 mm"),
        "{msg}"
    );
    // The bounds themselves are accepted.
    VesselTree::from_json_str(&tree_json([-20.0, 5000.0, 60.0], 50.0), "edge.json").unwrap();
    VesselTree::from_json_str(&tree_json([-20.0, -5000.0, 60.0], 50.0), "edge.json").unwrap();
}

fn tube(points: Vec<Point3<f64>>, radius: f64) -> Vec<Branch> {
    let n = points.len();
    vec![Branch {
        name: "tube".into(),
        parent: None,
        takeoff_mm: 0.0,
        points_mm: points,
        radii_mm: vec![radius; n],
    }]
}

#[test]
fn mesh_of_1e300_coordinates_is_an_error_not_a_panic() {
    // One far point: the grid's extent overflows the voxel count.
    let far = tube(
        vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 1e300, 0.0)],
        2.0,
    );
    let e = mesh::lumen_mesh(&far, 1.0).expect_err("cannot mesh a 1e300 mm tube");
    assert!(e.to_string().contains("voxels"), "{e}");
    // A small tube translated to 1e300: the extent is small but grid steps would vanish.
    let shifted = tube(
        vec![Point3::new(1e300, 0.0, 0.0), Point3::new(1e300, 0.0, 10.0)],
        2.0,
    );
    assert!(mesh::lumen_mesh(&shifted, 1.0).is_err());
    // Fewer radii than points: an error naming the branch, not an index panic.
    let mut short = tube(
        vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 0.0, 10.0)],
        2.0,
    );
    short[0].radii_mm.pop();
    let e = mesh::lumen_mesh(&short, 1.0).expect_err("radii missing");
    assert!(e.to_string().contains("branch \"tube\""), "{e}");
    // Non-finite input.
    let nan = tube(
        vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, f64::NAN, 10.0)],
        2.0,
    );
    let e = mesh::lumen_mesh(&nan, 1.0).expect_err("NaN coordinate");
    assert!(e.to_string().contains("point 1"), "{e}");
}

#[test]
fn plot_of_a_tree_too_large_for_an_image_names_its_extent_not_the_scale() {
    // A tree at the bounds: 9000 mm tall, radius 50 mm; valid, but 13,800 pixels tall at the
    // default 1.5 pixels/mm.
    let points: Vec<Point3<f64>> = (0..=90)
        .map(|i| Point3::new(0.0, 0.0, -4500.0 + 100.0 * i as f64))
        .collect();
    let tree = VesselTree::from_parts(
        "tall".into(),
        None,
        false,
        tube(points, 50.0),
        Insertion {
            branch: "tube".into(),
            point_mm: Point3::new(0.0, 0.0, 0.0),
            direction: Vector3::new(0.0, 0.0, 1.0),
        },
        vec![Region {
            name: "insertion".into(),
            branch: "tube".into(),
            start_mm: 10.0,
            end_mm: 20.0,
        }],
    )
    .unwrap();
    let e = plot::render(&tree, &PlotOptions::default()).expect_err("too tall an image");
    let msg = e.to_string();
    assert!(
        msg.contains("spans 100 x 9100 mm") && msg.contains("use pixels_per_mm <= 0.8"),
        "{msg}"
    );
    // At the suggested scale it renders.
    let ok = plot::render(
        &tree,
        &PlotOptions {
            pixels_per_mm: 0.8,
            ..PlotOptions::default()
        },
    )
    .unwrap();
    assert!(ok.height <= 8000);
    // The other tools on the same validated tree answer without panicking.
    let s = vessel_tree::stats::tree_stats(&tree);
    assert_eq!(s.name, "tall");
    assert!(mesh::lumen_mesh(tree.branches(), 0.5).is_err());
}

/// One markups file: `schema` (`None`: no `@schema` field) and LPS curves.
fn markups(schema: Option<&str>, curves: &[(&str, Vec<[f64; 3]>, f64)]) -> String {
    let mut s = String::from("{");
    if let Some(schema) = schema {
        let _ = write!(s, "\"@schema\": \"{schema}\", ");
    }
    s.push_str("\"markups\": [");
    for (ci, (name, pts, radius)) in curves.iter().enumerate() {
        if ci > 0 {
            s.push(',');
        }
        let cps: Vec<String> = pts
            .iter()
            .map(|p| format!("{{\"position\": [{:?}, {:?}, {:?}]}}", p[0], p[1], p[2]))
            .collect();
        let radii: Vec<String> = pts.iter().map(|_| format!("{radius:?}")).collect();
        let _ = write!(
            s,
            "{{\"type\": \"Curve\", \"name\": \"{name}\", \"coordinateSystem\": \"LPS\", \"controlPoints\": [{}], \"measurements\": [{{\"name\": \"Radius\", \"controlPointValues\": [{}]}}]}}",
            cps.join(", "),
            radii.join(", ")
        );
    }
    s.push_str("]}\n");
    s
}

const SCHEMA_V100: &str = "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.0.json#";

fn segment(from: [f64; 3], to: [f64; 3], n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|i| {
            let f = i as f64 / (n - 1) as f64;
            std::array::from_fn(|k| from[k] + (to[k] - from[k]) * f)
        })
        .collect()
}

#[test]
fn slicer_import_rejects_1e300_coordinates_and_60_mm_radii() {
    let mut pts = segment([0.0, 0.0, 0.0], [0.0, 0.0, 30.0], 4);
    pts[1][0] = 1e300;
    let e = slicer::parse_markups(
        &markups(Some(SCHEMA_V100), &[("c", pts, 3.0)]),
        "x.mrk.json",
    )
    .expect_err("1e300 mm is not a scan coordinate");
    let msg = e.to_string();
    assert!(
        msg.starts_with("x.mrk.json: markup #0 \"c\" control point 1:") && msg.contains("5000"),
        "{msg}"
    );
    let pts = segment([0.0, 0.0, 0.0], [0.0, 0.0, 30.0], 4);
    let e = slicer::parse_markups(
        &markups(Some(SCHEMA_V100), &[("c", pts, 60.0)]),
        "x.mrk.json",
    )
    .expect_err("a 60 mm radius is not a lumen");
    let msg = e.to_string();
    assert!(
        msg.contains("control point 0") && msg.contains("radius 60.0 mm") && msg.contains("50"),
        "{msg}"
    );
}

/// The abdominal aorta (down the z axis to z = -100) and both common iliacs from its end; the
/// left one starts 0.014 mm off the bifurcation point, on the right iliac's axis, so that the
/// right iliac's first point is its nearest centerline point.
fn iliac_bifurcation(names: [&str; 3]) -> Vec<(String, slicer::Curve)> {
    let text = markups(
        Some(SCHEMA_V100),
        &[
            (
                names[0],
                segment([0.0, 0.0, 0.0], [0.0, 0.0, -100.0], 51),
                8.0,
            ),
            (
                names[1],
                segment([0.0, 0.0, -100.0], [-40.0, 0.0, -140.0], 41),
                4.0,
            ),
            (
                names[2],
                segment([-0.01, 0.0, -100.01], [40.0, 0.0, -140.0], 41),
                4.0,
            ),
        ],
    );
    slicer::parse_markups(&text, "pelvis.mrk.json")
        .unwrap()
        .into_iter()
        .map(|c| (c.name.clone(), c))
        .collect()
}

#[test]
fn sibling_curves_at_one_bifurcation_get_the_trunk_as_parent_not_each_other() {
    // Standard names: the known topology decides.
    let b = slicer::curves_to_branches(iliac_bifurcation([
        "abdominal_aorta",
        "right_common_iliac",
        "left_common_iliac",
    ]))
    .unwrap();
    assert_eq!(b[1].parent.as_deref(), Some("abdominal_aorta"));
    assert_eq!(b[2].parent.as_deref(), Some("abdominal_aorta"));
    assert!(
        (b[2].takeoff_mm - 100.0).abs() < 1e-9,
        "{}",
        b[2].takeoff_mm
    );
    // Other names: a curve whose nearest point is its own start is a sibling, not a parent.
    let b = slicer::curves_to_branches(iliac_bifurcation(["trunk", "a", "b"])).unwrap();
    assert_eq!(b[2].parent.as_deref(), Some("trunk"));
    // The same holds whichever sibling is listed first.
    let mut curves = iliac_bifurcation(["abdominal_aorta", "left_common_iliac", "x"]);
    curves[2].0 = "right_common_iliac".into();
    let b = slicer::curves_to_branches(curves).unwrap();
    assert_eq!(b[2].parent.as_deref(), Some("abdominal_aorta"));
}

#[test]
fn markups_without_or_with_an_unsupported_schema_are_rejected() {
    let curve = [("c", segment([0.0, 0.0, 0.0], [0.0, 0.0, 30.0], 4), 3.0)];
    for (schema, expect) in [
        (None, "no \"@schema\""),
        (
            Some("https://example.org/some-other-format.json"),
            "is not a 3D Slicer markups schema",
        ),
        (
            Some(
                "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v2.0.0.json#",
            ),
            "version 2.0.0",
        ),
        (
            Some(
                "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.1.0.json#",
            ),
            "version 1.1.0",
        ),
    ] {
        let e = slicer::parse_markups(&markups(schema, &curve), "s.mrk.json")
            .expect_err("unsupported schema");
        let msg = e.to_string();
        assert!(
            msg.starts_with("s.mrk.json: ")
                && msg.contains(expect)
                && msg.contains("markups-schema-v1.0.3.json#"),
            "{schema:?}: {msg}"
        );
    }
    for patch in 0..=3 {
        for prefix in [
            "https://raw.githubusercontent.com/slicer/slicer/master",
            "https://raw.githubusercontent.com/Slicer/Slicer/main",
        ] {
            let schema = format!(
                "{prefix}/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.{patch}.json#"
            );
            slicer::parse_markups(&markups(Some(&schema), &curve), "s.mrk.json")
                .unwrap_or_else(|e| panic!("{schema}: {e}"));
        }
    }
}

/// The bounds leave room: generated anatomies of every arch type, bovine or not, and their
/// augmentations (up to 1.3x) stay under half of each bound.
#[test]
fn generated_and_augmented_anatomies_stay_well_inside_the_bounds() {
    use vessel_tree::generator::{self, GeneratorParams};
    use vessel_tree::{ArchType, MAX_COORDINATE_MM, MAX_RADIUS_MM};
    let (mut far, mut widest) = (0.0f64, 0.0f64);
    for arch_type in [ArchType::TypeI, ArchType::TypeII, ArchType::TypeIII] {
        for bovine in [false, true] {
            for seed in 0..6 {
                let params = GeneratorParams {
                    arch_type,
                    bovine,
                    ..GeneratorParams::new("g", 1000 + seed)
                };
                let tree = generator::generate(&params).unwrap();
                let (aug, _) = vessel_tree::augment::augment(&tree, seed, "a").unwrap();
                for t in [&tree, &aug] {
                    for b in t.branches() {
                        for (p, r) in b.points_mm.iter().zip(&b.radii_mm) {
                            far = far.max(p.coords.amax());
                            widest = widest.max(*r);
                        }
                    }
                }
            }
        }
    }
    assert!(far < 0.5 * MAX_COORDINATE_MM, "{far}");
    assert!(widest < 0.5 * MAX_RADIUS_MM, "{widest}");
}

/// Found while checking the bounds: an axis-aligned tube whose radius is a whole number of
/// voxels puts grid values of exactly 0 on the surface; the degenerate triangles there were
/// oriented at random and the mesh was not watertight.
#[test]
fn axis_aligned_tube_at_whole_voxel_radius_is_watertight() {
    for (radius, voxel) in [(10.0, 2.0), (1.5, 0.5), (4.0, 1.0)] {
        let t = tube(
            vec![Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 0.0, 40.0)],
            radius,
        );
        let m = mesh::lumen_mesh(&t, voxel).unwrap();
        let report = m.edge_report();
        assert!(m.is_watertight(), "r {radius} voxel {voxel}: {report:?}");
        let exact = std::f64::consts::PI * radius * radius * 40.0
            + 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
        assert!(
            (m.volume_mm3() / exact - 1.0).abs() < 0.05,
            "{}",
            m.volume_mm3()
        );
    }
}
