//! The `cross_coupling` candidate: the part of the residual that follows another
//! actuator's command. A multi-axis stage's coupling passes through the same
//! structure, so the path is built on the model's own poles: one second-order
//! section per complex pole pair of the dynamics, one first-order section per real
//! pole, and a static term, each numerator by least squares; the sections are summed
//! into one transfer function per channel.

use super::{Candidate, Ctx, Fitted};
use crate::diagnose::bounds::Check;
use crate::model::{ExtensionSpec, Model};

/// `a·b` for polynomials in descending powers.
fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

/// `a + b` for polynomials in descending powers.
fn add(a: &[f64], b: &[f64]) -> Vec<f64> {
    let n = a.len().max(b.len());
    let at = |p: &[f64], k: usize| {
        if k + p.len() >= n {
            p[k + p.len() - n]
        } else {
            0.0
        }
    };
    (0..n).map(|k| at(a, k) + at(b, k)).collect()
}

/// A section of the path: its denominator, and the numerators least squares spans.
type Section = (Vec<f64>, Vec<Vec<f64>>);

/// The continuous-time denominators of the model's poles (`s = ln z / T_s`), with the
/// numerators each one's least squares spans.
fn sections(model: &Model) -> Option<Vec<Section>> {
    let ts_s = 1.0 / model.sample_rate_hz();
    let mut out = vec![(vec![1.0], vec![vec![1.0]])];
    for z in model.dynamics().poles().ok()? {
        if z.im < 0.0 || z.norm() <= 0.0 || (z.im == 0.0 && z.re <= 0.0) {
            continue;
        }
        let s = z.ln() / ts_s;
        if z.im > 0.0 {
            out.push((
                vec![1.0, -2.0 * s.re, s.norm_sqr()],
                vec![vec![1.0, 0.0], vec![1.0]],
            ));
        } else {
            out.push((vec![1.0, -s.re], vec![vec![1.0]]));
        }
    }
    Some(out)
}

/// The best path from one of the other inputs not yet coupled.
pub(super) fn cross_coupling(x: &Ctx) -> Option<Fitted> {
    let taken: Vec<usize> = x
        .model
        .extensions()
        .cross_couplings
        .iter()
        .map(|c| c.channel)
        .collect();
    let secs = sections(x.model)?;
    (1..=x.data.others.len())
        .filter(|c| !taken.contains(c))
        .filter_map(|channel| channel_path(x, &secs, channel))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, f)| f)
}

/// The fitted path from `channel` and its fitting blocks' sum of squares.
fn channel_path(x: &Ctx, secs: &[Section], channel: usize) -> Option<(f64, Fitted)> {
    let mut bases = Vec::new();
    let mut terms = Vec::new();
    for (k, (den, nums)) in secs.iter().enumerate() {
        for num in nums {
            bases.push(x.basis(&ExtensionSpec::CrossCoupling {
                channel,
                num: num.clone(),
                den: den.clone(),
            })?);
            terms.push((k, num.clone()));
        }
    }
    let refs: Vec<&[f64]> = bases.iter().map(Vec::as_slice).collect();
    let c = x.data.ls(&x.e, &refs)?;
    let sse = x.data.fit_sse(&x.e, &refs, &c);
    // One transfer function: Σ_i c_i num_i Π_{k ≠ k_i} den_k over Π_k den_k.
    let den = secs.iter().fold(vec![1.0], |p, (d, _)| mul(&p, d));
    let num = terms.iter().zip(&c).fold(vec![0.0], |acc, ((k, n), ci)| {
        let others = secs
            .iter()
            .enumerate()
            .filter(|(j, _)| j != k)
            .fold(vec![ci * 1.0], |p, (_, (d, _))| mul(&p, d));
        add(&acc, &mul(n, &others))
    });
    let dc = num.last().copied().unwrap_or(0.0) / den.last().copied().unwrap_or(1.0);
    let explained = x.data.rmse(
        &(0..x.e.len())
            .map(|t| refs.iter().zip(&c).map(|(b, ci)| ci * b[t]).sum::<f64>())
            .collect::<Vec<_>>(),
        false,
    );
    let share = explained / x.data.rmse(x.data.y, false).max(f64::MIN_POSITIVE);
    let fitted = x.fitted(
        Candidate::CrossCoupling,
        ExtensionSpec::CrossCoupling { channel, num, den },
        vec![
            ("channel", channel as f64),
            ("dc_gain", dc),
            ("share_of_output", share),
        ],
        vec![Check::solved(
            "share_of_output",
            share,
            (0.0, 1.0),
            "at most the output's own size",
        )],
    );
    Some((sse, fitted))
}

#[cfg(test)]
mod tests {
    use super::{add, mul};

    #[test]
    fn polynomials_multiply_and_add_in_descending_powers() {
        assert_eq!(mul(&[1.0, 2.0], &[1.0, -2.0]), vec![1.0, 0.0, -4.0]);
        assert_eq!(add(&[1.0, 0.0, -4.0], &[3.0, 1.0]), vec![1.0, 3.0, -3.0]);
    }
}
