//! Deterministic sampling of task regions.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

use crate::error::QueryError;
use crate::model::VesselTree;
use crate::path::TreeLocation;

impl VesselTree {
    /// `n` locations drawn uniformly in arc length from the region's interval, in draw order.
    ///
    /// Deterministic: the stream is ChaCha8 seeded with `seed_from_u64(seed)`, each location
    /// takes one `u64`, whose top 53 bits give `u` in [0, 1) and the arc length
    /// `start + u (end - start)`. The same tree, name, `n` and seed give the same bits on every
    /// platform, and the first `m` of `n` samples equal the `m` samples of the same seed.
    pub fn sample_region(
        &self,
        name: &str,
        n: usize,
        seed: u64,
    ) -> Result<Vec<TreeLocation>, QueryError> {
        let region = self
            .region(name)
            .ok_or_else(|| QueryError::UnknownRegion(name.to_owned()))?;
        let branch = self
            .branch_id(&region.branch)
            .expect("validated: region branches exist");
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let span = region.end_mm - region.start_mm;
        Ok((0..n)
            .map(|_| {
                let u = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
                TreeLocation {
                    branch,
                    arclength_mm: (region.start_mm + u * span).min(region.end_mm),
                }
            })
            .collect())
    }
}
