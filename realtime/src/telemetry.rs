//! Loop telemetry: histograms of wake-up lateness and compute time, and counters,
//! written by the loop thread with relaxed atomic stores and readable from any
//! thread at any time without a lock.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

/// Width of the fine buckets, ns (0.1 µs).
const FINE_NS: u64 = 100;
/// Number of fine buckets: 0 to 200 µs.
const FINE_BUCKETS: usize = 2000;
/// Width of the coarse buckets, ns (10 µs).
const COARSE_NS: u64 = 10_000;
/// Number of coarse buckets: 200 µs to 20 ms.
const COARSE_BUCKETS: usize = 1980;
/// Upper end of the coarse range, ns.
const COARSE_END_NS: u64 = FINE_NS * FINE_BUCKETS as u64 + COARSE_NS * COARSE_BUCKETS as u64;

/// A histogram of durations in nanoseconds: 0.1 µs resolution up to 200 µs, 10 µs up
/// to 20 ms, and one overflow bucket; exact count, sum and maximum.
#[derive(Debug)]
pub struct DurationHistogram {
    buckets: Box<[AtomicU64]>,
    count: AtomicU64,
    sum_ns: AtomicU64,
    max_ns: AtomicU64,
}

impl Default for DurationHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl DurationHistogram {
    /// An empty histogram (allocates its buckets once).
    pub fn new() -> Self {
        Self {
            buckets: (0..FINE_BUCKETS + COARSE_BUCKETS + 1)
                .map(|_| AtomicU64::new(0))
                .collect(),
            count: AtomicU64::new(0),
            sum_ns: AtomicU64::new(0),
            max_ns: AtomicU64::new(0),
        }
    }

    fn index(ns: u64) -> usize {
        let fine_end = FINE_NS * FINE_BUCKETS as u64;
        if ns < fine_end {
            (ns / FINE_NS) as usize
        } else if ns < COARSE_END_NS {
            FINE_BUCKETS + ((ns - fine_end) / COARSE_NS) as usize
        } else {
            FINE_BUCKETS + COARSE_BUCKETS
        }
    }

    /// The upper edge of bucket `i`, ns (the overflow bucket reports the maximum).
    fn upper_edge_ns(&self, i: usize) -> u64 {
        if i < FINE_BUCKETS {
            (i as u64 + 1) * FINE_NS
        } else if i < FINE_BUCKETS + COARSE_BUCKETS {
            FINE_NS * FINE_BUCKETS as u64 + (i - FINE_BUCKETS + 1) as u64 * COARSE_NS
        } else {
            self.max_ns.load(Relaxed)
        }
    }

    /// Records one duration. Only the loop thread writes, so plain load/store pairs
    /// suffice for the maximum; readers may see a sample's count before its sum.
    #[inline]
    pub fn record(&self, ns: u64) {
        self.buckets[Self::index(ns)].fetch_add(1, Relaxed);
        self.count.fetch_add(1, Relaxed);
        self.sum_ns.fetch_add(ns, Relaxed);
        if ns > self.max_ns.load(Relaxed) {
            self.max_ns.store(ns, Relaxed);
        }
    }

    /// Number of recorded durations.
    pub fn count(&self) -> u64 {
        self.count.load(Relaxed)
    }

    /// The sum of the recorded durations, ns.
    pub fn sum_ns(&self) -> u64 {
        self.sum_ns.load(Relaxed)
    }

    /// For each of `edges_ns` (ascending), how many durations fell in buckets whose
    /// upper edge is at most that edge: a cumulative count, exact where the edge is a
    /// bucket edge (multiples of 0.1 µs below 200 µs, of 10 µs up to 20 ms).
    pub fn cumulative_at(&self, edges_ns: &[u64]) -> Vec<u64> {
        let mut out = Vec::with_capacity(edges_ns.len());
        let (mut i, mut seen) = (0, 0);
        for &edge in edges_ns {
            while i < FINE_BUCKETS + COARSE_BUCKETS && self.upper_edge_ns(i) <= edge {
                seen += self.buckets[i].load(Relaxed);
                i += 1;
            }
            out.push(seen);
        }
        out
    }

    /// The largest recorded duration, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns.load(Relaxed)
    }

    /// Mean duration, ns (0 when empty).
    pub fn mean_ns(&self) -> f64 {
        let n = self.count();
        if n == 0 {
            0.0
        } else {
            self.sum_ns.load(Relaxed) as f64 / n as f64
        }
    }

    /// The `q`-quantile (0 ≤ q ≤ 1) as the upper edge of the bucket holding it, ns,
    /// never above the maximum: an upper bound within one bucket width.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        let n: u64 = self.buckets.iter().map(|b| b.load(Relaxed)).sum();
        if n == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, b) in self.buckets.iter().enumerate() {
            seen += b.load(Relaxed);
            if seen >= rank {
                return self.upper_edge_ns(i).min(self.max_ns());
            }
        }
        self.max_ns()
    }

    /// The summary a report prints.
    pub fn summary(&self) -> DurationSummary {
        DurationSummary {
            count: self.count(),
            mean_ns: self.mean_ns(),
            p50_ns: self.quantile_ns(0.5),
            p99_ns: self.quantile_ns(0.99),
            p999_ns: self.quantile_ns(0.999),
            max_ns: self.max_ns(),
        }
    }
}

/// Quantiles of a [`DurationHistogram`], ns.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DurationSummary {
    /// Number of ticks.
    pub count: u64,
    /// Mean.
    pub mean_ns: f64,
    /// Median (bucket upper edge).
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Maximum (exact).
    pub max_ns: u64,
}

/// Everything the loop reports while it runs: shared through an `Arc`, written only
/// by the loop thread.
#[derive(Debug, Default)]
pub struct Telemetry {
    /// How late each tick woke after its deadline.
    pub lateness: DurationHistogram,
    /// How long each tick's work took (read, controller, write, rings).
    pub compute: DurationHistogram,
    ticks: AtomicU64,
    missed_deadlines: AtomicU64,
    clamped: AtomicU64,
    slew_limited: AtomicU64,
    missing_readings: AtomicU64,
    qp_fallbacks: AtomicU64,
    samples_dropped: AtomicU64,
    buckets_dropped: AtomicU64,
    swaps: AtomicU64,
    spin_ns: AtomicU64,
}

/// A consistent-enough copy of the counters (each read atomically, not all at once).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks whose work ended after the next tick's deadline.
    pub missed_deadlines: u64,
    /// Commands changed by the range clamp.
    pub clamped: u64,
    /// Commands changed by the slew limit.
    pub slew_limited: u64,
    /// Ticks without a reading (the last one was held).
    pub missing_readings: u64,
    /// Constrained-MPC steps that fell back to the clamped unconstrained law.
    pub qp_fallbacks: u64,
    /// Full-rate samples the recorder ring had no room for.
    pub samples_dropped: u64,
    /// Live-plot buckets the ring had no room for.
    pub buckets_dropped: u64,
    /// Parameter swaps applied.
    pub swaps: u64,
    /// How long before each deadline the loop now spins instead of sleeping, ns (a
    /// gauge: the clock adapts it to how late the machine's sleeps end).
    pub spin_ns: u64,
}

/// Which counter to bump.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Counter {
    Ticks,
    MissedDeadlines,
    Clamped,
    SlewLimited,
    MissingReadings,
    SamplesDropped,
    BucketsDropped,
    Swaps,
}

impl Telemetry {
    /// Fresh telemetry, all zero.
    pub fn new() -> Self {
        Self::default()
    }

    #[inline]
    pub(crate) fn bump(&self, c: Counter) {
        let a = match c {
            Counter::Ticks => &self.ticks,
            Counter::MissedDeadlines => &self.missed_deadlines,
            Counter::Clamped => &self.clamped,
            Counter::SlewLimited => &self.slew_limited,
            Counter::MissingReadings => &self.missing_readings,
            Counter::SamplesDropped => &self.samples_dropped,
            Counter::BucketsDropped => &self.buckets_dropped,
            Counter::Swaps => &self.swaps,
        };
        a.fetch_add(1, Relaxed);
    }

    #[inline]
    pub(crate) fn set_qp_fallbacks(&self, n: u64) {
        self.qp_fallbacks.store(n, Relaxed);
    }

    #[inline]
    pub(crate) fn set_spin_ns(&self, ns: u64) {
        self.spin_ns.store(ns, Relaxed);
    }

    /// The counters now.
    pub fn counters(&self) -> Counters {
        Counters {
            ticks: self.ticks.load(Relaxed),
            missed_deadlines: self.missed_deadlines.load(Relaxed),
            clamped: self.clamped.load(Relaxed),
            slew_limited: self.slew_limited.load(Relaxed),
            missing_readings: self.missing_readings.load(Relaxed),
            qp_fallbacks: self.qp_fallbacks.load(Relaxed),
            samples_dropped: self.samples_dropped.load(Relaxed),
            buckets_dropped: self.buckets_dropped.load(Relaxed),
            swaps: self.swaps.load(Relaxed),
            spin_ns: self.spin_ns.load(Relaxed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_known_set_are_within_one_bucket() {
        let h = DurationHistogram::new();
        // 1..=1000 µs in 1 µs steps: p50 = 500 µs, p99 = 990 µs, max 1000 µs.
        for us in 1..=1000u64 {
            h.record(us * 1000);
        }
        assert_eq!(h.count(), 1000);
        assert_eq!(h.max_ns(), 1_000_000);
        assert!((h.mean_ns() - 500_500.0).abs() < 1e-6);
        let p50 = h.quantile_ns(0.5);
        assert!((500_000..=510_000).contains(&p50), "{p50}");
        let p99 = h.quantile_ns(0.99);
        assert!((990_000..=1_000_000).contains(&p99), "{p99}");
        assert_eq!(h.quantile_ns(1.0), 1_000_000);
    }

    #[test]
    fn fine_buckets_resolve_a_tenth_of_a_microsecond() {
        let h = DurationHistogram::new();
        for ns in [150u64, 250, 350, 50_000_000] {
            h.record(ns);
        }
        assert_eq!(h.quantile_ns(0.25), 200);
        assert_eq!(h.quantile_ns(0.5), 300);
        assert_eq!(h.quantile_ns(0.75), 400);
        // The overflow bucket reports the exact maximum.
        assert_eq!(h.quantile_ns(1.0), 50_000_000);
    }

    #[test]
    fn cumulative_counts_at_bucket_edges_match_a_direct_count() {
        let h = DurationHistogram::new();
        let durations: Vec<u64> = (0..5000u64).map(|k| (k * 7919) % 30_000_000).collect();
        for &d in &durations {
            h.record(d);
        }
        let edges = [1_000, 5_000, 200_000, 1_000_000, 20_000_000];
        // A duration d sits in the bucket [lower, upper) with upper <= edge iff d < edge.
        let direct: Vec<u64> = edges
            .iter()
            .map(|&e| durations.iter().filter(|&&d| d < e).count() as u64)
            .collect();
        assert_eq!(h.cumulative_at(&edges), direct);
        assert_eq!(h.sum_ns(), durations.iter().sum::<u64>());
    }

    #[test]
    fn empty_histogram_reports_zero() {
        let h = DurationHistogram::new();
        assert_eq!(h.summary().p999_ns, 0);
        assert_eq!(h.mean_ns(), 0.0);
    }
}
