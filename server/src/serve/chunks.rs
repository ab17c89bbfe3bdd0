//! A run's samples as stored in `run_chunks.data`: `n` records of k (u64), r, u_v,
//! y (f64) and flags (u8), little-endian, [`RECORD_BYTES`] each.

use realtime::Sample;

/// Bytes per sample record.
pub const RECORD_BYTES: usize = 8 + 8 + 8 + 8 + 1;

/// Appends the samples' records to `out`.
pub fn encode(samples: &[Sample], out: &mut Vec<u8>) {
    out.reserve(samples.len() * RECORD_BYTES);
    for s in samples {
        out.extend_from_slice(&s.k.to_le_bytes());
        out.extend_from_slice(&s.r.to_le_bytes());
        out.extend_from_slice(&s.u_v.to_le_bytes());
        out.extend_from_slice(&s.y.to_le_bytes());
        out.push(s.flags);
    }
}

/// Appends the samples of a chunk to `out`; `None` when its length is not whole records.
pub fn decode(data: &[u8], out: &mut Vec<Sample>) -> Option<()> {
    if !data.len().is_multiple_of(RECORD_BYTES) {
        return None;
    }
    let f = |b: &[u8]| f64::from_le_bytes(b.try_into().expect("8 bytes"));
    for rec in data.chunks_exact(RECORD_BYTES) {
        out.push(Sample {
            k: u64::from_le_bytes(rec[0..8].try_into().expect("8 bytes")),
            r: f(&rec[8..16]),
            u_v: f(&rec[16..24]),
            y: f(&rec[24..32]),
            flags: rec[32],
        });
    }
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_come_back_bit_for_bit() {
        let samples: Vec<Sample> = (0..5)
            .map(|k| Sample {
                k: k as u64 + 7,
                r: 0.1 * k as f64,
                u_v: -1.0 / 3.0 * k as f64,
                y: f64::MIN_POSITIVE * k as f64,
                flags: k as u8,
            })
            .collect();
        let mut bytes = Vec::new();
        encode(&samples, &mut bytes);
        assert_eq!(bytes.len(), 5 * RECORD_BYTES);
        let mut back = Vec::new();
        decode(&bytes, &mut back).unwrap();
        assert_eq!(back, samples);
        assert!(decode(&bytes[1..], &mut back).is_none());
    }
}
