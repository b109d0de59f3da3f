//! Latency summaries (median, 99th percentile, maximum) of the CLI's timing reports: tracker
//! sample ages (`hmmarl tracker echo`), controller ticks (`rehearse`, `run`) and policy steps
//! (`hmmarl policy bench`). One HDR histogram each: fixed memory however long the run (a
//! robot run's ticks were a growing `Vec` before), 3 significant digits, which is finer than
//! the timer noise these figures carry.

use hdrhistogram::Histogram;

/// Durations from 1 ns to 1 h in nanoseconds; a longer one counts as 1 h, a shorter as 1 ns.
#[derive(Debug, Clone)]
pub struct Latencies {
    histogram: Histogram<u64>,
    /// The last duration recorded, us (the live status line shows it).
    last_us: f64,
}

/// Largest duration kept apart, ns (1 h).
const MAX_NS: u64 = 3_600_000_000_000;

impl Default for Latencies {
    fn default() -> Self {
        Self::new()
    }
}

impl Latencies {
    /// An empty summary.
    pub fn new() -> Self {
        Latencies {
            // Fails only for bounds below 1, a high bound under twice the low one or more than
            // 5 significant digits; these constants are none of those (the tests build one).
            histogram: Histogram::new_with_bounds(1, MAX_NS, 3)
                .expect("constant histogram bounds are valid"),
            last_us: f64::NAN,
        }
    }

    /// Records one duration in nanoseconds (saturating at the bounds).
    pub fn record_ns(&mut self, ns: u64) {
        self.histogram.saturating_record(ns.clamp(1, MAX_NS));
        self.last_us = ns as f64 / 1e3;
    }

    /// Records one duration.
    pub fn record(&mut self, d: std::time::Duration) {
        self.record_ns(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    }

    /// How many durations were recorded.
    pub fn len(&self) -> u64 {
        self.histogram.len()
    }

    /// Whether none was recorded.
    pub fn is_empty(&self) -> bool {
        self.histogram.is_empty()
    }

    /// The last duration recorded, us (NaN before the first).
    pub fn last_us(&self) -> f64 {
        self.last_us
    }

    /// The shortest duration recorded, us (NaN without any).
    pub fn min_us(&self) -> f64 {
        if self.is_empty() {
            return f64::NAN;
        }
        self.histogram.min() as f64 / 1e3
    }

    /// Median, 99th percentile and maximum, us (NaN without any).
    pub fn summary_us(&self) -> [f64; 3] {
        if self.is_empty() {
            return [f64::NAN; 3];
        }
        let us = |ns: u64| ns as f64 / 1e3;
        [
            us(self.histogram.value_at_quantile(0.5)),
            us(self.histogram.value_at_quantile(0.99)),
            us(self.histogram.max()),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the exact order statistics of 1..=1000 us, within the histogram's 3 significant
    /// digits; the bounds saturate; empty gives NaN.
    #[test]
    fn summary_matches_exact_order_statistics() {
        let mut l = Latencies::new();
        assert!(l.summary_us().iter().all(|v| v.is_nan()));
        assert!(l.min_us().is_nan() && l.last_us().is_nan());
        // Recorded in a shuffled order: the summary must not depend on it.
        for k in 0..1000u64 {
            l.record_ns(((k * 389) % 1000 + 1) * 1000);
        }
        assert_eq!(l.len(), 1000);
        let [p50, p99, max] = l.summary_us();
        for (got, exact) in [(p50, 500.0), (p99, 990.0), (max, 1000.0)] {
            assert!((got - exact).abs() <= exact * 1e-3, "{got} vs {exact}");
        }
        assert!((l.min_us() - 1.0).abs() <= 1e-3);
        assert_eq!(l.last_us(), ((999 * 389) % 1000 + 1) as f64);
        l.record_ns(u64::MAX);
        assert!((l.summary_us()[2] - 3.6e9).abs() <= 3.6e6);
        l.record_ns(0);
        assert!(l.min_us() <= 1e-3);
    }
}
