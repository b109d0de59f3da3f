//! Cervical carotid tortuosity: the seeded helix that displaces a carotid and the bisection
//! on its amplitude that hits a side's tortuosity target.

use nalgebra::{Point3, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::GeneratorError;
use super::curve::cumulative;
use super::shape::Shape;
use crate::stats::{self, Side};

/// Largest tortuosity amplitude scale tried by the bisection, mm of ICA displacement.
pub(super) const MAX_AMPLITUDE_MM: f64 = 22.0;

/// Bisection on the tortuosity amplitude of one side. A drawn (not `given`) target below what the
/// base geometry already has (elongated Type II/III arches and bovine routes are more tortuous
/// to begin with) is raised to just above that minimum instead of failing.
pub(super) fn solve_amplitude(
    shape: &Shape,
    side: Side,
    target: f64,
    given: bool,
) -> Result<f64, GeneratorError> {
    let label = match side {
        Side::Right => "right",
        Side::Left => "left",
    };
    if !target.is_finite() || target < 1.0 {
        return Err(GeneratorError::TortuosityNotFinite {
            side: label,
            target,
        });
    }
    let tort = |k: f64| -> f64 {
        let (kr, kl) = match side {
            Side::Right => (k, 0.0),
            Side::Left => (0.0, k),
        };
        stats::side_tortuosity(&shape.build(kr, kl), side).unwrap_or(f64::NAN)
    };
    let min = tort(0.0);
    let max = tort(MAX_AMPLITUDE_MM);
    let target = if given {
        target
    } else {
        target.clamp(min + 0.002, max)
    };
    if !(target >= min && target <= max) {
        return Err(GeneratorError::TortuosityOutOfRange {
            side: label,
            target,
            seed: shape.seed,
            min,
            max,
        });
    }
    let (mut lo, mut hi) = (0.0, MAX_AMPLITUDE_MM);
    // 40 halvings: 22 mm / 2^40 ~ 2e-11 mm, far below the 1 um rounding of the output.
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if tort(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// Seeded shape of the helix that makes one cervical carotid tortuous.
#[derive(Debug, Clone, Copy)]
pub(super) struct Coil {
    /// Wavelength, mm.
    pub(super) wavelength_mm: f64,
    /// Ratio of the second to the first displacement axis (0 = planar S-curves, 1 = circular coils).
    pub(super) ellipticity: f64,
    /// Phase at the proximal end, rad.
    pub(super) phase: f64,
    /// Azimuth of the first displacement axis about z, rad.
    pub(super) azimuth: f64,
}

impl Coil {
    pub(super) fn draw(rng: &mut ChaCha8Rng, wavelength: (f64, f64)) -> Coil {
        Coil {
            wavelength_mm: rng.random_range(wavelength.0..wavelength.1),
            ellipticity: rng.random_range(0.3..1.0),
            phase: rng.random_range(0.0..std::f64::consts::TAU),
            azimuth: rng.random_range(0.0..std::f64::consts::TAU),
        }
    }
}

/// Displaces a curve by a windowed elliptical helix of peak amplitude `amplitude_mm`.
pub(super) fn coil(curve: &[Point3<f64>], amplitude_mm: f64, c: Coil) -> Vec<Point3<f64>> {
    if amplitude_mm <= 0.0 {
        return curve.to_vec();
    }
    let cum = cumulative(curve);
    let length = cum[cum.len() - 1];
    let reference = Vector3::new(c.azimuth.cos(), c.azimuth.sin(), 0.0);
    let n = curve.len();
    (0..n)
        .map(|i| {
            let prev = curve[i.saturating_sub(1)];
            let next = curve[(i + 1).min(n - 1)];
            let t = (next - prev).normalize();
            let e1 = (reference - t * reference.dot(&t)).normalize();
            let e2 = t.cross(&e1);
            let s = cum[i];
            let w = (std::f64::consts::PI * s / length).sin().powi(2);
            let theta = std::f64::consts::TAU * s / c.wavelength_mm + c.phase;
            curve[i] + (e1 * theta.cos() + e2 * (c.ellipticity * theta.sin())) * (amplitude_mm * w)
        })
        .collect()
}
