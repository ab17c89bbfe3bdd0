//! The e-stop latch: set from any thread with one atomic store, read by the tick every
//! sample. It goes through no ring, no channel and no lock, so it cannot be lost or
//! wait behind other commands; the ramp to the safe output starts at the next tick.
//!
//! The latch also keeps when it was requested and when the tick wrote the first safe
//! command, on one clock (nanoseconds since the latch was made), so the e-stop's
//! latency is measured on every run, not only in a benchmark.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Not yet: the value of a time stamp that has not been taken.
const UNSET: u64 = u64::MAX;

/// A run's e-stop: requested once, seen by the tick, never reset.
#[derive(Debug)]
pub struct EStopLatch {
    set: AtomicBool,
    epoch: Instant,
    requested_ns: AtomicU64,
    applied_ns: AtomicU64,
}

impl Default for EStopLatch {
    fn default() -> Self {
        Self::new()
    }
}

impl EStopLatch {
    /// An unset latch.
    pub fn new() -> Self {
        Self {
            set: AtomicBool::new(false),
            epoch: Instant::now(),
            requested_ns: AtomicU64::new(UNSET),
            applied_ns: AtomicU64::new(UNSET),
        }
    }

    fn since_epoch(&self, at: Instant) -> u64 {
        u64::try_from(at.saturating_duration_since(self.epoch).as_nanos()).unwrap_or(UNSET - 1)
    }

    /// Requests the e-stop, as received at `received` (e.g. when the HTTP request
    /// arrived). Returns `true` for the first request, `false` if it was already set.
    pub fn trip(&self, received: Instant) -> bool {
        let first = !self.set.swap(true, Ordering::AcqRel);
        if first {
            self.requested_ns
                .store(self.since_epoch(received), Ordering::Release);
        }
        first
    }

    /// Whether the e-stop has been requested (the tick's check: one atomic load).
    #[inline]
    pub fn is_set(&self) -> bool {
        self.set.load(Ordering::Acquire)
    }

    /// Notes that the first safe command has been written (the tick calls this once).
    #[inline]
    pub(crate) fn mark_applied(&self) {
        if self.applied_ns.load(Ordering::Relaxed) == UNSET {
            self.applied_ns
                .store(self.since_epoch(Instant::now()), Ordering::Release);
        }
    }

    /// Whether the tick has written a safe command since the request.
    pub fn applied(&self) -> bool {
        self.applied_ns.load(Ordering::Acquire) != UNSET
    }

    /// From the request to the first safe command written to the backend.
    pub fn latency(&self) -> Option<Duration> {
        let (req, app) = (
            self.requested_ns.load(Ordering::Acquire),
            self.applied_ns.load(Ordering::Acquire),
        );
        (req != UNSET && app != UNSET).then(|| Duration::from_nanos(app.saturating_sub(req)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_trip_counts_and_the_latency_runs_from_request_to_write() {
        let latch = EStopLatch::new();
        assert!(!latch.is_set());
        assert_eq!(latch.latency(), None);
        let at = Instant::now();
        assert!(latch.trip(at));
        assert!(
            !latch.trip(Instant::now()),
            "a second request changes nothing"
        );
        assert!(latch.is_set() && !latch.applied());
        std::thread::sleep(Duration::from_millis(2));
        latch.mark_applied();
        let first = latch.latency().expect("both stamps");
        latch.mark_applied();
        assert_eq!(latch.latency(), Some(first), "only the first write counts");
        assert!(first >= Duration::from_millis(2) && first < Duration::from_secs(5));
    }
}
