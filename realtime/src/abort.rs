//! The abort latch: another part of the program (the server's storage, say) ends a run
//! for a reason of its own, with one atomic store. Like the e-stop latch it goes
//! through no ring, no channel and no lock; the tick reads it every sample and starts
//! the normal ramp to the safe output at the slew limit.

use std::sync::atomic::{AtomicU8, Ordering};

use crate::safety::EndReason;

/// Nothing requested: the latch's value before a trip.
const NONE: u8 = 0;

/// Why a run is ended from outside the loop; stored in the latch as one byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum AbortCause {
    /// The run's samples could not be stored ([`EndReason::Storage`]).
    Storage = 1,
}

impl AbortCause {
    /// The end reason the run gets.
    pub fn end_reason(self) -> EndReason {
        match self {
            AbortCause::Storage => EndReason::Storage,
        }
    }

    #[inline]
    fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(AbortCause::Storage),
            _ => None,
        }
    }
}

/// A run's abort request: tripped once (the first cause wins), never reset.
#[derive(Debug, Default)]
pub struct AbortLatch {
    code: AtomicU8,
}

impl AbortLatch {
    /// An untripped latch.
    pub fn new() -> Self {
        Self::default()
    }

    /// Requests the end of the run for `cause`. Returns `true` for the first request,
    /// `false` if one was made already (its cause stays).
    pub fn trip(&self, cause: AbortCause) -> bool {
        self.code
            .compare_exchange(NONE, cause as u8, Ordering::AcqRel, Ordering::Acquire)
            .is_ok()
    }

    /// The cause requested, if any (the tick's check: one atomic load).
    #[inline]
    pub fn requested(&self) -> Option<AbortCause> {
        AbortCause::from_code(self.code.load(Ordering::Acquire))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_cause_is_kept() {
        let latch = AbortLatch::new();
        assert_eq!(latch.requested(), None);
        assert!(latch.trip(AbortCause::Storage));
        assert!(
            !latch.trip(AbortCause::Storage),
            "a second request is ignored"
        );
        assert_eq!(latch.requested(), Some(AbortCause::Storage));
        assert_eq!(
            AbortCause::Storage.end_reason().to_string(),
            "aborted: storage"
        );
    }
}
