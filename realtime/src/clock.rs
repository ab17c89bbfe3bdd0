//! Time for the loop: the monotonic clock with absolute deadlines (sleep to just
//! before the deadline, then spin), and a simulated clock for deterministic tests.

use std::time::{Duration, Instant};

/// A source of time and a way to wait for an absolute deadline.
pub trait Clock {
    /// Nanoseconds since the clock's origin.
    fn now_ns(&mut self) -> u64;
    /// Returns at or after `deadline_ns` (or at once if it has passed).
    fn wait_until(&mut self, deadline_ns: u64);
}

/// The OS monotonic clock: sleeps until `spin_ns` before the deadline, then spins.
///
/// Sleeping alone wakes tens of microseconds late on a general-purpose kernel;
/// spinning the last stretch trades a little CPU for a wake-up within a microsecond.
#[derive(Debug)]
pub struct MonotonicClock {
    origin: Instant,
    spin_ns: u64,
}

impl MonotonicClock {
    /// A clock whose origin is now, spinning the last `spin_ns` before each deadline.
    pub fn new(spin_ns: u64) -> Self {
        Self {
            origin: Instant::now(),
            spin_ns,
        }
    }
}

impl Clock for MonotonicClock {
    #[inline]
    fn now_ns(&mut self) -> u64 {
        self.origin.elapsed().as_nanos() as u64
    }

    fn wait_until(&mut self, deadline_ns: u64) {
        let now = self.now_ns();
        if deadline_ns > now + self.spin_ns {
            std::thread::sleep(Duration::from_nanos(deadline_ns - now - self.spin_ns));
        }
        while self.now_ns() < deadline_ns {
            std::hint::spin_loop();
        }
    }
}

/// A simulated clock: waiting jumps to the deadline plus a fixed lateness, and
/// [`SimClock::advance`] models compute time, so a run is the same on every machine.
#[derive(Debug, Clone)]
pub struct SimClock {
    now_ns: u64,
    wake_late_ns: u64,
}

impl SimClock {
    /// A clock at 0 that wakes `wake_late_ns` after each deadline.
    pub fn new(wake_late_ns: u64) -> Self {
        Self {
            now_ns: 0,
            wake_late_ns,
        }
    }

    /// Moves time forward, e.g. to model a tick's compute time.
    pub fn advance(&mut self, ns: u64) {
        self.now_ns += ns;
    }
}

impl Clock for SimClock {
    fn now_ns(&mut self) -> u64 {
        self.now_ns
    }

    fn wait_until(&mut self, deadline_ns: u64) {
        if deadline_ns > self.now_ns {
            self.now_ns = deadline_ns;
        }
        self.now_ns += self.wake_late_ns;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_never_returns_before_the_deadline() {
        let mut c = MonotonicClock::new(50_000);
        for k in 1..=20u64 {
            let deadline = c.now_ns() + k * 10_000;
            c.wait_until(deadline);
            assert!(c.now_ns() >= deadline);
        }
    }

    #[test]
    fn sim_clock_jumps_to_the_deadline_plus_its_lateness() {
        let mut c = SimClock::new(7);
        c.wait_until(1000);
        assert_eq!(c.now_ns(), 1007);
        // A passed deadline does not move time back.
        c.wait_until(10);
        assert_eq!(c.now_ns(), 1014);
        c.advance(6);
        assert_eq!(c.now_ns(), 1020);
    }
}
