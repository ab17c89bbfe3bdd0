//! The live frame codec: the worked examples of `docs/live-frames.md` byte for byte,
//! every refusal with its field and offset, and random frames and bytes.

use api::live::{
    BUCKET_LEN, HEADER_LEN, LIVE_FORMAT_VERSION, LiveBucket, LiveDecodeError, LiveFrame,
    LiveStatus, MAGIC, Mmm, bucket_flags, decode, dropped_between, encode, encode_into, kind,
};
use proptest::prelude::*;

const DOC: &str = include_str!("../../../docs/live-frames.md");

/// The bytes of the hex block after `<!-- live-example: NAME -->` in the document.
fn doc_example(name: &str) -> Vec<u8> {
    let marker = format!("<!-- live-example: {name} -->");
    let at = DOC
        .find(&marker)
        .unwrap_or_else(|| panic!("no {marker} in the document"));
    let rest = &DOC[at + marker.len()..];
    let open = rest
        .find("```text\n")
        .expect("a text block after the marker")
        + 8;
    let close = rest[open..].find("```").expect("the block's end") + open;
    rest[open..close]
        .split_whitespace()
        .map(|h| u8::from_str_radix(h, 16).unwrap_or_else(|_| panic!("{h} is not a hex byte")))
        .collect()
}

fn mmm(min: f64, max: f64, mean: f64) -> Mmm {
    Mmm { min, max, mean }
}

fn example_end() -> LiveFrame {
    LiveFrame::End {
        seq: 7,
        run_id: 42,
        status: "completed".into(),
    }
}

fn example_status() -> LiveFrame {
    LiveFrame::Status {
        seq: 3,
        run_id: 42,
        status: LiveStatus {
            ticks: 20_000,
            lateness_p99_us: 12.5,
            lateness_p999_us: 31.25,
            lateness_max_us: 80.0,
            missed_deadlines: 0,
            clamped: 2,
            slew_limited: 1,
            missing_readings: 0,
            qp_fallbacks: 0,
            samples_dropped: 0,
        },
    }
}

fn example_buckets() -> LiveFrame {
    LiveFrame::Buckets {
        seq: 0,
        run_id: 42,
        sample_rate_hz: 20_000.0,
        buckets: vec![LiveBucket {
            k0: 100,
            n: 20,
            flags: bucket_flags::CLAMPED,
            r: mmm(0.5, 1.5, 1.0),
            y: mmm(0.25, 1.25, 0.75),
            u_v: mmm(1.0, 3.0, 2.0),
            e: mmm(0.125, 0.375, 0.25),
        }],
    }
}

#[test]
fn the_documents_examples_are_the_codecs_bytes() {
    for (name, frame, len) in [
        ("end", example_end(), 37),
        ("status", example_status(), 104),
        ("buckets", example_buckets(), 152),
    ] {
        let bytes = doc_example(name);
        assert_eq!(bytes.len(), len, "{name}");
        assert_eq!(encode(&frame), bytes, "{name}");
        assert_eq!(decode(&bytes), Ok(frame), "{name}");
    }
}

#[test]
fn the_header_is_as_documented() {
    let bytes = encode(&example_end());
    assert_eq!(bytes[0..4], MAGIC);
    assert_eq!(bytes[4], LIVE_FORMAT_VERSION);
    assert_eq!(bytes[5], kind::END);
    assert!(DOC.contains(&format!("format version {LIVE_FORMAT_VERSION}")));
}

#[test]
fn nan_payloads_and_signed_zeros_keep_their_bits() {
    let odd = f64::from_bits(0x7FF8_0000_DEAD_BEEF);
    let frame = LiveFrame::Buckets {
        seq: 1,
        run_id: -5,
        sample_rate_hz: f64::NAN,
        buckets: vec![LiveBucket {
            r: mmm(odd, -0.0, f64::NEG_INFINITY),
            ..LiveBucket::default()
        }],
    };
    let bytes = encode(&frame);
    let LiveFrame::Buckets {
        sample_rate_hz,
        buckets,
        ..
    } = decode(&bytes).expect("decodes")
    else {
        panic!("not a buckets frame")
    };
    assert_eq!(sample_rate_hz.to_bits(), f64::NAN.to_bits());
    assert_eq!(buckets[0].r.min.to_bits(), odd.to_bits());
    assert_eq!(buckets[0].r.max.to_bits(), (-0.0f64).to_bits());
    assert_eq!(buckets[0].r.mean, f64::NEG_INFINITY);
}

#[test]
fn reserved_bytes_are_ignored() {
    let mut bytes = encode(&example_buckets());
    for i in [6, 7, 36, 37, 38, 39, 40 + 13, 40 + 14, 40 + 15] {
        bytes[i] = 0xFF;
    }
    assert_eq!(decode(&bytes), Ok(example_buckets()));
}

#[test]
fn refusals_name_the_field_and_offset() {
    use LiveDecodeError as E;
    let end = encode(&example_end());

    assert_eq!(
        decode(&[]),
        Err(E::Truncated {
            field: "magic",
            offset: 0,
            needed: 4,
            len: 0
        })
    );
    assert_eq!(
        decode(&end[..14]),
        Err(E::Truncated {
            field: "body_len",
            offset: 12,
            needed: 4,
            len: 14
        })
    );
    assert_eq!(
        decode(&end[..30]),
        Err(E::Truncated {
            field: "body",
            offset: HEADER_LEN,
            needed: 13,
            len: 30
        })
    );

    let mut b = end.clone();
    b[0] = b'X';
    assert_eq!(decode(&b), Err(E::Magic { found: *b"XZLV" }));

    let mut b = end.clone();
    b[4] = 2;
    assert_eq!(decode(&b), Err(E::Version { found: 2 }));

    let mut b = end.clone();
    b[5] = 9;
    assert_eq!(
        decode(&b),
        Err(E::UnknownKind {
            kind: 9,
            seq: 7,
            run_id: 42
        })
    );

    let mut b = end.clone();
    b.push(0);
    assert_eq!(
        decode(&b),
        Err(E::TrailingBytes {
            declared: 13,
            extra: 1
        })
    );

    // An END whose text length disagrees with body_len.
    let mut b = end.clone();
    b[24] = 10;
    assert_eq!(
        decode(&b),
        Err(E::Count {
            field: "status_len",
            offset: 24,
            count: 10,
            expected: 14,
            body_len: 13
        })
    );

    // Invalid UTF-8 at the third byte of the text.
    let mut b = end.clone();
    b[28 + 2] = 0xFF;
    assert_eq!(
        decode(&b),
        Err(E::Utf8 {
            field: "status",
            offset: 30
        })
    );

    // A BUCKETS frame claiming two buckets but carrying one.
    let mut b = encode(&example_buckets());
    b[32] = 2;
    assert_eq!(
        decode(&b),
        Err(E::Count {
            field: "bucket_count",
            offset: 32,
            count: 2,
            expected: 16 + 2 * BUCKET_LEN as u64,
            body_len: 16 + BUCKET_LEN
        })
    );

    // A BUCKETS frame whose body is too short for its own head.
    let mut b = encode(&example_buckets());
    b.truncate(HEADER_LEN + 10);
    b[12..16].copy_from_slice(&10u32.to_le_bytes());
    assert_eq!(
        decode(&b),
        Err(E::Truncated {
            field: "bucket_count",
            offset: 32,
            needed: 4,
            len: HEADER_LEN + 10
        })
    );

    // A STATUS frame one byte short, with a consistent body_len.
    let mut b = encode(&example_status());
    b.pop();
    b[12..16].copy_from_slice(&79u32.to_le_bytes());
    assert_eq!(
        decode(&b),
        Err(E::BodySize {
            kind: kind::STATUS,
            expected: 80,
            body_len: 79
        })
    );
}

#[test]
fn errors_read_as_sentences() {
    let e = decode(b"PZLV\x02").unwrap_err();
    assert_eq!(
        e.to_string(),
        "field `version` at byte 4: 2 is not supported (supported: 1)"
    );
    let e = decode(b"PZ").unwrap_err();
    assert_eq!(
        e.to_string(),
        "field `magic` at byte 0: needs 4 bytes, the frame ends after 2 bytes"
    );
}

#[test]
fn frames_append_to_a_reused_buffer() {
    let mut buf = Vec::new();
    encode_into(&example_end(), &mut buf);
    let first = buf.len();
    encode_into(&example_status(), &mut buf);
    assert_eq!(decode(&buf[..first]), Ok(example_end()));
    assert_eq!(decode(&buf[first..]), Ok(example_status()));
}

#[test]
fn a_client_counts_the_frames_it_missed() {
    let received = [0u32, 1, 2, 5, 6, 10];
    let missed: u32 = received
        .windows(2)
        .map(|w| dropped_between(w[0], w[1]))
        .sum();
    assert_eq!(missed, 2 + 3);
}

fn float() -> impl Strategy<Value = f64> {
    use proptest::num::f64::{INFINITE, NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
    POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO | INFINITE
}

fn mmm_strategy() -> impl Strategy<Value = Mmm> {
    (float(), float(), float()).prop_map(|(min, max, mean)| Mmm { min, max, mean })
}

fn bucket() -> impl Strategy<Value = LiveBucket> {
    (
        any::<u64>(),
        any::<u32>(),
        any::<u8>(),
        mmm_strategy(),
        mmm_strategy(),
        mmm_strategy(),
        mmm_strategy(),
    )
        .prop_map(|(k0, n, flags, r, y, u_v, e)| LiveBucket {
            k0,
            n,
            flags,
            r,
            y,
            u_v,
            e,
        })
}

fn status() -> impl Strategy<Value = LiveStatus> {
    (any::<u64>(), (float(), float(), float()), any::<[u64; 6]>()).prop_map(
        |(ticks, (p99, p999, max), c)| LiveStatus {
            ticks,
            lateness_p99_us: p99,
            lateness_p999_us: p999,
            lateness_max_us: max,
            missed_deadlines: c[0],
            clamped: c[1],
            slew_limited: c[2],
            missing_readings: c[3],
            qp_fallbacks: c[4],
            samples_dropped: c[5],
        },
    )
}

fn frame() -> impl Strategy<Value = LiveFrame> {
    prop_oneof![
        (
            any::<u32>(),
            any::<i64>(),
            float(),
            prop::collection::vec(bucket(), 0..6)
        )
            .prop_map(
                |(seq, run_id, sample_rate_hz, buckets)| LiveFrame::Buckets {
                    seq,
                    run_id,
                    sample_rate_hz,
                    buckets
                }
            ),
        (any::<u32>(), any::<i64>(), status()).prop_map(|(seq, run_id, status)| {
            LiveFrame::Status {
                seq,
                run_id,
                status,
            }
        }),
        (any::<u32>(), any::<i64>(), ".{0,40}").prop_map(|(seq, run_id, status)| {
            LiveFrame::End {
                seq,
                run_id,
                status,
            }
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let _ = decode(&bytes);
    }

    #[test]
    fn random_bytes_behind_a_valid_header_never_panic(
        kind in 0u8..6,
        declared in prop_oneof![0u32..400, any::<u32>()],
        body in prop::collection::vec(any::<u8>(), 0..400),
    ) {
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&[LIVE_FORMAT_VERSION, kind, 0, 0, 1, 0, 0, 0]);
        bytes.extend_from_slice(&declared.to_le_bytes());
        bytes.extend_from_slice(&9i64.to_le_bytes());
        bytes.extend_from_slice(&body);
        let _ = decode(&bytes);
    }

    #[test]
    fn encode_then_decode_is_the_identity(f in frame()) {
        let bytes = encode(&f);
        let back = decode(&bytes).expect("a frame the codec wrote decodes");
        prop_assert_eq!(&back, &f);
        prop_assert_eq!(encode(&back), bytes);
    }

    #[test]
    fn every_strict_prefix_and_extension_is_refused(f in frame(), extra in 1usize..4) {
        let bytes = encode(&f);
        for len in 0..bytes.len() {
            prop_assert!(decode(&bytes[..len]).is_err(), "prefix of {} bytes accepted", len);
        }
        let mut longer = bytes.clone();
        longer.extend(std::iter::repeat_n(0u8, extra));
        prop_assert!(decode(&longer).is_err());
    }

    #[test]
    fn corrupted_frames_never_panic(
        f in frame(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
    ) {
        let mut bytes = encode(&f);
        for (i, v) in edits {
            let at = i.index(bytes.len());
            bytes[at] = v;
        }
        let _ = decode(&bytes);
    }
}
