//! Every anatomy shipped in `assets/vessels/` loads, is in canonical layout (writing it back
//! gives the same bytes), has the task regions, and answers the local search like the global one.

use std::path::PathBuf;

use nalgebra::Vector3;
use vessel_tree::VesselTree;
use vessel_tree::model::regions;

fn shipped() -> Vec<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/vessels"));
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.retain(|p| p.extension().is_some_and(|e| e == "json"));
    files.sort();
    files
}

#[test]
fn shipped_anatomies_load_canonically_with_task_regions() {
    for path in shipped() {
        let text = std::fs::read_to_string(&path).unwrap();
        let tree = VesselTree::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            tree.to_json_string(),
            text,
            "{} is not in canonical layout",
            path.display()
        );
        for name in [
            regions::INSERTION,
            regions::DESCENDING_AORTA,
            regions::RCCA,
            regions::LCCA,
            regions::RICA,
            regions::LICA,
        ] {
            assert!(
                tree.region(name).is_some(),
                "{}: no region {name}",
                path.display()
            );
        }
    }
}

#[test]
fn shipped_anatomies_local_search_equals_global() {
    for path in shipped() {
        let tree = VesselTree::load(&path).unwrap();
        for b in 0..tree.branches().len() {
            let len = tree.length_mm(b);
            for k in 0..20 {
                let s = len * (k as f64 + 0.5) / 20.0;
                let f = tree.frame_at(b, s);
                let (_, r) = tree.point_at(b, s);
                for (u, v) in [(0.0, 0.0), (0.7, 0.2), (-0.4, -0.9), (1.1, 0.0)] {
                    let p = f.point + f.normal * (u * r) + f.binormal * (v * r);
                    let hint = tree
                        .best_containing(&(p + Vector3::new(0.4, 0.0, -0.4)))
                        .segment;
                    assert_eq!(
                        tree.best_containing_near(&p, hint),
                        tree.best_containing(&p)
                    );
                }
                // A centerline point is inside the lumen.
                assert!(
                    tree.inside_lumen(&f.point),
                    "{}: branch {b} at {s} mm",
                    path.display()
                );
            }
        }
    }
}
