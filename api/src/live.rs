//! The binary frames of the live stream `/api/runs/{id}/live` (`docs/live-frames.md`):
//! the loop's decimated signal buckets, its telemetry and the end of the run, encoded by
//! the server and decoded by the front-end and test clients with this same codec.
//!
//! Every frame is little-endian and starts with the same 24-byte header: magic
//! `"PZLV"`, the format version, the frame kind, two reserved bytes, the frame's
//! sequence number, the length of the body and the run's id. The body's layout
//! depends on the kind. [`decode`] refuses anything else with a [`LiveDecodeError`]
//! that names the field and its byte offset, and never panics.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::run::LoopTelemetry;

/// The first four bytes of every frame, `"PZLV"`.
pub const MAGIC: [u8; 4] = *b"PZLV";

/// The frame format version this codec speaks (byte 4 of every frame).
pub const LIVE_FORMAT_VERSION: u8 = 1;

/// Size of the header every frame starts with, bytes.
pub const HEADER_LEN: usize = 24;

/// Size of the fixed part of a `BUCKETS` body (sample rate, count, reserved), bytes.
pub const BUCKETS_HEAD_LEN: usize = 16;

/// Size of one bucket record in a `BUCKETS` body, bytes.
pub const BUCKET_LEN: usize = 112;

/// Size of a `STATUS` body, bytes.
pub const STATUS_LEN: usize = 80;

/// Size of the fixed part of an `END` body (the status text's length), bytes.
pub const END_HEAD_LEN: usize = 4;

/// Frame kind codes (byte 5 of every frame).
pub mod kind {
    /// Decimated buckets of r, y, u and e.
    pub const BUCKETS: u8 = 1;
    /// The loop's telemetry so far.
    pub const STATUS: u8 = 2;
    /// The run is over; the last frame of the stream.
    pub const END: u8 = 3;
}

/// Bits of [`LiveBucket::flags`]: each says that at least one sample of the bucket
/// had the event. Bits 5 to 7 are reserved: senders set them to 0, receivers ignore them.
pub mod bucket_flags {
    /// The command was cut to the output range.
    pub const CLAMPED: u8 = 1 << 0;
    /// The command was cut to the slew limit.
    pub const SLEW_LIMITED: u8 = 1 << 1;
    /// The tick had no reading.
    pub const MISSING_READING: u8 = 1 << 2;
    /// The constrained MPC fell back to the clamped unconstrained law.
    pub const QP_FALLBACK: u8 = 1 << 3;
    /// The tick's work ended after the next deadline.
    pub const MISSED_DEADLINE: u8 = 1 << 4;
}

/// Minimum, maximum and mean of one signal over the samples of a bucket.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Mmm {
    /// Smallest sample.
    pub min: f64,
    /// Largest sample.
    pub max: f64,
    /// Mean of the samples.
    pub mean: f64,
}

/// The samples `k0 .. k0 + n` of the loop, reduced to min, max and mean per signal.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LiveBucket {
    /// Index of the bucket's first sample (sample k is at `k / sample_rate_hz` s).
    pub k0: u64,
    /// Number of samples in the bucket.
    pub n: u32,
    /// Events in the bucket, bits of [`bucket_flags`].
    pub flags: u8,
    /// The reference r, output unit of the model (e.g. µm).
    pub r: Mmm,
    /// The position y, output unit.
    pub y: Mmm,
    /// The control voltage u, V.
    pub u_v: Mmm,
    /// The error e = r − y, output unit.
    pub e: Mmm,
}

/// The loop's telemetry since the start of the run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LiveStatus {
    /// Ticks run so far.
    pub ticks: u64,
    /// 99th percentile of the wake-up lateness, µs.
    pub lateness_p99_us: f64,
    /// 99.9th percentile of the wake-up lateness, µs.
    pub lateness_p999_us: f64,
    /// Largest wake-up lateness, µs.
    pub lateness_max_us: f64,
    /// Ticks whose work ended after the next deadline.
    pub missed_deadlines: u64,
    /// Commands cut to the range.
    pub clamped: u64,
    /// Commands cut to the slew limit.
    pub slew_limited: u64,
    /// Ticks without a reading.
    pub missing_readings: u64,
    /// Constrained-MPC fallbacks to the clamped unconstrained law.
    pub qp_fallbacks: u64,
    /// Samples the recorder ring had no room for.
    pub samples_dropped: u64,
}

impl LiveStatus {
    /// The live status of a loop that has run `ticks` ticks with telemetry `t`.
    pub fn from_telemetry(ticks: u64, t: &LoopTelemetry) -> Self {
        Self {
            ticks,
            lateness_p99_us: t.lateness.p99_us,
            lateness_p999_us: t.lateness.p999_us,
            lateness_max_us: t.lateness.max_us,
            missed_deadlines: t.missed_deadlines,
            clamped: t.clamped,
            slew_limited: t.slew_limited,
            missing_readings: t.missing_readings,
            qp_fallbacks: t.qp_fallbacks,
            samples_dropped: t.samples_dropped,
        }
    }
}

/// One binary WebSocket message of the live stream.
///
/// `seq` counts the frames of a run from 0, whatever their kind, so that a client
/// detects dropped frames by a gap ([`dropped_between`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LiveFrame {
    /// Consecutive buckets of the loop's signals.
    Buckets {
        /// The frame's number in the run.
        seq: u32,
        /// The run.
        run_id: i64,
        /// The loop rate, Hz.
        sample_rate_hz: f64,
        /// The buckets, oldest first.
        buckets: Vec<LiveBucket>,
    },
    /// The loop's telemetry so far.
    Status {
        /// The frame's number in the run.
        seq: u32,
        /// The run.
        run_id: i64,
        /// The telemetry.
        status: LiveStatus,
    },
    /// The run is over: the stream's last frame.
    End {
        /// The frame's number in the run.
        seq: u32,
        /// The run.
        run_id: i64,
        /// How the run ended, in words (`completed`, `aborted: ...`).
        status: String,
    },
}

impl LiveFrame {
    /// The frame's number in its run.
    pub fn seq(&self) -> u32 {
        match self {
            Self::Buckets { seq, .. } | Self::Status { seq, .. } | Self::End { seq, .. } => *seq,
        }
    }

    /// The run the frame belongs to.
    pub fn run_id(&self) -> i64 {
        match self {
            Self::Buckets { run_id, .. }
            | Self::Status { run_id, .. }
            | Self::End { run_id, .. } => *run_id,
        }
    }

    /// The frame's kind code (one of [`kind`]).
    pub fn kind(&self) -> u8 {
        match self {
            Self::Buckets { .. } => kind::BUCKETS,
            Self::Status { .. } => kind::STATUS,
            Self::End { .. } => kind::END,
        }
    }

    fn body_len(&self) -> usize {
        match self {
            Self::Buckets { buckets, .. } => BUCKETS_HEAD_LEN + BUCKET_LEN * buckets.len(),
            Self::Status { .. } => STATUS_LEN,
            Self::End { status, .. } => END_HEAD_LEN + status.len(),
        }
    }
}

/// How many frames are missing between a frame numbered `prev_seq` and the next one
/// received, numbered `seq`: 0 for consecutive frames, counted modulo 2³² (so the
/// count stays right across a wrap of the numbers).
pub fn dropped_between(prev_seq: u32, seq: u32) -> u32 {
    seq.wrapping_sub(prev_seq).wrapping_sub(1)
}

/// Why a frame was refused. Offsets are bytes from the start of the frame.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum LiveDecodeError {
    /// The frame ends inside a field.
    #[error(
        "field `{field}` at byte {offset}: needs {needed} bytes, the frame ends after {len} bytes"
    )]
    Truncated {
        /// The field cut off.
        field: &'static str,
        /// Where the field starts.
        offset: usize,
        /// The field's size.
        needed: usize,
        /// The frame's size.
        len: usize,
    },
    /// The first four bytes are not `"PZLV"`.
    #[error("field `magic` at byte 0: {found:02x?} is not allowed (allowed: \"PZLV\")")]
    Magic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// A format version this codec does not speak.
    #[error("field `version` at byte 4: {found} is not supported (supported: 1)")]
    Version {
        /// The version found.
        found: u8,
    },
    /// A well-formed frame of a kind this codec does not know (a newer server's);
    /// its number still counts for [`dropped_between`].
    #[error(
        "field `kind` at byte 5: {kind} is not known (known: 1..=3), frame {seq} of run {run_id}"
    )]
    UnknownKind {
        /// The kind code found.
        kind: u8,
        /// The frame's number.
        seq: u32,
        /// The frame's run.
        run_id: i64,
    },
    /// More bytes follow the body than `body_len` declares.
    #[error("field `body_len` at byte 12: declares {declared} bytes, {extra} more follow")]
    TrailingBytes {
        /// The declared body size.
        declared: u32,
        /// The bytes after the declared end.
        extra: usize,
    },
    /// A count (or text length) that does not match the body's size.
    #[error(
        "field `{field}` at byte {offset}: {count} needs a body of {expected} bytes, the frame's is {body_len}"
    )]
    Count {
        /// `bucket_count` or `status_len`.
        field: &'static str,
        /// Where the field is.
        offset: usize,
        /// The count found.
        count: u32,
        /// The body size the count implies.
        expected: u64,
        /// The body's size.
        body_len: usize,
    },
    /// A body of the wrong size for its fixed-size kind.
    #[error(
        "field `body_len` at byte 12: {body_len} is not allowed for kind {kind} (allowed: {expected})"
    )]
    BodySize {
        /// The frame's kind.
        kind: u8,
        /// The kind's body size.
        expected: usize,
        /// The body's size.
        body_len: usize,
    },
    /// Text that is not UTF-8.
    #[error("field `{field}` at byte {offset}: not valid UTF-8")]
    Utf8 {
        /// The text field.
        field: &'static str,
        /// The first byte that is not part of valid UTF-8.
        offset: usize,
    },
}

/// The size of `frame` once encoded, bytes.
pub fn encoded_len(frame: &LiveFrame) -> usize {
    HEADER_LEN + frame.body_len()
}

/// Encodes `frame` into a new buffer.
///
/// # Panics
///
/// If the body exceeds `u32::MAX` bytes (more than 38 million buckets, or a status
/// text of 4 GiB).
pub fn encode(frame: &LiveFrame) -> Vec<u8> {
    let mut buf = Vec::with_capacity(encoded_len(frame));
    encode_into(frame, &mut buf);
    buf
}

/// Appends the encoding of `frame` to `buf` (clear `buf` first to reuse it for one frame).
///
/// Values are written as given, every bit of every float included.
///
/// # Panics
///
/// If the body exceeds `u32::MAX` bytes, as [`encode`].
pub fn encode_into(frame: &LiveFrame, buf: &mut Vec<u8>) {
    let body_len = u32::try_from(frame.body_len())
        .expect("a live frame's body is at most u32::MAX bytes (docs/live-frames.md)");
    buf.reserve(HEADER_LEN + body_len as usize);
    buf.extend_from_slice(&MAGIC);
    buf.push(LIVE_FORMAT_VERSION);
    buf.push(frame.kind());
    buf.extend_from_slice(&[0, 0]);
    buf.extend_from_slice(&frame.seq().to_le_bytes());
    buf.extend_from_slice(&body_len.to_le_bytes());
    buf.extend_from_slice(&frame.run_id().to_le_bytes());
    match frame {
        LiveFrame::Buckets {
            sample_rate_hz,
            buckets,
            ..
        } => {
            buf.extend_from_slice(&sample_rate_hz.to_le_bytes());
            // Fits: the body, and so the count, fits u32.
            buf.extend_from_slice(&(buckets.len() as u32).to_le_bytes());
            buf.extend_from_slice(&[0; 4]);
            for b in buckets {
                buf.extend_from_slice(&b.k0.to_le_bytes());
                buf.extend_from_slice(&b.n.to_le_bytes());
                buf.push(b.flags);
                buf.extend_from_slice(&[0; 3]);
                for m in [&b.r, &b.y, &b.u_v, &b.e] {
                    for v in [m.min, m.max, m.mean] {
                        buf.extend_from_slice(&v.to_le_bytes());
                    }
                }
            }
        }
        LiveFrame::Status { status: s, .. } => {
            buf.extend_from_slice(&s.ticks.to_le_bytes());
            for v in [s.lateness_p99_us, s.lateness_p999_us, s.lateness_max_us] {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            for v in [
                s.missed_deadlines,
                s.clamped,
                s.slew_limited,
                s.missing_readings,
                s.qp_fallbacks,
                s.samples_dropped,
            ] {
                buf.extend_from_slice(&v.to_le_bytes());
            }
        }
        LiveFrame::End { status, .. } => {
            // Fits: the body, and so the text, fits u32.
            buf.extend_from_slice(&(status.len() as u32).to_le_bytes());
            buf.extend_from_slice(status.as_bytes());
        }
    }
}

/// Reads fields in order, each checked against the end of the frame.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], LiveDecodeError> {
        let end = self.pos.checked_add(N);
        match end.and_then(|end| self.bytes.get(self.pos..end)) {
            Some(s) => {
                let mut a = [0u8; N];
                a.copy_from_slice(s);
                self.pos += N;
                Ok(a)
            }
            None => Err(LiveDecodeError::Truncated {
                field,
                offset: self.pos,
                needed: N,
                len: self.bytes.len(),
            }),
        }
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, LiveDecodeError> {
        Ok(self.take::<1>(field)?[0])
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, LiveDecodeError> {
        self.take(field).map(u32::from_le_bytes)
    }

    fn u64(&mut self, field: &'static str) -> Result<u64, LiveDecodeError> {
        self.take(field).map(u64::from_le_bytes)
    }

    fn i64(&mut self, field: &'static str) -> Result<i64, LiveDecodeError> {
        self.take(field).map(i64::from_le_bytes)
    }

    fn f64(&mut self, field: &'static str) -> Result<f64, LiveDecodeError> {
        self.take(field).map(f64::from_le_bytes)
    }

    fn mmm(&mut self, field: &'static str) -> Result<Mmm, LiveDecodeError> {
        Ok(Mmm {
            min: self.f64(field)?,
            max: self.f64(field)?,
            mean: self.f64(field)?,
        })
    }

    fn rest(&self) -> &'a [u8] {
        self.bytes.get(self.pos..).unwrap_or_default()
    }
}

/// Decodes one frame; refuses (never panics on) anything that is not exactly one
/// well-formed frame of this version.
///
/// Reserved bytes are ignored. A frame of an unknown kind is refused with
/// [`LiveDecodeError::UnknownKind`], which carries its number and run.
pub fn decode(bytes: &[u8]) -> Result<LiveFrame, LiveDecodeError> {
    let mut r = Reader { bytes, pos: 0 };
    let magic = r.take::<4>("magic")?;
    if magic != MAGIC {
        return Err(LiveDecodeError::Magic { found: magic });
    }
    let version = r.u8("version")?;
    if version != LIVE_FORMAT_VERSION {
        return Err(LiveDecodeError::Version { found: version });
    }
    let frame_kind = r.u8("kind")?;
    r.take::<2>("reserved")?;
    let seq = r.u32("seq")?;
    let declared = r.u32("body_len")?;
    let run_id = r.i64("run_id")?;
    let body_len = bytes.len() - HEADER_LEN;
    match body_len.cmp(&(declared as usize)) {
        std::cmp::Ordering::Less => {
            return Err(LiveDecodeError::Truncated {
                field: "body",
                offset: HEADER_LEN,
                needed: declared as usize,
                len: bytes.len(),
            });
        }
        std::cmp::Ordering::Greater => {
            return Err(LiveDecodeError::TrailingBytes {
                declared,
                extra: body_len - declared as usize,
            });
        }
        std::cmp::Ordering::Equal => {}
    }
    match frame_kind {
        kind::BUCKETS => {
            let sample_rate_hz = r.f64("sample_rate_hz")?;
            let count_at = r.pos;
            let count = r.u32("bucket_count")?;
            r.take::<4>("reserved")?;
            let expected = BUCKETS_HEAD_LEN as u64 + BUCKET_LEN as u64 * u64::from(count);
            if expected != body_len as u64 {
                return Err(LiveDecodeError::Count {
                    field: "bucket_count",
                    offset: count_at,
                    count,
                    expected,
                    body_len,
                });
            }
            let mut buckets = Vec::with_capacity(count as usize);
            for _ in 0..count {
                let k0 = r.u64("k0")?;
                let n = r.u32("n")?;
                let flags = r.u8("flags")?;
                r.take::<3>("reserved")?;
                buckets.push(LiveBucket {
                    k0,
                    n,
                    flags,
                    r: r.mmm("r")?,
                    y: r.mmm("y")?,
                    u_v: r.mmm("u_v")?,
                    e: r.mmm("e")?,
                });
            }
            Ok(LiveFrame::Buckets {
                seq,
                run_id,
                sample_rate_hz,
                buckets,
            })
        }
        kind::STATUS => {
            if body_len != STATUS_LEN {
                return Err(LiveDecodeError::BodySize {
                    kind: frame_kind,
                    expected: STATUS_LEN,
                    body_len,
                });
            }
            let status = LiveStatus {
                ticks: r.u64("ticks")?,
                lateness_p99_us: r.f64("lateness_p99_us")?,
                lateness_p999_us: r.f64("lateness_p999_us")?,
                lateness_max_us: r.f64("lateness_max_us")?,
                missed_deadlines: r.u64("missed_deadlines")?,
                clamped: r.u64("clamped")?,
                slew_limited: r.u64("slew_limited")?,
                missing_readings: r.u64("missing_readings")?,
                qp_fallbacks: r.u64("qp_fallbacks")?,
                samples_dropped: r.u64("samples_dropped")?,
            };
            Ok(LiveFrame::Status {
                seq,
                run_id,
                status,
            })
        }
        kind::END => {
            let len_at = r.pos;
            let len = r.u32("status_len")?;
            let expected = END_HEAD_LEN as u64 + u64::from(len);
            if expected != body_len as u64 {
                return Err(LiveDecodeError::Count {
                    field: "status_len",
                    offset: len_at,
                    count: len,
                    expected,
                    body_len,
                });
            }
            let text_at = r.pos;
            let status = std::str::from_utf8(r.rest()).map_err(|e| LiveDecodeError::Utf8 {
                field: "status",
                offset: text_at + e.valid_up_to(),
            })?;
            Ok(LiveFrame::End {
                seq,
                run_id,
                status: status.to_owned(),
            })
        }
        other => Err(LiveDecodeError::UnknownKind {
            kind: other,
            seq,
            run_id,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_match_the_layout() {
        let f = LiveFrame::Buckets {
            seq: 0,
            run_id: 1,
            sample_rate_hz: 20_000.0,
            buckets: vec![LiveBucket::default(); 3],
        };
        assert_eq!(
            encode(&f).len(),
            HEADER_LEN + BUCKETS_HEAD_LEN + 3 * BUCKET_LEN
        );
        let s = LiveFrame::Status {
            seq: 1,
            run_id: 1,
            status: LiveStatus::default(),
        };
        assert_eq!(encode(&s).len(), HEADER_LEN + STATUS_LEN);
        assert_eq!(encoded_len(&s), HEADER_LEN + STATUS_LEN);
    }

    #[test]
    fn encode_into_appends() {
        let f = LiveFrame::End {
            seq: 2,
            run_id: 3,
            status: "completed".into(),
        };
        let mut buf = vec![0xAA];
        encode_into(&f, &mut buf);
        assert_eq!(buf[0], 0xAA);
        assert_eq!(&buf[1..], encode(&f).as_slice());
    }

    #[test]
    fn gaps_are_counted_across_a_wrap() {
        assert_eq!(dropped_between(4, 5), 0);
        assert_eq!(dropped_between(4, 9), 4);
        assert_eq!(dropped_between(u32::MAX, 0), 0);
        assert_eq!(dropped_between(u32::MAX - 1, 2), 3);
    }
}
