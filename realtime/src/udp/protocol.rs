//! The piezolab UDP lockstep protocol, version 2 (`docs/daq-udp.md`): the byte layout
//! of every datagram, encoded into and decoded from fixed buffers without allocating.
//!
//! Every datagram is little-endian and starts with the same 8-byte header: magic
//! `"PZ"`, the version, the message type, 16 bits of flags and the 16-bit session of
//! the run; then the sequence number (u64) and one value (f64); the device's messages
//! add the device's time (u64, ns), and `START` adds the device's watchdog (u64, ns)
//! and the safe output (f64, V). A datagram of any other size, magic, version or type,
//! or with a non-finite value or a zero watchdog, is refused with a [`DecodeError`].

use thiserror::Error;

/// The first two bytes of every datagram, `"PZ"`.
pub const MAGIC: [u8; 2] = *b"PZ";

/// The protocol version this codec speaks.
pub const VERSION: u8 = 2;

/// Size of the host → device datagrams `COMMAND` and `STOP`, bytes.
pub const HOST_LEN: usize = 24;

/// Size of a device → host datagram (`READY`, `REPLY`), bytes.
pub const DEVICE_LEN: usize = 32;

/// Size of `START` (host → device), bytes.
pub const START_LEN: usize = 40;

/// The largest datagram of the protocol, bytes.
pub const MAX_LEN: usize = START_LEN;

/// Reply flag: the device clamped the command to its output range.
pub const FLAG_CLAMPED: u16 = 1;

/// Message type codes (byte 3).
pub mod kind {
    /// Host → device: reset, then answer with `READY` carrying y(0).
    pub const START: u8 = 1;
    /// Device → host: the answer to `START`, with y(0).
    pub const READY: u8 = 2;
    /// Host → device: the command u(k) of tick k.
    pub const COMMAND: u8 = 3;
    /// Device → host: the answer to `COMMAND` k, with y(k+1).
    pub const REPLY: u8 = 4;
    /// Host → device: go to the safe output; the run is over.
    pub const STOP: u8 = 5;
}

/// One datagram of the protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// Host → device: reset the stage, put the output at `u_safe_v` and report y(0);
    /// opens the run `session`.
    Start {
        /// The run's identifier, echoed by every device message of the run.
        session: u16,
        /// The loop's sample time, s (finite, > 0).
        ts_s: f64,
        /// The device's watchdog, ns (> 0): once a `COMMAND` of the run has arrived,
        /// this long without another one sends the output to `u_safe_v`.
        watchdog_ns: u64,
        /// The safe output, V (finite): where the output rests before the first
        /// command and where the watchdog puts it.
        u_safe_v: f64,
    },
    /// Device → host: the reading y(0) before any command.
    Ready {
        /// The session of the `START` it answers.
        session: u16,
        /// Device flags (none defined for `READY` in version 2).
        flags: u16,
        /// y(0), in the model's output unit.
        y: f64,
        /// The device's clock when y was sampled, ns.
        device_time_ns: u64,
    },
    /// Host → device: apply `u_v` as the command of tick `seq`.
    Command {
        /// The run's session.
        session: u16,
        /// The tick k.
        seq: u64,
        /// u(k), V (finite).
        u_v: f64,
    },
    /// Device → host: the reading after command `seq`, i.e. y(seq + 1).
    Reply {
        /// The run's session.
        session: u16,
        /// [`FLAG_CLAMPED`] if the device clamped the command; other bits reserved.
        flags: u16,
        /// The command this answers (k).
        seq: u64,
        /// y(k+1), in the model's output unit.
        y: f64,
        /// The device's clock when y was sampled, ns.
        device_time_ns: u64,
    },
    /// Host → device: drive the output to `u_safe_v`; the run is over.
    Stop {
        /// The run's session.
        session: u16,
        /// The number of commands the host sent (the next tick).
        seq: u64,
        /// The safe output, V (finite).
        u_safe_v: f64,
    },
}

/// Why a datagram was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// Shorter than the header.
    #[error("datagram of {0} bytes is too short (allowed: 24, 32 or 40 bytes)")]
    TooShort(usize),
    /// The first two bytes are not `"PZ"`.
    #[error("magic {0:#04x} {1:#04x} is not allowed (allowed: 0x50 0x5a, \"PZ\")")]
    Magic(u8, u8),
    /// A version this codec does not speak.
    #[error("version {0} is not allowed (allowed: 2)")]
    Version(u8),
    /// A type code outside 1..=5.
    #[error("message type {0} is not allowed (allowed: 1..=5)")]
    Type(u8),
    /// The size does not match the type.
    #[error("type {kind}: {len} bytes is not allowed (allowed: {expected})")]
    Length {
        /// The type code.
        kind: u8,
        /// The datagram's size.
        len: usize,
        /// The type's size.
        expected: usize,
    },
    /// A value that must be finite is not (or a sample time that must be > 0 is not).
    #[error("field `{0}`: not a finite number (allowed: finite{1})")]
    Value(&'static str, &'static str),
    /// `START` with a sequence number other than 0.
    #[error("field `seq` of START: {0} is not allowed (allowed: 0)")]
    StartSeq(u64),
    /// `START` with a zero watchdog (a device could never keep its output).
    #[error("field `watchdog_ns` of START: 0 is not allowed (allowed: 1..=18446744073709551615)")]
    Watchdog,
}

fn header(buf: &mut [u8; MAX_LEN], kind: u8, flags: u16, session: u16) {
    buf[0..2].copy_from_slice(&MAGIC);
    buf[2] = VERSION;
    buf[3] = kind;
    buf[4..6].copy_from_slice(&flags.to_le_bytes());
    buf[6..8].copy_from_slice(&session.to_le_bytes());
}

fn body(buf: &mut [u8; MAX_LEN], seq: u64, value: f64) {
    buf[8..16].copy_from_slice(&seq.to_le_bytes());
    buf[16..24].copy_from_slice(&value.to_le_bytes());
}

/// Writes `msg` into `buf` and returns its length (24, 32 or 40 bytes).
///
/// Values are written as given; a receiver refuses non-finite ones.
pub fn encode(msg: &Message, buf: &mut [u8; MAX_LEN]) -> usize {
    match *msg {
        Message::Start {
            session,
            ts_s,
            watchdog_ns,
            u_safe_v,
        } => {
            header(buf, kind::START, 0, session);
            body(buf, 0, ts_s);
            buf[24..32].copy_from_slice(&watchdog_ns.to_le_bytes());
            buf[32..40].copy_from_slice(&u_safe_v.to_le_bytes());
            START_LEN
        }
        Message::Ready {
            session,
            flags,
            y,
            device_time_ns,
        } => {
            header(buf, kind::READY, flags, session);
            body(buf, 0, y);
            buf[24..32].copy_from_slice(&device_time_ns.to_le_bytes());
            DEVICE_LEN
        }
        Message::Command { session, seq, u_v } => {
            header(buf, kind::COMMAND, 0, session);
            body(buf, seq, u_v);
            HOST_LEN
        }
        Message::Reply {
            session,
            flags,
            seq,
            y,
            device_time_ns,
        } => {
            header(buf, kind::REPLY, flags, session);
            body(buf, seq, y);
            buf[24..32].copy_from_slice(&device_time_ns.to_le_bytes());
            DEVICE_LEN
        }
        Message::Stop {
            session,
            seq,
            u_safe_v,
        } => {
            header(buf, kind::STOP, 0, session);
            body(buf, seq, u_safe_v);
            HOST_LEN
        }
    }
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

fn u64_at(b: &[u8], i: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[i..i + 8]);
    u64::from_le_bytes(a)
}

fn finite(field: &'static str, v: f64) -> Result<f64, DecodeError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DecodeError::Value(field, ""))
    }
}

/// The body of a `START` (its size already checked).
fn start(bytes: &[u8], session: u16, seq: u64, ts_s: f64) -> Result<Message, DecodeError> {
    if seq != 0 {
        return Err(DecodeError::StartSeq(seq));
    }
    if !(ts_s.is_finite() && ts_s > 0.0) {
        return Err(DecodeError::Value("ts_s", " and > 0"));
    }
    let watchdog_ns = u64_at(bytes, 24);
    if watchdog_ns == 0 {
        return Err(DecodeError::Watchdog);
    }
    Ok(Message::Start {
        session,
        ts_s,
        watchdog_ns,
        u_safe_v: finite("u_safe_v", f64::from_bits(u64_at(bytes, 32)))?,
    })
}

/// Reads one datagram; every malformed case is an error, none panics.
pub fn decode(bytes: &[u8]) -> Result<Message, DecodeError> {
    if bytes.len() < 8 {
        return Err(DecodeError::TooShort(bytes.len()));
    }
    if bytes[0..2] != MAGIC {
        return Err(DecodeError::Magic(bytes[0], bytes[1]));
    }
    if bytes[2] != VERSION {
        return Err(DecodeError::Version(bytes[2]));
    }
    let kind = bytes[3];
    let expected = match kind {
        kind::START => START_LEN,
        kind::COMMAND | kind::STOP => HOST_LEN,
        kind::READY | kind::REPLY => DEVICE_LEN,
        other => return Err(DecodeError::Type(other)),
    };
    if bytes.len() != expected {
        return Err(DecodeError::Length {
            kind,
            len: bytes.len(),
            expected,
        });
    }
    let flags = u16_at(bytes, 4);
    let session = u16_at(bytes, 6);
    let seq = u64_at(bytes, 8);
    let value = f64::from_bits(u64_at(bytes, 16));
    Ok(match kind {
        kind::START => start(bytes, session, seq, value)?,
        kind::READY => Message::Ready {
            session,
            flags,
            y: finite("y", value)?,
            device_time_ns: u64_at(bytes, 24),
        },
        kind::COMMAND => Message::Command {
            session,
            seq,
            u_v: finite("u_v", value)?,
        },
        kind::REPLY => Message::Reply {
            session,
            flags,
            seq,
            y: finite("y", value)?,
            device_time_ns: u64_at(bytes, 24),
        },
        _ => Message::Stop {
            session,
            seq,
            u_safe_v: finite("u_safe_v", value)?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses "50 5A 02 …" as in docs/daq-udp.md.
    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    /// The worked examples of docs/daq-udp.md, byte for byte.
    const DOC_START: &str = "50 5A 02 01 00 00 07 00 00 00 00 00 00 00 00 00 2D 43 1C EB E2 36 0A 3F 40 42 0F 00 00 00 00 00 00 00 00 00 00 00 F8 3F";
    const DOC_READY: &str = "50 5A 02 02 00 00 07 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 D0 3F DC 05 00 00 00 00 00 00";
    const DOC_COMMAND: &str =
        "50 5A 02 03 00 00 07 00 2A 00 00 00 00 00 00 00 00 00 00 00 00 00 04 40";
    const DOC_REPLY: &str = "50 5A 02 04 01 00 07 00 2A 00 00 00 00 00 00 00 00 00 00 00 00 80 29 40 20 0B 20 00 00 00 00 00";
    const DOC_STOP: &str =
        "50 5A 02 05 00 00 07 00 B8 0B 00 00 00 00 00 00 00 00 00 00 00 00 F8 3F";

    fn doc_examples() -> [(&'static str, Message); 5] {
        [
            (
                DOC_START,
                Message::Start {
                    session: 7,
                    ts_s: 5e-5,
                    watchdog_ns: 1_000_000,
                    u_safe_v: 1.5,
                },
            ),
            (
                DOC_READY,
                Message::Ready {
                    session: 7,
                    flags: 0,
                    y: 0.25,
                    device_time_ns: 1500,
                },
            ),
            (
                DOC_COMMAND,
                Message::Command {
                    session: 7,
                    seq: 42,
                    u_v: 2.5,
                },
            ),
            (
                DOC_REPLY,
                Message::Reply {
                    session: 7,
                    flags: FLAG_CLAMPED,
                    seq: 42,
                    y: 12.75,
                    device_time_ns: 2_100_000,
                },
            ),
            (
                DOC_STOP,
                Message::Stop {
                    session: 7,
                    seq: 3000,
                    u_safe_v: 1.5,
                },
            ),
        ]
    }

    #[test]
    fn the_documented_examples_decode_as_the_doc_says_and_encode_back() {
        let doc = include_str!("../../../docs/daq-udp.md");
        for (text, msg) in doc_examples() {
            assert!(doc.contains(text), "docs/daq-udp.md lacks `{text}`");
            let bytes = hex(text);
            assert_eq!(decode(&bytes), Ok(msg));
            let mut buf = [0u8; MAX_LEN];
            let n = encode(&msg, &mut buf);
            assert_eq!(&buf[..n], &bytes[..]);
        }
    }

    #[test]
    fn every_message_round_trips_bit_for_bit() {
        let values = [
            0.0,
            -0.0,
            1.0 / 3.0,
            -1e300,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
        ];
        let mut buf = [0u8; MAX_LEN];
        for &v in &values {
            for (session, seq, flags) in [(0u16, 0u64, 0u16), (u16::MAX, u64::MAX, u16::MAX)] {
                let mut msgs = vec![
                    Message::Ready {
                        session,
                        flags,
                        y: v,
                        device_time_ns: seq,
                    },
                    Message::Command {
                        session,
                        seq,
                        u_v: v,
                    },
                    Message::Reply {
                        session,
                        flags,
                        seq,
                        y: v,
                        device_time_ns: !seq,
                    },
                    Message::Stop {
                        session,
                        seq,
                        u_safe_v: v,
                    },
                ];
                msgs.push(Message::Start {
                    session,
                    ts_s: if v > 0.0 { v } else { 1e-4 },
                    watchdog_ns: seq.max(1),
                    u_safe_v: v,
                });
                for m in msgs {
                    let n = encode(&m, &mut buf);
                    let back = decode(&buf[..n]).unwrap();
                    assert_eq!(back, m);
                    // Bit for bit, including the sign of zero.
                    let bits = |m: &Message| match *m {
                        Message::Ready { y, .. } | Message::Reply { y, .. } => y.to_bits(),
                        Message::Command { u_v, .. } => u_v.to_bits(),
                        Message::Stop { u_safe_v, .. } => u_safe_v.to_bits(),
                        Message::Start { ts_s, u_safe_v, .. } => {
                            ts_s.to_bits() ^ u_safe_v.to_bits().rotate_left(1)
                        }
                    };
                    assert_eq!(bits(&back), bits(&m));
                }
            }
        }
    }

    #[test]
    fn every_malformed_datagram_is_refused() {
        let command = hex(DOC_COMMAND);
        let reply = hex(DOC_REPLY);
        let with = |base: &[u8], i: usize, b: u8| {
            let mut v = base.to_vec();
            v[i] = b;
            v
        };
        let with_value_at = |base: &[u8], at: usize, v: u64| {
            let mut out = base.to_vec();
            out[at..at + 8].copy_from_slice(&v.to_le_bytes());
            out
        };
        let with_value = |base: &[u8], v: f64| with_value_at(base, 16, v.to_bits());
        let start = hex(DOC_START);
        let cases: Vec<(Vec<u8>, DecodeError)> = vec![
            (vec![], DecodeError::TooShort(0)),
            (command[..7].to_vec(), DecodeError::TooShort(7)),
            (with(&command, 0, b'X'), DecodeError::Magic(b'X', b'Z')),
            (with(&command, 1, 0), DecodeError::Magic(b'P', 0)),
            (with(&command, 2, 1), DecodeError::Version(1)),
            (with(&command, 2, 3), DecodeError::Version(3)),
            (with(&command, 2, 0), DecodeError::Version(0)),
            // A version-1 START (24 bytes, version byte 1) is refused by its version.
            (with(&start, 2, 1)[..24].to_vec(), DecodeError::Version(1)),
            (with(&command, 3, 0), DecodeError::Type(0)),
            (with(&command, 3, 6), DecodeError::Type(6)),
            (with(&command, 3, 255), DecodeError::Type(255)),
            (
                command[..23].to_vec(),
                DecodeError::Length {
                    kind: kind::COMMAND,
                    len: 23,
                    expected: 24,
                },
            ),
            (
                [&command[..], &[0]].concat(),
                DecodeError::Length {
                    kind: kind::COMMAND,
                    len: 25,
                    expected: 24,
                },
            ),
            // A reply-sized command and a command-sized reply.
            (
                [&command[..], &[0; 8]].concat(),
                DecodeError::Length {
                    kind: kind::COMMAND,
                    len: 32,
                    expected: 24,
                },
            ),
            (
                reply[..24].to_vec(),
                DecodeError::Length {
                    kind: kind::REPLY,
                    len: 24,
                    expected: 32,
                },
            ),
            // A START of version 1's size, and one of a reply's size.
            (
                start[..24].to_vec(),
                DecodeError::Length {
                    kind: kind::START,
                    len: 24,
                    expected: 40,
                },
            ),
            (
                start[..32].to_vec(),
                DecodeError::Length {
                    kind: kind::START,
                    len: 32,
                    expected: 40,
                },
            ),
            (
                [&start[..], &[0]].concat(),
                DecodeError::Length {
                    kind: kind::START,
                    len: 41,
                    expected: 40,
                },
            ),
            (
                with_value(&command, f64::NAN),
                DecodeError::Value("u_v", ""),
            ),
            (
                with_value(&command, f64::INFINITY),
                DecodeError::Value("u_v", ""),
            ),
            (
                with_value(&reply, f64::NEG_INFINITY),
                DecodeError::Value("y", ""),
            ),
            (
                with_value(&hex(DOC_READY), f64::NAN),
                DecodeError::Value("y", ""),
            ),
            (
                with_value(&hex(DOC_STOP), f64::NAN),
                DecodeError::Value("u_safe_v", ""),
            ),
            (
                with_value(&start, 0.0),
                DecodeError::Value("ts_s", " and > 0"),
            ),
            (
                with_value(&start, -5e-5),
                DecodeError::Value("ts_s", " and > 0"),
            ),
            (
                with_value(&start, f64::NAN),
                DecodeError::Value("ts_s", " and > 0"),
            ),
            (with(&start, 8, 1), DecodeError::StartSeq(1)),
            (with_value_at(&start, 24, 0), DecodeError::Watchdog),
            (
                with_value_at(&start, 32, f64::NAN.to_bits()),
                DecodeError::Value("u_safe_v", ""),
            ),
            (
                with_value_at(&start, 32, f64::NEG_INFINITY.to_bits()),
                DecodeError::Value("u_safe_v", ""),
            ),
        ];
        for (bytes, err) in cases {
            assert_eq!(decode(&bytes), Err(err), "{bytes:02x?}");
            // Every error says what is allowed.
            assert!(err.to_string().contains("allowed"), "{err}");
        }
        // Unknown flag bits are reserved, not errors; any watchdog above zero is one.
        assert!(decode(&with(&reply, 5, 0x80)).is_ok());
        for w in [1, u64::MAX] {
            assert!(decode(&with_value_at(&start, 24, w)).is_ok());
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic() {
        // A deterministic sweep over sizes and contents (a small LCG).
        let mut x: u64 = 1;
        let mut buf = [0u8; 48];
        for len in 0..=48 {
            for _ in 0..2000 {
                for b in buf.iter_mut() {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    *b = (x >> 56) as u8;
                }
                // Half of the cases with a valid header, so the bodies are reached.
                if x & 1 == 0 && len >= 4 {
                    buf[0..3].copy_from_slice(&[b'P', b'Z', VERSION]);
                    buf[3] = (x >> 8) as u8 % 6;
                }
                let _ = decode(&buf[..len]);
            }
        }
    }
}
