//! A tiny 3-vector of `f64` with explicit, FMA-free arithmetic.
//!
//! The solver's determinism contract forbids fused multiply-add (its rounding differs from
//! `a * b + c`), so every operation here is spelled out with plain `*` and `+`; nothing calls
//! `mul_add`. Keeping the type local also keeps the hot loop free of generic indirection.

use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// A 3-D vector or point in millimetres (patient LPS frame when it is a position).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct V3 {
    /// x (patient left), mm.
    pub x: f64,
    /// y (posterior), mm.
    pub y: f64,
    /// z (superior), mm.
    pub z: f64,
}

impl V3 {
    /// The zero vector.
    pub const ZERO: V3 = V3 {
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };

    /// Builds a vector from its components.
    pub const fn new(x: f64, y: f64, z: f64) -> V3 {
        V3 { x, y, z }
    }

    /// Dot product.
    #[inline]
    pub fn dot(self, o: V3) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// Cross product.
    #[inline]
    pub fn cross(self, o: V3) -> V3 {
        V3::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }

    /// Squared Euclidean norm.
    #[inline]
    pub fn norm2(self) -> f64 {
        self.dot(self)
    }

    /// Euclidean norm.
    #[inline]
    pub fn norm(self) -> f64 {
        self.norm2().sqrt()
    }

    /// Unit vector in the same direction, or `fallback` when the norm is (near) zero.
    #[inline]
    pub fn normalized_or(self, fallback: V3) -> V3 {
        let n = self.norm();
        if n > 1e-300 && n.is_finite() {
            self * (1.0 / n)
        } else {
            fallback
        }
    }

    /// Component `k` (0, 1, 2).
    #[inline]
    pub fn get(self, k: usize) -> f64 {
        match k {
            0 => self.x,
            1 => self.y,
            _ => self.z,
        }
    }

    /// True when all components are finite.
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }

    /// Linear interpolation `self + (o - self) * t`.
    #[inline]
    pub fn lerp(self, o: V3, t: f64) -> V3 {
        self + (o - self) * t
    }

    /// A unit vector perpendicular to `self` (which must be a unit vector), chosen
    /// deterministically from the coordinate axis least aligned with it.
    pub fn any_perpendicular(self) -> V3 {
        let a = if self.x.abs() <= self.y.abs() && self.x.abs() <= self.z.abs() {
            V3::new(1.0, 0.0, 0.0)
        } else if self.y.abs() <= self.z.abs() {
            V3::new(0.0, 1.0, 0.0)
        } else {
            V3::new(0.0, 0.0, 1.0)
        };
        (a - self * self.dot(a)).normalized_or(V3::new(1.0, 0.0, 0.0))
    }
}

impl Add for V3 {
    type Output = V3;
    #[inline]
    fn add(self, o: V3) -> V3 {
        V3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl Sub for V3 {
    type Output = V3;
    #[inline]
    fn sub(self, o: V3) -> V3 {
        V3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl Mul<f64> for V3 {
    type Output = V3;
    #[inline]
    fn mul(self, s: f64) -> V3 {
        V3::new(self.x * s, self.y * s, self.z * s)
    }
}

impl Neg for V3 {
    type Output = V3;
    #[inline]
    fn neg(self) -> V3 {
        V3::new(-self.x, -self.y, -self.z)
    }
}

impl AddAssign for V3 {
    #[inline]
    fn add_assign(&mut self, o: V3) {
        *self = *self + o;
    }
}

impl SubAssign for V3 {
    #[inline]
    fn sub_assign(&mut self, o: V3) {
        *self = *self - o;
    }
}

/// Rotates `v` about the unit axis `axis` by `angle` radians (Rodrigues' formula).
pub fn rotate_about(v: V3, axis: V3, angle: f64) -> V3 {
    let (s, c) = angle.sin_cos();
    v * c + axis.cross(v) * s + axis * (axis.dot(v) * (1.0 - c))
}

/// Parallel-transports `v` from the unit tangent `t0` to the unit tangent `t1`: the minimal
/// rotation taking `t0` onto `t1`, applied to `v`. This is the discrete Bishop (twist-free)
/// frame update used for rigid torque transmission. Written without trigonometry:
/// `R v = c v + b x v + b (b . v) / (1 + c)` with `b = t0 x t1`, `c = t0 . t1`.
pub fn parallel_transport(v: V3, t0: V3, t1: V3) -> V3 {
    let b = t0.cross(t1);
    let c = t0.dot(t1);
    if c <= -1.0 + 1e-12 {
        // Antiparallel tangents: rotate by pi about an axis perpendicular to t0.
        let ax = t0.any_perpendicular();
        return rotate_about(v, ax, std::f64::consts::PI);
    }
    v * c + b.cross(v) + b * (b.dot(v) / (1.0 + c))
}
