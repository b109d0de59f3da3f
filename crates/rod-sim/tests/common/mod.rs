//! Shared test anatomies (analytic tube networks).
#![allow(dead_code)]

use rod_sim::{BranchSpec, TubeNetwork, V3};

fn branch(name: &str, parent: Option<&str>, points: Vec<V3>, radii: Vec<f64>) -> BranchSpec {
    BranchSpec {
        name: name.into(),
        parent: parent.map(Into::into),
        points,
        radii,
    }
}

fn line(a: V3, b: V3, step: f64) -> Vec<V3> {
    let n = ((b - a).norm() / step).ceil().max(1.0) as usize;
    (0..=n).map(|i| a.lerp(b, i as f64 / n as f64)).collect()
}

/// A Y bifurcation: a 150 mm parent along +z (radius 5) and two 100 mm children at +-35 deg in
/// the x-z plane (radius 3.5).
pub fn y_bifurcation() -> TubeNetwork {
    let top = V3::new(0.0, 0.0, 150.0);
    let parent = line(V3::ZERO, top, 2.0);
    let a = 35f64.to_radians();
    let left = line(top, top + V3::new(a.sin(), 0.0, a.cos()) * 100.0, 1.5);
    let right = line(top, top + V3::new(-a.sin(), 0.0, a.cos()) * 100.0, 1.5);
    let (np, nl, nr) = (parent.len(), left.len(), right.len());
    TubeNetwork::new(
        vec![
            branch("parent", None, parent, vec![5.0; np]),
            branch("left", Some("parent"), left, vec![3.5; nl]),
            branch("right", Some("parent"), right, vec![3.5; nr]),
        ],
        V3::new(0.0, 0.0, 2.0),
        V3::new(0.0, 0.0, 1.0),
    )
    .unwrap()
}

/// A simplified aortic arch: descending aorta along +z (radius 6 -> 11), a semicircular arch of
/// centerline radius 35 mm turning towards -x (radius 12 -> 13), a BCT and an LCCA rising from the
/// arch roof (+z), and an ascending aorta going down from the arch end.
pub fn synthetic_arch() -> TubeNetwork {
    let desc = line(V3::ZERO, V3::new(0.0, 0.0, 300.0), 2.0);
    let nd = desc.len();
    let desc_r: Vec<f64> = (0..nd)
        .map(|i| 6.0 + 5.0 * i as f64 / (nd - 1) as f64)
        .collect();
    let c = V3::new(-35.0, 0.0, 300.0);
    let arch: Vec<V3> = (0..=90)
        .map(|i| {
            let phi = std::f64::consts::PI * i as f64 / 90.0;
            c + V3::new(35.0 * phi.cos(), 0.0, 35.0 * phi.sin())
        })
        .collect();
    let na = arch.len();
    let arch_r = vec![12.0; na];
    let at = |deg: f64| {
        let phi = deg.to_radians();
        c + V3::new(35.0 * phi.cos(), 0.0, 35.0 * phi.sin())
    };
    // Take-offs at the roof (outer wall), rising vertically.
    let bct0 = at(125.0) + V3::new(0.0, 0.0, 8.0);
    let bct = line(bct0, bct0 + V3::new(-0.15, 0.0, 1.0) * 100.0, 1.0);
    let lcca0 = at(80.0) + V3::new(0.0, 0.0, 9.0);
    let lcca = line(lcca0, lcca0 + V3::new(0.2, 0.0, 1.0) * 100.0, 1.0);
    let asc = line(at(180.0), at(180.0) + V3::new(0.0, 0.0, -60.0), 2.0);
    let (nb, nl, ns) = (bct.len(), lcca.len(), asc.len());
    TubeNetwork::new(
        vec![
            branch("descending", None, desc, desc_r),
            branch("arch", Some("descending"), arch, arch_r),
            branch("bct", Some("arch"), bct, vec![5.0; nb]),
            branch("lcca", Some("arch"), lcca, vec![4.0; nl]),
            branch("ascending", Some("arch"), asc, vec![13.0; ns]),
        ],
        V3::new(0.0, 0.0, 2.0),
        V3::new(0.0, 0.0, 1.0),
    )
    .unwrap()
}

/// A vessel that ends blind beside another: a trunk along +z (radius 3, 100 mm), a straight
/// continuation `blind` of radius 2 ending closed at z = 130, and `beside` (radius 2), which
/// leaves the same junction, runs 6 mm to the side of `blind` (2 mm of tissue between the walls)
/// and crosses the line of `blind` 8 mm beyond its closed end (2.7 mm of tissue between the
/// blind end's ball and its wall along that line). Wire pushed into the blind end
/// must stay in `blind`.
pub fn blind_end_beside_a_vessel() -> TubeNetwork {
    let top = V3::new(0.0, 0.0, 100.0);
    let trunk = line(V3::ZERO, top, 2.0);
    let blind = line(top, V3::new(0.0, 0.0, 130.0), 2.0);
    let mut beside = line(top, V3::new(6.0, 0.0, 108.0), 2.0);
    for (a, b) in [
        (V3::new(6.0, 0.0, 108.0), V3::new(6.0, 0.0, 130.0)),
        (V3::new(6.0, 0.0, 130.0), V3::new(0.0, 0.0, 138.0)),
        (V3::new(0.0, 0.0, 138.0), V3::new(-6.0, 0.0, 146.0)),
    ] {
        beside.extend(line(a, b, 2.0).into_iter().skip(1));
    }
    let (nt, nb, ns) = (trunk.len(), blind.len(), beside.len());
    TubeNetwork::new(
        vec![
            branch("trunk", None, trunk, vec![3.0; nt]),
            branch("blind", Some("trunk"), blind, vec![2.0; nb]),
            branch("beside", Some("trunk"), beside, vec![2.0; ns]),
        ],
        V3::new(0.0, 0.0, 2.0),
        V3::new(0.0, 0.0, 1.0),
    )
    .unwrap()
}
