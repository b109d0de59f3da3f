//! Lumen meshing (watertightness, volume) and plotting.

use nalgebra::Point3;
use vessel_tree::Branch;
use vessel_tree::generator::{self, GeneratorParams};
use vessel_tree::mesh::{self, MeshError};
use vessel_tree::plot::{self, Plane, PlotOptions};

fn tube(r: f64, length: f64) -> Vec<Branch> {
    let n = (length as usize) + 1;
    vec![Branch {
        name: "tube".into(),
        parent: None,
        takeoff_mm: 0.0,
        points_mm: (0..n)
            .map(|i| Point3::new(0.3, -0.2, i as f64 * length / (n - 1) as f64))
            .collect(),
        radii_mm: vec![r; n],
    }]
}

#[test]
fn straight_tube_is_watertight_with_the_analytic_volume() {
    let (r, l) = (3.0, 30.0);
    let m = mesh::lumen_mesh(&tube(r, l), 0.4).unwrap();
    let report = m.edge_report();
    assert_eq!(
        (report.boundary, report.non_manifold, report.misoriented),
        (0, 0, 0),
        "{report:?}"
    );
    assert!(m.is_watertight());
    // Cylinder plus two hemispherical caps.
    let exact = std::f64::consts::PI * r * r * l + 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let v = m.volume_mm3();
    assert!(
        (v / exact - 1.0).abs() < 0.03,
        "volume {v:.1} vs {exact:.1}"
    );
}

#[test]
fn whole_tree_mesh_is_watertight_at_coarse_resolution() {
    let tree = generator::generate(&GeneratorParams::new("m", 1)).unwrap();
    let m = mesh::lumen_mesh(tree.branches(), 2.5).unwrap();
    let report = m.edge_report();
    assert_eq!(
        (report.boundary, report.non_manifold, report.misoriented),
        (0, 0, 0),
        "{report:?}"
    );
    assert!(m.volume_mm3() > 1.0e5);
    let mut stl = Vec::new();
    m.write_stl(&mut stl).unwrap();
    assert_eq!(stl.len(), 84 + 50 * m.triangles.len());
    let mut obj = Vec::new();
    m.write_obj(&mut obj).unwrap();
    let text = String::from_utf8(obj).unwrap();
    assert_eq!(
        text.lines().filter(|l| l.starts_with("f ")).count(),
        m.triangles.len()
    );
    assert!(matches!(
        mesh::lumen_mesh(tree.branches(), 0.0),
        Err(MeshError::VoxelSize(_))
    ));
    assert!(matches!(
        mesh::lumen_mesh(tree.branches(), 0.01),
        Err(MeshError::TooManyVoxels { .. })
    ));
}

#[test]
fn plot_draws_the_lumen_and_is_deterministic() {
    let tree = generator::generate(&GeneratorParams::new("p", 2)).unwrap();
    let opts = PlotOptions::default();
    let img = plot::render(&tree, &opts).unwrap();
    assert_eq!(img, plot::render(&tree, &opts).unwrap());
    // The aortic arch apex must be drawn (not background) in the frontal view.
    let background = img.get(img.width - 1, img.height - 1);
    let drawn = img.rgb.chunks(3).filter(|c| *c != background).count();
    assert!(drawn > 20_000, "{drawn} drawn pixels");
    // Tall image (femoral to skull base), narrower than high in frontal view.
    assert!(img.height > img.width);
    for plane in [Plane::Sagittal, Plane::Axial] {
        let other = plot::render(&tree, &PlotOptions { plane, ..opts }).unwrap();
        assert_ne!(other, img);
    }
    let mut png_bytes = Vec::new();
    img.write_png(&mut png_bytes).unwrap();
    assert_eq!(&png_bytes[1..4], b"PNG");
    assert!(
        plot::render(
            &tree,
            &PlotOptions {
                pixels_per_mm: -1.0,
                ..opts
            }
        )
        .is_err()
    );
    assert_eq!(Plane::parse("Sagittal"), Some(Plane::Sagittal));
    assert_eq!(Plane::parse("oblique"), None);
}
