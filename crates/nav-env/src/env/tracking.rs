//! The simulated tracker (projection, noise, latency, dropped frames) and the C-arm as the
//! perception's projection.

use std::collections::VecDeque;

use nalgebra::Point3;
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;
use rod_sim::{CArm, V3};

use super::world::v3;

/// The simulated tracker: projection, noise, latency, dropped frames.
#[derive(Debug, Clone)]
pub(super) struct Tracker {
    pub(super) carm: CArm,
    pub(super) noise_mm: f64,
    pub(super) latency: usize,
    pub(super) drop_probability: f64,
    pub(super) buffer: VecDeque<[[f64; 2]; 3]>,
    pub(super) last: Option<[[f64; 2]; 3]>,
    pub(super) rng: ChaCha8Rng,
}

impl Tracker {
    pub(super) fn observe(&mut self, points: &[V3; 3]) -> [[f64; 2]; 3] {
        // Image coordinates travel as f32 (as in the tracker's `TrackedTip`), so simulation and
        // robot loop feed the observation builder the same numbers.
        let mut frame = points.map(|p| self.carm.project(p).map(|x| f64::from(x as f32)));
        if self.noise_mm > 0.0 {
            for p in &mut frame {
                p[0] = f64::from((p[0] + self.noise_mm * normal(&mut self.rng)) as f32);
                p[1] = f64::from((p[1] + self.noise_mm * normal(&mut self.rng)) as f32);
            }
        }
        self.buffer.push_back(frame);
        while self.buffer.len() > self.latency + 1 {
            self.buffer.pop_front();
        }
        let delayed = self.buffer[0];
        let dropped =
            self.drop_probability > 0.0 && self.rng.random::<f64>() < self.drop_probability;
        let out = match (dropped, self.last) {
            (true, Some(last)) => last,
            _ => delayed,
        };
        self.last = Some(out);
        out
    }
}

/// The C-arm as the perception's projection (a named type: the episode stores it, and a
/// robot-loop controller built on an episode's perception carries it).
#[derive(Debug, Clone, Copy)]
pub struct CArmProjection(pub CArm);

impl tsm::Projection for CArmProjection {
    fn project(&self, point: &Point3<f64>) -> [f64; 2] {
        self.0.project(v3(point))
    }
}

/// Standard normal sample (rand_distr's ziggurat), drawn only with `tracking_noise_mm > 0`.
fn normal(rng: &mut impl Rng) -> f64 {
    rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng)
}
