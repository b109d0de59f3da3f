//! Aortic arch geometry: the arch half-ellipse, the brachiocephalic trunk's take-off and the
//! bovine LCCA's course from the trunk.

use nalgebra::{Point3, Vector3};

use super::curve::point_and_tangent;

/// Largest distance of a bovine LCCA's take-off from the BCT's origin (where the BCT leaves the
/// arch lumen), mm: "within 1 cm" (Radiopaedia, "bovine arch"; Layton et al., AJNR 27:1541, 2006).
pub const BOVINE_LCCA_MAX_MM: f64 = 10.0;

/// Range of the angle between the BCT's course and a bovine LCCA's first direction, degrees.
pub(super) const BOVINE_LCCA_ANGLE_DEG: (f64, f64) = (40.0, 60.0);

/// Arc length at which a branch's centerline leaves the lumen of radius `parent_radius` around
/// its first point (linearly interpolated; the branch's length if it never does).
pub(super) fn lumen_exit_arc(points: &[Point3<f64>], cum: &[f64], parent_radius: f64) -> f64 {
    let start = points[0];
    for i in 1..points.len() {
        let (d0, d1) = ((points[i - 1] - start).norm(), (points[i] - start).norm());
        if d1 >= parent_radius {
            let f = if d1 > d0 {
                ((parent_radius - d0) / (d1 - d0)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            return cum[i - 1] + (cum[i] - cum[i - 1]) * f;
        }
    }
    cum[cum.len() - 1]
}

/// First direction of a bovine LCCA: the BCT's tangent `t` turned by `angle` towards the
/// patient's left and up, so the LCCA climbs away from the arch (below it, for a Type III
/// arch's low trunk) before crossing to the left side of the neck.
pub(super) fn bovine_lcca_direction(t: Vector3<f64>, angle: f64) -> Vector3<f64> {
    let left_up = Vector3::new(1.0, 0.0, 1.0).normalize();
    let across = (left_up - t * left_up.dot(&t)).normalize();
    (t * angle.cos() + across * angle.sin()).normalize()
}

/// Outward unit normal of the arch at a point with tangent `t`: away from the arch centre,
/// perpendicular to the tangent.
pub(super) fn outward_normal(p: Point3<f64>, t: Vector3<f64>, center: Point3<f64>) -> Vector3<f64> {
    let d = p - center;
    (d - t * d.dot(&t)).normalize()
}

/// Initial direction of the BCT at arc length `s` of the arch: outward, leaning to the right
/// (against the flow), so its take-off angle is obtuse.
pub(super) fn bct_direction(
    arch: &[Point3<f64>],
    cum: &[f64],
    center: Point3<f64>,
    s: f64,
) -> Vector3<f64> {
    let (p, t) = point_and_tangent(arch, cum, s);
    let n = outward_normal(p, t, center);
    (n - t * 0.3 + Vector3::new(-0.2, 0.0, 0.0)).normalize()
}

pub(super) fn bct_ctrl(
    arch: &[Point3<f64>],
    cum: &[f64],
    center: Point3<f64>,
    s: f64,
    end: Point3<f64>,
) -> Vec<Point3<f64>> {
    let (p, _) = point_and_tangent(arch, cum, s);
    let dir = bct_direction(arch, cum, center, s);
    // Leave the arch along `dir` for about one arch radius, then turn gradually (along the
    // bisector of the initial and final directions) so the bend radius stays well above the
    // BCT's own radius even when a Type II/III take-off points sideways.
    let p1 = p + dir * 14.0;
    let to_end = end - p1;
    let bisector = (dir + to_end.normalize()).normalize();
    let p2 = p1 + bisector * (0.45 * to_end.norm());
    vec![p, p1, p2, end]
}

/// Dense samples of the arch half-ellipse from the ascending top (phi = -90 deg) over the apex to
/// the descending top (+90 deg).
pub(super) fn arch_curve(
    center: Point3<f64>,
    u: Vector3<f64>,
    half_span: f64,
    height: f64,
) -> Vec<Point3<f64>> {
    (0..=360)
        .map(|i| {
            let phi = (-90.0 + 0.5 * i as f64).to_radians();
            center + u * (half_span * phi.sin()) + Vector3::z() * (height * phi.cos())
        })
        .collect()
}
