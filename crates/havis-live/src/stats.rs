//! Latency histogram of the plant's round trips.
//!
//! # Design
//! Fixed 100 ns bins up to 10 ms plus an overflow count and the exact maximum: allocated once
//! before the loop, `add` is a bounds-checked increment (no allocation, no panic).

/// Bin width, ns.
pub const BIN_NS: u64 = 100;
/// Number of bins (10 ms range).
pub const BINS: usize = 100_000;

/// A latency histogram, ns.
#[derive(Clone, Debug)]
pub struct LatencyHist {
    bins: Vec<u32>,
    overflow: u64,
    count: u64,
    max_ns: u64,
}

impl Default for LatencyHist {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHist {
    /// Empty.
    pub fn new() -> Self {
        Self { bins: vec![0; BINS], overflow: 0, count: 0, max_ns: 0 }
    }

    /// Add one latency.
    pub fn add(&mut self, ns: u64) {
        self.count = self.count.saturating_add(1);
        self.max_ns = self.max_ns.max(ns);
        match self.bins.get_mut((ns / BIN_NS) as usize) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow = self.overflow.saturating_add(1),
        }
    }

    /// Number of latencies.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest latency, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Quantile `q` in [0, 1], ns: the upper edge of the bin holding it (the maximum if it
    /// is in the overflow).
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, b) in self.bins.iter().enumerate() {
            seen += *b as u64;
            if seen >= rank {
                return ((i as u64 + 1) * BIN_NS).min(self.max_ns);
            }
        }
        self.max_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles() {
        let mut h = LatencyHist::new();
        for ns in 1..=1000u64 {
            h.add(ns * 1000);
        }
        h.add(50_000_000);
        assert_eq!(h.count(), 1001);
        assert_eq!(h.max_ns(), 50_000_000);
        // rank 501 of 1001 is 501 us, reported as its bin's upper edge.
        assert_eq!(h.quantile_ns(0.5), 501_100);
        assert_eq!(h.quantile_ns(1.0), 50_000_000);
    }
}
