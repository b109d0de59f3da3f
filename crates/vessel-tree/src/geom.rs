//! Small geometric kernels shared by validation and the queries. Plain `f64` arithmetic in a
//! fixed order (no `mul_add`), so results are bit-identical across runs.

use nalgebra::{Point3, Vector3};

/// Closest point to `p` on the segment `a + t (b - a)`, `t` in [0, 1].
///
/// `inv_len2` is `1 / |b - a|^2` (segments have non-zero length by validation). Returns `t` and
/// the squared distance.
#[inline]
pub(crate) fn closest_t(p: &Point3<f64>, a: &Point3<f64>, ab: &Vector3<f64>, inv_len2: f64) -> f64 {
    let ap = p - a;
    let t = ap.dot(ab) * inv_len2;
    t.clamp(0.0, 1.0)
}

/// Squared distance from `p` to an axis-aligned box (0 inside). Branch-free (max/min), which
/// matters in the BVH traversal where the comparisons would be unpredictable.
#[inline]
pub(crate) fn dist2_point_aabb(p: &[f64; 3], min: &[f64; 3], max: &[f64; 3]) -> f64 {
    let ex = (min[0] - p[0]).max(p[0] - max[0]).max(0.0);
    let ey = (min[1] - p[1]).max(p[1] - max[1]).max(0.0);
    let ez = (min[2] - p[2]).max(p[2] - max[2]).max(0.0);
    ex * ex + ey * ey + ez * ez
}

/// Distance between two axis-aligned boxes (0 when they overlap).
#[inline]
pub(crate) fn dist_aabb_aabb(
    amin: &[f64; 3],
    amax: &[f64; 3],
    bmin: &[f64; 3],
    bmax: &[f64; 3],
) -> f64 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let e = if amax[k] < bmin[k] {
            bmin[k] - amax[k]
        } else if bmax[k] < amin[k] {
            amin[k] - bmax[k]
        } else {
            0.0
        };
        d2 += e * e;
    }
    d2.sqrt()
}

/// A unit vector perpendicular to the unit vector `t`, chosen deterministically: the world axis
/// least aligned with `t`, made orthogonal by Gram-Schmidt.
pub(crate) fn any_perpendicular(t: &Vector3<f64>) -> Vector3<f64> {
    let ax = t.x.abs();
    let ay = t.y.abs();
    let az = t.z.abs();
    let axis = if ax <= ay && ax <= az {
        Vector3::x()
    } else if ay <= az {
        Vector3::y()
    } else {
        Vector3::z()
    };
    (axis - t * t.dot(&axis)).normalize()
}

/// Rotates `v` by the minimal rotation taking unit vector `from` onto unit vector `to`
/// (parallel transport of a normal between consecutive tangents).
pub(crate) fn transport(v: &Vector3<f64>, from: &Vector3<f64>, to: &Vector3<f64>) -> Vector3<f64> {
    let axis = from.cross(to);
    let sin = axis.norm();
    let cos = from.dot(to);
    if sin < 1e-12 {
        if cos > 0.0 {
            return *v;
        }
        // Reversal: any rotation by pi about an axis perpendicular to `from` will do; use the
        // component of v itself (deterministic).
        let k = any_perpendicular(from);
        return k * (2.0 * k.dot(v)) - v;
    }
    let k = axis / sin;
    // Rodrigues' formula.
    v * cos + k.cross(v) * sin + k * (k.dot(v) * (1.0 - cos))
}

// Polyline arc-length kernels: shared by the augmentation, the statistics and the generator.

/// The segment `j` holding arc length `s` on a polyline with cumulative lengths `cum` (the first
/// whose end reaches `s`, searched from `from`; the last segment beyond the end) and the fraction
/// of the way along it, in [0, 1] (0 on a zero-length segment).
pub(crate) fn segment_at(cum: &[f64], s: f64, from: usize) -> (usize, f64) {
    let mut j = from;
    while j + 2 < cum.len() && cum[j + 1] < s {
        j += 1;
    }
    let ds = cum[j + 1] - cum[j];
    let f = if ds > 0.0 {
        ((s - cum[j]) / ds).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (j, f)
}

/// Cumulative arc length at each point (mm), starting at 0.
pub(crate) fn cumulative(points: &[Point3<f64>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(points.len());
    let mut s = 0.0;
    out.push(0.0);
    for w in points.windows(2) {
        s += (w[1] - w[0]).norm();
        out.push(s);
    }
    out
}

/// Point and unit tangent (towards increasing arc length) at arc length `s` (clamped).
pub(crate) fn point_and_tangent(
    points: &[Point3<f64>],
    cum: &[f64],
    s: f64,
) -> (Point3<f64>, Vector3<f64>) {
    let n = points.len();
    let s = s.clamp(0.0, cum[n - 1]);
    let (j, f) = segment_at(cum, s, 0);
    let seg = points[j + 1] - points[j];
    (points[j] + seg * f, seg.normalize())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_t_clamps_to_the_segment() {
        let a = Point3::new(0.0, 0.0, 0.0);
        let ab = Vector3::new(10.0, 0.0, 0.0);
        let inv = 1.0 / ab.norm_squared();
        assert_eq!(closest_t(&Point3::new(2.5, 3.0, 0.0), &a, &ab, inv), 0.25);
        assert_eq!(closest_t(&Point3::new(-4.0, 1.0, 0.0), &a, &ab, inv), 0.0);
        assert_eq!(closest_t(&Point3::new(14.0, 1.0, 0.0), &a, &ab, inv), 1.0);
    }

    #[test]
    fn box_distances() {
        let (min, max) = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]);
        assert_eq!(dist2_point_aabb(&[0.5, 0.5, 0.5], &min, &max), 0.0);
        assert_eq!(dist2_point_aabb(&[4.0, 0.5, -3.0], &min, &max), 9.0 + 9.0);
        assert_eq!(
            dist_aabb_aabb(&min, &max, &[4.0, 0.0, 0.0], &[5.0, 1.0, 1.0]),
            3.0
        );
        assert_eq!(
            dist_aabb_aabb(&min, &max, &[0.5, 0.5, 0.5], &[5.0, 1.0, 1.0]),
            0.0
        );
    }

    #[test]
    fn transport_is_the_minimal_rotation() {
        let x = Vector3::x();
        let y = Vector3::y();
        // Rotating the tangent x onto y about z carries the normal y onto -x and keeps z.
        assert!((transport(&y, &x, &y) + x).norm() < 1e-12);
        assert!((transport(&Vector3::z(), &x, &y) - Vector3::z()).norm() < 1e-12);
        // Identity for equal tangents; a reversal keeps the normal perpendicular and unit.
        assert_eq!(transport(&y, &x, &x), y);
        let r = transport(&y, &x, &-x);
        assert!((r.norm() - 1.0).abs() < 1e-12 && r.dot(&x).abs() < 1e-12);
    }

    #[test]
    fn any_perpendicular_is_unit_and_perpendicular() {
        for t in [
            Vector3::x(),
            Vector3::new(1.0, 2.0, 3.0).normalize(),
            -Vector3::z(),
        ] {
            let n = any_perpendicular(&t);
            assert!((n.norm() - 1.0).abs() < 1e-12 && n.dot(&t).abs() < 1e-12);
        }
    }
}
