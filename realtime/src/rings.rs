//! What crosses between the loop thread and the rest of the program: full-rate
//! samples and decimated min/max/mean buckets going out, commands coming in, all
//! through lock-free single-producer single-consumer rings (`rtrb`).

/// What a full ring answers a push: the value back.
pub use rtrb::PushError;

/// One full-rate sample as the loop saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Tick number k (0 = the first tick).
    pub k: u64,
    /// Reference r(k), output unit.
    pub r: f64,
    /// Command u(k) after the guard, V.
    pub u_v: f64,
    /// Reading y(k), output unit (the held last reading when flagged missing).
    pub y: f64,
    /// [`flags`] bits.
    pub flags: u8,
}

/// Bits of [`Sample::flags`].
pub mod flags {
    /// The range clamp changed the command.
    pub const CLAMPED: u8 = 1;
    /// The slew limit changed the command.
    pub const SLEW_LIMITED: u8 = 2;
    /// No reading arrived; `y` repeats the last one.
    pub const MISSING: u8 = 4;
    /// The run is ending: the output ramps to the safe value.
    pub const ENDING: u8 = 8;
    /// The controller was swapped at this sample.
    pub const SWAPPED: u8 = 16;
}

/// Minimum, maximum and mean of one signal over a bucket.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinMaxMean {
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Mean value.
    pub mean: f64,
}

/// `n` consecutive samples reduced for live plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bucket {
    /// Tick of the first sample.
    pub k0: u64,
    /// Number of samples.
    pub n: u32,
    /// Reference.
    pub r: MinMaxMean,
    /// Reading.
    pub y: MinMaxMean,
    /// Command, V.
    pub u_v: MinMaxMean,
    /// Tracking error r − y.
    pub e: MinMaxMean,
    /// OR of the samples' flags.
    pub flags: u8,
}

#[derive(Debug, Clone, Copy)]
struct Acc {
    min: f64,
    max: f64,
    sum: f64,
}

impl Acc {
    const EMPTY: Acc = Acc {
        min: f64::INFINITY,
        max: f64::NEG_INFINITY,
        sum: 0.0,
    };

    #[inline]
    fn add(&mut self, v: f64) {
        self.min = self.min.min(v);
        self.max = self.max.max(v);
        self.sum += v;
    }

    fn done(&self, n: u32) -> MinMaxMean {
        MinMaxMean {
            min: self.min,
            max: self.max,
            mean: self.sum / f64::from(n.max(1)),
        }
    }
}

/// Gathers samples into [`Bucket`]s of a fixed size.
#[derive(Debug, Clone)]
pub struct Decimator {
    per_bucket: u32,
    n: u32,
    k0: u64,
    r: Acc,
    y: Acc,
    u: Acc,
    e: Acc,
    flags: u8,
}

impl Decimator {
    /// Buckets of `per_bucket` samples (at least 1).
    pub fn new(per_bucket: u32) -> Self {
        Self {
            per_bucket: per_bucket.max(1),
            n: 0,
            k0: 0,
            r: Acc::EMPTY,
            y: Acc::EMPTY,
            u: Acc::EMPTY,
            e: Acc::EMPTY,
            flags: 0,
        }
    }

    /// Adds a sample; returns the bucket it completes, if any.
    #[inline]
    pub fn push(&mut self, s: &Sample) -> Option<Bucket> {
        if self.n == 0 {
            self.k0 = s.k;
        }
        self.r.add(s.r);
        self.y.add(s.y);
        self.u.add(s.u_v);
        self.e.add(s.r - s.y);
        self.flags |= s.flags;
        self.n += 1;
        (self.n == self.per_bucket).then(|| self.take())
    }

    /// The partial bucket, if it holds any sample (at the end of a run).
    pub fn flush(&mut self) -> Option<Bucket> {
        (self.n > 0).then(|| self.take())
    }

    fn take(&mut self) -> Bucket {
        let b = Bucket {
            k0: self.k0,
            n: self.n,
            r: self.r.done(self.n),
            y: self.y.done(self.n),
            u_v: self.u.done(self.n),
            e: self.e.done(self.n),
            flags: self.flags,
        };
        *self = Self::new(self.per_bucket);
        b
    }
}

/// A command to the loop. The controller of a swap is built outside the loop.
#[derive(Debug)]
pub enum Command<C> {
    /// Begin following the reference (a loop spawned armed waits for it).
    Start,
    /// End the run: the output ramps to the safe value at the slew limit.
    Stop,
    /// End the run now: queued commands are skipped and the output ramps to the safe
    /// value at the slew limit from this tick (the same as setting the run's
    /// [`crate::EStopLatch`], which needs no ring).
    EStop,
    /// Replace the controller at the next sample boundary, keeping its state.
    Swap(Box<C>),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(k: u64, r: f64, y: f64) -> Sample {
        Sample {
            k,
            r,
            u_v: 2.0 * r,
            y,
            flags: if k == 1 { flags::CLAMPED } else { 0 },
        }
    }

    #[test]
    fn buckets_hold_min_max_mean_of_their_samples() {
        let mut d = Decimator::new(3);
        assert!(d.push(&s(0, 1.0, 0.5)).is_none());
        assert!(d.push(&s(1, 4.0, 3.0)).is_none());
        let b = d
            .push(&s(2, -2.0, -1.0))
            .expect("third sample closes the bucket");
        assert_eq!((b.k0, b.n), (0, 3));
        assert_eq!((b.r.min, b.r.max, b.r.mean), (-2.0, 4.0, 1.0));
        assert_eq!((b.u_v.min, b.u_v.max), (-4.0, 8.0));
        assert_eq!((b.e.min, b.e.max), (-1.0, 1.0));
        assert_eq!(b.flags, flags::CLAMPED);
        assert!(d.push(&s(3, 7.0, 7.0)).is_none());
        let last = d.flush().expect("partial bucket");
        assert_eq!((last.k0, last.n, last.y.mean), (3, 1, 7.0));
        assert!(d.flush().is_none());
    }
}
