//! A fixed-size latency histogram (1 µs buckets up to 100 ms), filled without allocating.

/// Counts of reaction times.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    buckets: Box<[u64]>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

const BUCKETS: usize = 100_000;

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self { buckets: vec![0; BUCKETS].into_boxed_slice(), overflow: 0, count: 0, max_ns: 0 }
    }
}

impl LatencyHistogram {
    /// Adds one sample.
    pub fn record(&mut self, ns: u64) {
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        match self.buckets.get_mut((ns / 1000) as usize) {
            Some(b) => *b += 1,
            None => self.overflow += 1,
        }
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The largest sample, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The `q` quantile (0..=1) in µs, to the bucket's upper edge but never above the largest
    /// sample (a report had shown a p50 of 5.0 µs over a maximum of 4.629); `None` without samples.
    pub fn quantile_us(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, b) in self.buckets.iter().enumerate() {
            seen += b;
            if seen >= rank {
                return Some(((i + 1) as f64).min(self.max_ns as f64 / 1000.0));
            }
        }
        Some(self.max_ns as f64 / 1000.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = LatencyHistogram::default();
        for us in 1..=100u64 {
            h.record(us * 1000 - 500);
        }
        assert_eq!(h.quantile_us(0.5), Some(50.0));
        assert_eq!(h.quantile_us(0.99), Some(99.0));
        assert_eq!(h.max_ns(), 99_500);
        h.record(5_000_000_000);
        assert_eq!(h.count(), 101);
        assert_eq!(h.max_ns(), 5_000_000_000);
        assert_eq!(LatencyHistogram::default().quantile_us(0.5), None);
        // every sample in one bucket, below its upper edge: the quantiles are the maximum
        let mut one = LatencyHistogram::default();
        for ns in [4_100, 4_629, 4_300] {
            one.record(ns);
        }
        assert_eq!((one.quantile_us(0.5), one.quantile_us(0.99)), (Some(4.629), Some(4.629)));
    }
}
