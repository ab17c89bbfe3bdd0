//! The slow effects' fits without a response per trial at the full rate.
//!
//! - A lag of time constant τ sees the recording in blocks of `d` samples, with
//!   `d·ts ≤ τ/20`, as it sees the samples: creep's search over τ runs on the block
//!   means, a recording `d` times shorter.
//! - The log creep's bank, whose shortest lag is a few samples long, accumulates its
//!   normal equations in one pass over the recording, every lag at once, without a
//!   stored response per lag: memory stays bounded by the bank's size.

use nalgebra::{DMatrix, DVector};

use super::data::symmetrise;

/// Blocks shorter than this gain nothing over the samples.
const MIN_BLOCK: usize = 2;

/// Fewer block means than this cannot place a lag.
const MIN_BLOCKS: usize = 64;

/// A block of `d` samples is at most this fraction of the shortest time constant.
const BLOCK_PER_TAU: f64 = 1.0 / 20.0;

/// The linear part's input and the residual in block means, with the blocks that
/// fit (those whose every sample fits).
pub(crate) struct BlockMeans {
    /// Block length, s.
    ts_s: f64,
    w: Vec<f64>,
    e: Vec<f64>,
    fit: Vec<bool>,
}

impl BlockMeans {
    /// Means over blocks short enough for lags of `tau_min_s` and more; `None` when
    /// such a block is shorter than [`MIN_BLOCK`] samples or the recording too short.
    pub fn for_lags(w: &[f64], e: &[f64], fit: &[bool], ts_s: f64, tau_min_s: f64) -> Option<Self> {
        let d = (tau_min_s * BLOCK_PER_TAU / ts_s).floor() as usize;
        let blocks = w.len().min(e.len()) / d.max(1);
        if d < MIN_BLOCK || blocks < MIN_BLOCKS {
            return None;
        }
        let mean = |v: &[f64], j: usize| v[j * d..(j + 1) * d].iter().sum::<f64>() / d as f64;
        Some(Self {
            ts_s: d as f64 * ts_s,
            w: (0..blocks).map(|j| mean(w, j)).collect(),
            e: (0..blocks).map(|j| mean(e, j)).collect(),
            fit: (0..blocks)
                .map(|j| fit[j * d..(j + 1) * d].iter().all(|f| *f))
                .collect(),
        })
    }

    /// Block means of the unit lag `1/(τ s + 1)` of `w` from rest: the state steps
    /// from block edge to block edge with the block's mean input, and a block's mean
    /// is the mean of its edges' states (the stage's lag samples its state before the
    /// update, so its mean over a block lies between them).
    pub fn lag(&self, tau_s: f64) -> Vec<f64> {
        let a = (-self.ts_s / tau_s).exp();
        let mut s = 0.0;
        self.w
            .iter()
            .map(|&w| {
                let next = a * s + (1.0 - a) * w;
                let mean = 0.5 * (s + next);
                s = next;
                mean
            })
            .collect()
    }

    /// The residual's sum of squares over the fitting blocks after the least-squares
    /// multiple of `basis`; infinite when `basis` is zero there.
    pub fn sse_after(&self, basis: &[f64]) -> f64 {
        let (mut bb, mut be, mut ee) = (0.0, 0.0, 0.0);
        for ((b, e), _) in basis
            .iter()
            .zip(&self.e)
            .zip(&self.fit)
            .filter(|(_, f)| **f)
        {
            bb += b * b;
            be += b * e;
            ee += e * e;
        }
        if bb > 0.0 && bb.is_finite() {
            (ee - be * be / bb).max(0.0)
        } else {
            f64::INFINITY
        }
    }
}

/// The normal equations `(BᵀB, Bᵀe)` over the samples where `fit` holds, of the bank
/// of lags `taus_s` (each per unit gain, times `factor`, as the stage's creep branch:
/// the output is the state before the update) driven by `w`: one pass, every lag at
/// once.
pub(crate) fn lag_bank_normal_equations(
    w: &[f64],
    taus_s: &[f64],
    ts_s: f64,
    factor: f64,
    e: &[f64],
    fit: &[bool],
) -> (DMatrix<f64>, DVector<f64>) {
    let m = taus_s.len();
    let a: Vec<f64> = taus_s.iter().map(|t| (-ts_s / t).exp()).collect();
    let mut s = vec![0.0; m];
    let mut b = vec![0.0; m];
    let mut g = DMatrix::zeros(m, m);
    for ((&wk, &ek), &fk) in w.iter().zip(e).zip(fit) {
        if fk {
            for i in 0..m {
                let bi = factor * s[i];
                b[i] += bi * ek;
                for j in i..m {
                    g[(i, j)] += bi * factor * s[j];
                }
            }
        }
        for (si, ai) in s.iter_mut().zip(&a) {
            *si = ai * *si + (1.0 - ai) * wk;
        }
    }
    symmetrise(&mut g);
    (g, DVector::from_vec(b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnose::data::normal_equations;

    /// The stage's lag, written out: the output is the state before the update.
    fn lag(w: &[f64], tau_s: f64, ts_s: f64) -> Vec<f64> {
        let a = (-ts_s / tau_s).exp();
        let mut s = 0.0;
        w.iter()
            .map(|&x| {
                let out = s;
                s = a * s + (1.0 - a) * x;
                out
            })
            .collect()
    }

    fn input(n: usize, ts_s: f64) -> Vec<f64> {
        (0..n)
            .map(|k| {
                let t = k as f64 * ts_s;
                (2.0 * std::f64::consts::PI * 0.3 * t).sin() + 0.5 * (t * 1.7).cos()
            })
            .collect()
    }

    #[test]
    fn block_means_of_a_lag_match_the_lag_of_the_samples() {
        let ts_s = 2e-4;
        let w = input(100_000, ts_s);
        let zeros = vec![0.0; w.len()];
        let fit = vec![true; w.len()];
        let tau_s = 0.1;
        let means = BlockMeans::for_lags(&w, &zeros, &fit, ts_s, tau_s).unwrap();
        let d = (tau_s * BLOCK_PER_TAU / ts_s).floor() as usize;
        let exact = lag(&w, tau_s, ts_s);
        let coarse = means.lag(tau_s);
        let peak = exact.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (j, c) in coarse.iter().enumerate() {
            let m = exact[j * d..(j + 1) * d].iter().sum::<f64>() / d as f64;
            // The block mean of the input stands in for its samples: an error of the
            // order of (d·ts/τ)² of the swing.
            assert!((c - m).abs() < 1e-3 * peak, "block {j}: {c} vs {m}");
        }
    }

    #[test]
    fn the_bank_equations_in_one_pass_equal_those_of_the_stored_responses() {
        let ts_s = 1e-3;
        let w = input(20_000, ts_s);
        let e: Vec<f64> = w.iter().map(|x| 0.1 * x * x).collect();
        let fit: Vec<bool> = (0..w.len()).map(|k| (k / 500) % 2 == 0).collect();
        let taus = [0.02, 0.2, 2.0];
        let (g, b) = lag_bank_normal_equations(&w, &taus, ts_s, 1.5, &e, &fit);
        let stored: Vec<Vec<f64>> = taus
            .iter()
            .map(|&t| lag(&w, t, ts_s).iter().map(|v| 1.5 * v).collect())
            .collect();
        let refs: Vec<&[f64]> = stored.iter().map(Vec::as_slice).collect();
        let (g2, b2) = normal_equations(&fit, &e, &refs);
        assert!((&g - &g2).amax() <= 1e-9 * g2.amax(), "{g} vs {g2}");
        assert!((&b - &b2).amax() <= 1e-9 * b2.amax(), "{b} vs {b2}");
    }
}
