//! Statistics of the study's tables: mean +- sample standard deviation, the Wilson score interval
//! for a success rate, and the two-tailed paired Student t-test (Student's t from `statrs`).

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::NavError;

/// Mean +- sample sd of a table cell: the workspace's one summary type, shared with the anatomy
/// statistics (`vessel_tree::stats::MeanSd`).
pub use vessel_tree::stats::MeanSd;

/// A binomial proportion with its Wilson score interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Proportion {
    /// Successes.
    pub successes: usize,
    /// Trials.
    pub trials: usize,
    /// successes / trials (0 with no trials).
    pub rate: f64,
    /// Lower end of the 95 % Wilson interval.
    pub low: f64,
    /// Upper end of the 95 % Wilson interval.
    pub high: f64,
}

/// z for a two-sided 95 % interval.
pub const Z_95: f64 = 1.959_963_984_540_054;

/// Success rate with its 95 % Wilson score interval.
pub fn wilson(successes: usize, trials: usize) -> Proportion {
    if trials == 0 {
        return Proportion {
            successes,
            trials,
            rate: 0.0,
            low: 0.0,
            high: 1.0,
        };
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z_95 * Z_95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z_95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    Proportion {
        successes,
        trials,
        rate: p,
        low: (centre - half).max(0.0),
        high: (centre + half).min(1.0),
    }
}

/// Result of a paired t-test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TTest {
    /// Number of pairs.
    pub n: usize,
    /// Mean of the differences (a - b).
    pub mean_difference: f64,
    /// t statistic (infinite when all differences are equal and non-zero).
    pub t: f64,
    /// Degrees of freedom (n - 1).
    pub df: f64,
    /// Two-tailed p value.
    pub p: f64,
}

/// Two-tailed paired Student t-test of `a` against `b` (pairs by position).
pub fn paired_t_test(a: &[f64], b: &[f64]) -> Result<TTest, NavError> {
    if a.len() != b.len() {
        return Err(NavError::Unpaired {
            what: "paired t-test samples".into(),
            left: a.len().to_string(),
            right: b.len().to_string(),
        });
    }
    let n = a.len();
    if n < 2 {
        return Err(NavError::TooFewSamples {
            what: "a paired t-test",
            needed: 2,
            got: n,
        });
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let s = MeanSd::of(&d);
    let mean = s.mean.unwrap_or(0.0);
    let sd = s.sd.unwrap_or(0.0);
    let df = (n - 1) as f64;
    let (t, p) = if sd == 0.0 {
        // Identical differences: no evidence of a difference if they are all zero, certainty
        // otherwise.
        if mean == 0.0 {
            (0.0, 1.0)
        } else {
            (f64::INFINITY.copysign(mean), 0.0)
        }
    } else {
        let t = mean / (sd / (n as f64).sqrt());
        (t, student_t_two_tailed(t, df))
    };
    Ok(TTest {
        n,
        mean_difference: mean,
        t,
        df,
        p,
    })
}

/// Two-tailed p value `P(|T| >= |t|)` of Student's t with `df` degrees of freedom (`df` > 0;
/// 0 for an infinite `t`, NaN for a NaN `t` or a non-positive `df`).
pub fn student_t_two_tailed(t: f64, df: f64) -> f64 {
    if t.is_infinite() {
        return 0.0;
    }
    let Ok(dist) = StudentsT::new(0.0, 1.0, df) else {
        return f64::NAN;
    };
    // 2 P(T <= -|t|) rather than 2 (1 - P(T <= |t|)): the lower tail keeps its precision for
    // large |t|, where 1 - cdf would cancel to 0.
    (2.0 * dist.cdf(-t.abs())).clamp(0.0, 1.0)
}
