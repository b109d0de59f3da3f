//! Polyline and spline primitives: centripetal Catmull-Rom sampling, uniform resampling, arc
//! length, interpolation and the 1 um rounding of the written files. The arc-length kernels
//! (`cumulative`, `segment_at`, `point_and_tangent`) live in the core (`crate::geom`), which the
//! augmentation and the statistics share without the tools.

use nalgebra::Point3;

pub(crate) use crate::geom::{cumulative, point_and_tangent, segment_at};

/// A dense curve plus where its control points are (`spp` samples per segment, control point
/// `i` at index `(i - offset) * spp`).
pub(super) struct Indexed {
    pub(super) points: Vec<Point3<f64>>,
    pub(super) spp: usize,
    pub(super) offset: usize,
}

pub(super) fn catmull_rom_indexed(ctrl: &[Point3<f64>]) -> Indexed {
    Indexed {
        points: catmull_rom(ctrl),
        spp: SAMPLES_PER_SEGMENT,
        offset: 0,
    }
}

/// Splits a dense curve at control point `ctrl_index`; the point is in both halves.
pub(super) fn split_at_ctrl(
    dense: &Indexed,
    ctrl_index: usize,
) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
    let at = (ctrl_index - dense.offset) * dense.spp;
    (dense.points[..=at].to_vec(), dense.points[at..].to_vec())
}

pub(super) const SAMPLES_PER_SEGMENT: usize = 32;

/// Centripetal Catmull-Rom spline through `ctrl` (Barry-Goldman evaluation), with mirrored
/// end points, sampled `SAMPLES_PER_SEGMENT` times per segment. Passes exactly through every
/// control point; centripetal parametrisation never forms cusps or self-intersections inside a
/// segment.
pub(super) fn catmull_rom(ctrl: &[Point3<f64>]) -> Vec<Point3<f64>> {
    let n = ctrl.len();
    if n < 2 {
        return ctrl.to_vec();
    }
    let get = |i: isize| -> Point3<f64> {
        if i < 0 {
            ctrl[0] + (ctrl[0] - ctrl[1])
        } else if i as usize >= n {
            ctrl[n - 1] + (ctrl[n - 1] - ctrl[n - 2])
        } else {
            ctrl[i as usize]
        }
    };
    let mut out = Vec::with_capacity((n - 1) * SAMPLES_PER_SEGMENT + 1);
    for seg in 0..n - 1 {
        let i = seg as isize;
        let (p0, p1, p2, p3) = (get(i - 1), get(i), get(i + 1), get(i + 2));
        let knot = |a: &Point3<f64>, b: &Point3<f64>| (b - a).norm().sqrt().max(1e-9);
        let t0 = 0.0;
        let t1 = t0 + knot(&p0, &p1);
        let t2 = t1 + knot(&p1, &p2);
        let t3 = t2 + knot(&p2, &p3);
        for k in 0..SAMPLES_PER_SEGMENT {
            let t = t1 + (t2 - t1) * (k as f64 / SAMPLES_PER_SEGMENT as f64);
            let a1 = p0.coords * ((t1 - t) / (t1 - t0)) + p1.coords * ((t - t0) / (t1 - t0));
            let a2 = p1.coords * ((t2 - t) / (t2 - t1)) + p2.coords * ((t - t1) / (t2 - t1));
            let a3 = p2.coords * ((t3 - t) / (t3 - t2)) + p3.coords * ((t - t2) / (t3 - t2));
            let b1 = a1 * ((t2 - t) / (t2 - t0)) + a2 * ((t - t0) / (t2 - t0));
            let b2 = a2 * ((t3 - t) / (t3 - t1)) + a3 * ((t - t1) / (t3 - t1));
            let c = b1 * ((t2 - t) / (t2 - t1)) + b2 * ((t - t1) / (t2 - t1));
            out.push(Point3::from(c));
        }
    }
    out.push(ctrl[n - 1]);
    out
}

/// Resamples a dense polyline at uniform arc-length spacing of at most `spacing_mm`, keeping both
/// end points.
pub(crate) fn resample(dense: &[Point3<f64>], spacing_mm: f64) -> Vec<Point3<f64>> {
    let cum = cumulative(dense);
    let length = cum[cum.len() - 1];
    let segments = ((length / spacing_mm).ceil() as usize).max(1);
    let mut out = Vec::with_capacity(segments + 1);
    let mut j = 0;
    for i in 0..=segments {
        let s = length * (i as f64 / segments as f64);
        let (k, f) = segment_at(&cum, s, j);
        j = k;
        out.push(dense[j] + (dense[j + 1] - dense[j]) * f);
    }
    out[0] = dense[0];
    out[segments] = dense[dense.len() - 1];
    out
}

/// Length of a polyline, mm.
pub(crate) fn polyline_length(points: &[Point3<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Arc length of the polyline point nearest to `p` (vertex or segment interior).
pub(super) fn nearest_arc(points: &[Point3<f64>], p: &Point3<f64>) -> f64 {
    let cum = cumulative(points);
    let mut best = (f64::INFINITY, 0.0);
    for (j, w) in points.windows(2).enumerate() {
        let ab = w[1] - w[0];
        let t = ((p - w[0]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        let d = (w[0] + ab * t - p).norm();
        if d < best.0 {
            best = (d, cum[j] + t * ab.norm());
        }
    }
    best.1
}

pub(super) fn lerp(a: f64, b: f64, f: f64) -> f64 {
    a + (b - a) * f.clamp(0.0, 1.0)
}

/// Rounds to 1 um; `+ 0.0` turns `-0.0` into `0.0` so files never show `-0.0`.
pub(crate) fn round_um(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0 + 0.0
}
