//! The study's observation, built from tracked 2-D points only.
//!
//! The same [`ObservationBuilder`] runs in simulation (`nav_env::NavEnv` feeds it the
//! simulator's projected tracking points) and in the robot loop ([`crate::Controller`], which
//! `hmmarl run` and `hmmarl rehearse` drive, feeds it the tracker's points mapped through the
//! calibration, by way of [`crate::Perception`]), so an agent sees the same numbers for the same
//! image; nav-env's `tests/controller.rs` holds the two to the same bits on whole episodes. It
//! never reads simulator internals. It lives in `control` because `nav-env` depends on `control`,
//! not the other way round, and both build on it.
//!
//! Layout (18 `f32`, all in `[-1, 1]`):
//!
//! | index | content |
//! |---|---|
//! | 0..6 | tracked points now: tip u, v; 2 mm u, v; 4 mm u, v |
//! | 6..12 | the same three points at the previous step |
//! | 12..14 | (intermediate) target u, v |
//! | 14..18 | previous action: wire translation, wire rotation, catheter translation, catheter rotation |
//!
//! Image coordinates are normalised with the anatomy's projected centerline bounding box, each
//! side pushed out by 10 % of the box's extent (stEVE widens its box the same way so that a wire
//! off the centerline stays inside), then clamped to `[-1, 1]`.

use serde::{Deserialize, Serialize};

/// Length of an observation.
pub const OBSERVATION_LEN: usize = 18;

/// Fraction of the extent added on each side of the projected bounding box.
pub const BOUNDS_MARGIN: f64 = 0.1;

/// The projected anatomy spans no positive finite box along one image axis.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "image bounds extent along axis {axis} is {extent}: the projected anatomy must span a positive finite box in both axes"
)]
pub struct BoundsError {
    /// 0 for u, 1 for v.
    pub axis: usize,
    /// The extent found.
    pub extent: f64,
}

/// The normalisation box in image coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageBounds {
    /// Lower corner (u, v).
    pub low: [f64; 2],
    /// Upper corner (u, v).
    pub high: [f64; 2],
}

impl ImageBounds {
    /// The bounding box of `points` (projected centerline points), widened by `margin` times
    /// the extent on each side.
    pub fn from_points(
        points: impl IntoIterator<Item = [f64; 2]>,
        margin: f64,
    ) -> Result<Self, BoundsError> {
        let mut low = [f64::INFINITY; 2];
        let mut high = [f64::NEG_INFINITY; 2];
        for p in points {
            for k in 0..2 {
                low[k] = low[k].min(p[k]);
                high[k] = high[k].max(p[k]);
            }
        }
        for k in 0..2 {
            let extent = high[k] - low[k];
            if !(extent.is_finite() && extent > 0.0) {
                return Err(BoundsError { axis: k, extent });
            }
            low[k] -= margin * extent;
            high[k] += margin * extent;
        }
        Ok(Self { low, high })
    }

    /// Maps an image point to `[-1, 1]^2` (clamped).
    pub fn normalise(&self, p: [f64; 2]) -> [f32; 2] {
        [0, 1].map(|k| {
            let x = 2.0 * (p[k] - self.low[k]) / (self.high[k] - self.low[k]) - 1.0;
            x.clamp(-1.0, 1.0) as f32
        })
    }
}

/// Builds observations step by step; remembers the previous tracked points and action.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationBuilder {
    bounds: ImageBounds,
    previous: Option<[[f64; 2]; 3]>,
    previous_action: [f32; 4],
}

impl ObservationBuilder {
    /// A builder normalising with `bounds`.
    pub fn new(bounds: ImageBounds) -> Self {
        Self {
            bounds,
            previous: None,
            previous_action: [0.0; 4],
        }
    }

    /// The normalisation box.
    pub fn bounds(&self) -> &ImageBounds {
        &self.bounds
    }

    /// Forgets the history (start of an episode): the first observation repeats the current
    /// points as "previous" and has a zero previous action.
    pub fn reset(&mut self) {
        self.previous = None;
        self.previous_action = [0.0; 4];
    }

    /// Writes the observation for the tracked points `[tip, 2 mm, 4 mm]` (image coordinates)
    /// and the target's image position, then remembers the points as the new "previous".
    pub fn observe(
        &mut self,
        tracked: &[[f64; 2]; 3],
        target: [f64; 2],
        out: &mut [f32; OBSERVATION_LEN],
    ) {
        let previous = self.previous.unwrap_or(*tracked);
        build(
            &self.bounds,
            tracked,
            &previous,
            target,
            &self.previous_action,
            out,
        );
        self.previous = Some(*tracked);
    }

    /// Records the action sent after the last observation (clamped to `[-1, 1]`; a non-finite
    /// component is stored as 0).
    pub fn record_action(&mut self, action: &[f32; 4]) {
        self.previous_action = action.map(|a| {
            if a.is_finite() {
                a.clamp(-1.0, 1.0)
            } else {
                0.0
            }
        });
    }
}

/// The stateless core: one observation from explicit current and previous points.
pub fn build(
    bounds: &ImageBounds,
    now: &[[f64; 2]; 3],
    previous: &[[f64; 2]; 3],
    target: [f64; 2],
    previous_action: &[f32; 4],
    out: &mut [f32; OBSERVATION_LEN],
) {
    for (i, p) in now.iter().chain(previous).enumerate() {
        let q = bounds.normalise(*p);
        out[2 * i] = q[0];
        out[2 * i + 1] = q[1];
    }
    let t = bounds.normalise(target);
    out[12] = t[0];
    out[13] = t[1];
    out[14..18].copy_from_slice(previous_action);
}
