//! The recording as the finder sees it: input, output, sample time and the
//! cross-validation masks (which samples fit, which judge), with the least squares
//! that every candidate's linear parameters come from.

use nalgebra::{DMatrix, DVector};

use super::candidates::extended;
use crate::model::{ExtensionSpec, Model};

/// The recording and its cross-validation blocks.
pub(crate) struct Data<'a> {
    /// The command, input unit.
    pub u: &'a [f64],
    /// The measured output, output unit.
    pub y: &'a [f64],
    /// The other actuators' commands, in the recording's order (channel 1 first).
    pub others: Vec<&'a [f64]>,
    /// Sample time, s.
    pub ts_s: f64,
    /// Samples the fits see.
    pub fit: Vec<bool>,
    /// Samples that judge.
    pub judge: Vec<bool>,
    /// Whether the recording is a closed loop's ([`super::DiagnoseOptions::closed_loop`]).
    pub closed_loop: bool,
}

impl<'a> Data<'a> {
    /// Even blocks of `block` samples fit, odd blocks judge.
    pub fn new(
        u: &'a [f64],
        y: &'a [f64],
        others: &'a [&'a [f64]],
        ts_s: f64,
        block: usize,
    ) -> Self {
        let judge: Vec<bool> = (0..y.len()).map(|k| (k / block) % 2 == 1).collect();
        Self {
            u,
            y,
            others: others.to_vec(),
            ts_s,
            fit: judge.iter().map(|j| !j).collect(),
            judge,
            closed_loop: false,
        }
    }

    /// The first `n` samples of the recording, with their blocks (a search's data when
    /// the recording is long: simulating from the start to sample `n` is all it costs).
    pub fn prefix(&self, n: usize) -> Data<'a> {
        let n = n.min(self.y.len());
        Data {
            u: &self.u[..n],
            y: &self.y[..n],
            others: self.others.iter().map(|o| &o[..n]).collect(),
            ts_s: self.ts_s,
            fit: self.fit[..n].to_vec(),
            judge: self.judge[..n].to_vec(),
            closed_loop: self.closed_loop,
        }
    }

    /// The same recording with group `g` of `groups` of the fitting blocks left out of
    /// the fit (a delete-a-group jackknife); the judging blocks stay as they are.
    pub fn without_group(&self, block: usize, g: usize, groups: usize) -> Data<'a> {
        let fit = (0..self.y.len())
            .map(|k| self.fit[k] && (k / block / 2) % groups != g)
            .collect();
        Data {
            u: self.u,
            y: self.y,
            others: self.others.clone(),
            ts_s: self.ts_s,
            fit,
            judge: self.judge.clone(),
            closed_loop: self.closed_loop,
        }
    }

    /// Duration of the recording, s.
    pub fn duration_s(&self) -> f64 {
        self.y.len() as f64 * self.ts_s
    }

    /// RMSE of `e` on the judging (`judged`) or the fitting samples.
    pub fn rmse(&self, e: &[f64], judged: bool) -> f64 {
        let mask = if judged { &self.judge } else { &self.fit };
        let (mut s, mut n) = (0.0, 0usize);
        for (x, _) in e.iter().zip(mask).filter(|(_, m)| **m) {
            s += x * x;
            n += 1;
        }
        if n == 0 {
            f64::NAN
        } else {
            (s / n as f64).sqrt()
        }
    }

    /// The model's output on this recording, other inputs included.
    pub fn simulate(&self, model: &Model) -> Option<Vec<f64>> {
        model.simulate_with_inputs(self.u, &self.others).ok()
    }

    /// `y − simulate(model)`, or `None` if the model cannot run on the recording.
    pub fn residual(&self, model: &Model) -> Option<Vec<f64>> {
        let sim = self.simulate(model)?;
        Some(self.y.iter().zip(&sim).map(|(a, b)| a - b).collect())
    }

    /// `(fitting, judged)` RMSE of `model` + `ext`.
    pub fn judged(&self, model: &Model, ext: &ExtensionSpec) -> Option<(f64, f64)> {
        let e = self.residual(&extended(model, ext)?)?;
        Some((self.rmse(&e, false), self.rmse(&e, true)))
    }

    /// Least-squares coefficients of `bases` for `target` over the fitting samples
    /// (normal equations, columns scaled to unit norm); `None` if they are singular.
    pub fn ls(&self, target: &[f64], bases: &[&[f64]]) -> Option<Vec<f64>> {
        let (g, b) = normal_equations(&self.fit, target, bases);
        solve_normal(&g, &b)
    }

    /// Non-negative least squares for `bases` over the fitting samples; `None` when
    /// every basis is zero.
    pub fn nnls(&self, target: &[f64], bases: &[&[f64]]) -> Option<Vec<f64>> {
        let (g, b) = normal_equations(&self.fit, target, bases);
        nnls_normal(&g, &b)
    }

    /// Sum of squares of `e − Σ c_i basis_i` on the fitting samples.
    pub fn fit_sse(&self, e: &[f64], bases: &[&[f64]], c: &[f64]) -> f64 {
        sse_on(&self.fit, e, bases, c)
    }
}

/// The normal equations `(BᵀB, Bᵀt)` of `bases` for `target` over the samples where
/// `mask` holds.
pub(crate) fn normal_equations(
    mask: &[bool],
    target: &[f64],
    bases: &[&[f64]],
) -> (DMatrix<f64>, DVector<f64>) {
    let m = bases.len();
    let mut g = DMatrix::zeros(m, m);
    let mut b = DVector::zeros(m);
    for k in (0..target.len()).filter(|&k| mask[k]) {
        for i in 0..m {
            b[i] += bases[i][k] * target[k];
            for j in i..m {
                g[(i, j)] += bases[i][k] * bases[j][k];
            }
        }
    }
    symmetrise(&mut g);
    (g, b)
}

/// Copies the upper triangle of `g` to the lower.
pub(crate) fn symmetrise(g: &mut DMatrix<f64>) {
    for i in 0..g.nrows() {
        for j in 0..i {
            g[(i, j)] = g[(j, i)];
        }
    }
}

/// The least-squares solution of the normal equations `g x = b`, columns scaled to
/// unit norm; `None` if they are singular.
pub(crate) fn solve_normal(g: &DMatrix<f64>, b: &DVector<f64>) -> Option<Vec<f64>> {
    let m = b.len();
    let scale: Vec<f64> = (0..m).map(|i| g[(i, i)].sqrt()).collect();
    if !scale.iter().all(|s| s.is_finite() && *s > 0.0) {
        return None;
    }
    let gs = DMatrix::from_fn(m, m, |i, j| g[(i, j)] / (scale[i] * scale[j]));
    let bs = DVector::from_fn(m, |i, _| b[i] / scale[i]);
    let svd = gs.svd(true, true);
    let (hi, lo) = (svd.singular_values.max(), svd.singular_values.min());
    if lo.is_nan() || lo <= 1e-12 * hi {
        return None;
    }
    let x = svd.solve(&bs, 0.0).ok()?;
    Some((0..m).map(|i| x[i] / scale[i]).collect())
}

/// Non-negative least squares from the normal equations `g x = b` (projected
/// coordinate descent on the column-scaled equations); `None` when every basis is zero.
pub(crate) fn nnls_normal(g: &DMatrix<f64>, b: &DVector<f64>) -> Option<Vec<f64>> {
    let m = b.len();
    let scale: Vec<f64> = (0..m).map(|i| g[(i, i)].sqrt()).collect();
    if !scale.iter().any(|s| *s > 0.0) {
        return None;
    }
    // In scaled coordinates z_i = s_i x_i the Gram matrix has a unit diagonal.
    let gs = |i: usize, j: usize| g[(i, j)] / (scale[i] * scale[j]);
    let mut z = vec![0.0; m];
    for _ in 0..2000 {
        let mut moved = 0.0f64;
        for i in (0..m).filter(|&i| scale[i] > 0.0) {
            let r = b[i] / scale[i]
                - (0..m)
                    .filter(|&j| scale[j] > 0.0)
                    .map(|j| gs(i, j) * z[j])
                    .sum::<f64>();
            let zi = (z[i] + r).max(0.0);
            moved = moved.max((zi - z[i]).abs());
            z[i] = zi;
        }
        let largest = z.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if moved <= 1e-9 * largest.max(f64::MIN_POSITIVE) {
            break;
        }
    }
    Some(
        (0..m)
            .map(|i| if scale[i] > 0.0 { z[i] / scale[i] } else { 0.0 })
            .collect(),
    )
}

/// Sum of squares of `e − Σ c_i basis_i` over the samples where `mask` holds.
pub(crate) fn sse_on(mask: &[bool], e: &[f64], bases: &[&[f64]], c: &[f64]) -> f64 {
    let mut s = 0.0;
    for k in (0..e.len()).filter(|&k| mask[k]) {
        let mut r = e[k];
        for (b, c) in bases.iter().zip(c) {
            r -= c * b[k];
        }
        s += r * r;
    }
    s
}
