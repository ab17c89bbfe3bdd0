//! Augmented incremental MPC of 000 (eqs 17-25), unconstrained closed form and
//! (through [`MpcConstraints`]) the constrained QP of eq 25.
//!
//! The model is the strictly proper plant of eq 17 (`x(k+1) = Ad x + Bd u`,
//! `y = Cd x`), augmented as in eq 20 with the state `[Δx(k); y(k)]`:
//! `A = [[Ad, 0], [Cd Ad, 1]]`, `B = [Bd; Cd Bd]`, `C = [0 … 0 1]`. Eq 21 gives the
//! predictions `Y = F x(k) + Φ ΔU` over `np` samples with `nc` moves, and eq 24 the
//! minimiser of eq 22, `ΔU = (ΦᵀQΦ + R)⁻¹ΦᵀQ(R_s − F x)`. Only its first entry is
//! applied, so [`Mpc::new`] keeps `Ψ` (the first row of `(ΦᵀQΦ + R)⁻¹ΦᵀQ`) and `ΨF`,
//! and a step is two short dot products.
//!
//! How `Δx(k)` is obtained, which 000 leaves open: the controller runs its own
//! copy `x̂` of the model, driven by the manipulated variable actually applied to
//! the plant (an open-loop observer, fed through [`Mpc::apply_input`]), and uses
//! `Δx̂(k) = x̂(k) − x̂(k−1)`. It is computed with the equivalent recursion
//! `Δx̂(k+1) = Ad Δx̂(k) + Bd (u(k) − u(k−1))`, which avoids subtracting two large,
//! nearly equal states. `y(k)` in the augmented state is the measurement, so the
//! loop is closed through `y` alone; the model copy only supplies the increments.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use super::mpc_qp::ConstrainedQp;
pub use super::mpc_qp::{MpcConstraints, MpcConstraintsError, QpBackend};
use crate::linear::{DiscreteSs, PaddedSs};
use crate::qp::QpStatus;

/// Largest prediction horizon accepted by [`MpcConfig::new`].
///
/// 200 samples is fifty times 000's `Np = 4` and 40 ms at 5 kHz, longer than the
/// slowest mode of 000's plant (pole 0.994, time constant ≈ 33 ms). Beyond it the
/// prediction matrix `F` (powers of an augmented `A` that has an eigenvalue at 1)
/// and `ΦᵀQΦ` lose conditioning, and every step reads a preview window as long as
/// `Np`; a request like `Np = 10000` is a unit mistake, not a design.
pub const MAX_NP: usize = 200;

/// Why an [`MpcConfig`] was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum MpcConfigError {
    /// The prediction horizon is outside `1 ..= MAX_NP`.
    #[error("field `np`: {0} is not allowed (allowed: 1 <= np <= {MAX_NP})")]
    Np(usize),
    /// The control horizon is outside `1 ..= np`.
    #[error("field `nc`: {nc} is not allowed (allowed: 1 <= nc <= np = {np})")]
    Nc {
        /// The refused control horizon.
        nc: usize,
        /// The prediction horizon.
        np: usize,
    },
    /// The output weight is not positive and finite.
    #[error("field `q0`: {0} is not allowed (allowed: finite and > 0)")]
    Q0(f64),
    /// The move weight is negative or not finite.
    #[error("field `r0`: {0} is not allowed (allowed: finite and >= 0)")]
    R0(f64),
}

/// Validated horizons and weights of 000 eq 22.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcConfig {
    np: usize,
    nc: usize,
    q0: f64,
    r0: f64,
}

impl MpcConfig {
    /// Validates `np` (`N_p`), `nc` (`N_c`), `q0` (`Q_0`) and `r0` (`R_0`) of 000 eqs 21-22.
    pub fn new(np: usize, nc: usize, q0: f64, r0: f64) -> Result<Self, MpcConfigError> {
        if !(1..=MAX_NP).contains(&np) {
            return Err(MpcConfigError::Np(np));
        }
        if !(1..=np).contains(&nc) {
            return Err(MpcConfigError::Nc { nc, np });
        }
        if !(q0.is_finite() && q0 > 0.0) {
            return Err(MpcConfigError::Q0(q0));
        }
        if !(r0.is_finite() && r0 >= 0.0) {
            return Err(MpcConfigError::R0(r0));
        }
        Ok(Self { np, nc, q0, r0 })
    }

    /// `N_p` of 000 eq 21, the prediction horizon in samples.
    pub fn np(&self) -> usize {
        self.np
    }

    /// `N_c` of 000 eq 21, the number of future moves.
    pub fn nc(&self) -> usize {
        self.nc
    }

    /// `Q_0` of 000 eq 22, the weight on each predicted tracking error.
    pub fn q0(&self) -> f64 {
        self.q0
    }

    /// `R_0` of 000 eq 22, the weight on each move `Δu`.
    pub fn r0(&self) -> f64 {
        self.r0
    }
}

/// Why [`Mpc::new`] refused a model or configuration.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum MpcError {
    /// The model has a feedthrough; 000 eq 17 is strictly proper.
    #[error(
        "field `model.d`: {0} is not allowed (allowed: 0, the model of 000 eq 17 is strictly proper)"
    )]
    Feedthrough(f64),
    /// `ΦᵀQΦ + R` is not positive definite (only possible with `r0 = 0`).
    #[error(
        "field `r0`: {r0} is not allowed for this model (allowed: r0 > 0; Φ has dependent columns, so ΦᵀQΦ + R is singular)"
    )]
    SingularHessian {
        /// The move weight.
        r0: f64,
    },
    /// The predictions overflow over the horizon.
    #[error(
        "field `np`: {0} is not allowed for this model (allowed: an np for which C·A^np stays finite)"
    )]
    NotFinite(usize),
}

/// The outcome of the last constrained step, for diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpcStepOutcome {
    /// No constraints: the closed form of eq 24 was applied.
    Unconstrained,
    /// The QP of eq 25 returned this status (anything but `Solved` means the fallback was applied).
    Qp(QpStatus),
}

/// The MPC of 000 eqs 17-25 with its model copy and previous move.
#[derive(Debug, Clone)]
pub struct Mpc {
    cfg: MpcConfig,
    ts_s: f64,
    /// The non-zeros of `Ad` by row (compressed sparse rows): row `i` holds
    /// `ad_nz[ad_row[i]..ad_row[i + 1]]` as `(col, value)`. 000's companion-form `Ad`
    /// has 11 of 36. Each row accumulates in a register, so no sum waits on a store.
    ad_row: Vec<usize>,
    ad_nz: Vec<(usize, f64)>,
    bd: Vec<f64>,
    /// The model copy `Δx̂(k+1) = Ad Δx̂ + Bd Δu` with output `Ψ F_1 Δx̂` in fixed-size
    /// arrays (orders ≤ 8), its advance returning the next `s`; `None` for larger
    /// models, which run on `dx` and the compressed rows.
    copy: Option<PaddedSs>,
    dx: Vec<f64>,
    scratch: Vec<f64>,
    /// `Ψ F_1 Δx̂(k)`, formed one sample ahead so that only one product waits for `Δu`.
    s: f64,
    /// `Ψ F_1 Ad`: `s(k+1) = Ψ F_1 Ad Δx̂(k) + Ψ F_1 Bd Δu(k)`.
    psi_f1_ad: Vec<f64>,
    /// `Ψ F_1 Bd`.
    psi_f1_bd: f64,
    /// `Ψ`, the first row of `(ΦᵀQΦ + R)⁻¹ΦᵀQ` (eq 26), length `np`.
    psi: Vec<f64>,
    /// `Ψ F_1`, the gain on `Δx̂` (eq 26), length `n`.
    psi_f1: Vec<f64>,
    /// `Ψ F_2`, the gain on `y` (eq 26).
    psi_f2: f64,
    /// Suffix sums `Σ_{j≥i} Ψ_j`, so a short reference window can hold its last value cheaply.
    psi_tail: Vec<f64>,
    f: DMatrix<f64>,
    phi: DMatrix<f64>,
    u_prev: f64,
    v_prev: f64,
    qp: Option<ConstrainedQp>,
    outcome: MpcStepOutcome,
}

impl Mpc {
    /// Builds F, Φ (eq 21) and the gain of eq 24 for `model` (`Ad`, `Bd`, `Cd` of eq 17), and the QP of eq 25 when `constraints` is given.
    pub fn new(
        model: &DiscreteSs,
        cfg: MpcConfig,
        constraints: Option<MpcConstraints>,
    ) -> Result<Self, MpcError> {
        if model.d() != 0.0 {
            return Err(MpcError::Feedthrough(model.d()));
        }
        let (np, nc) = (cfg.np, cfg.nc);
        let n = model.order();
        let na = n + 1;
        let ad = model.a();
        let bd = model.b();
        let cd = model.c().transpose();
        // Eq 20.
        let mut a = DMatrix::zeros(na, na);
        a.view_mut((0, 0), (n, n)).copy_from(&ad);
        a.view_mut((n, 0), (1, n)).copy_from(&(&cd * &ad));
        a[(n, n)] = 1.0;
        let mut b = DVector::zeros(na);
        b.rows_mut(0, n).copy_from(&bd);
        b[n] = (&cd * &bd)[(0, 0)];
        // Eq 21: row i of F is C A^(i+1); markov[j] = C A^j B.
        let mut f = DMatrix::zeros(np, na);
        let mut markov = vec![0.0; np];
        let mut row = DMatrix::zeros(1, na);
        row[(0, n)] = 1.0;
        for i in 0..np {
            markov[i] = (&row * &b)[(0, 0)];
            row = &row * &a;
            f.row_mut(i).copy_from(&row);
        }
        let mut phi = DMatrix::zeros(np, nc);
        for i in 0..np {
            for j in 0..nc.min(i + 1) {
                phi[(i, j)] = markov[i - j];
            }
        }
        if f.iter().chain(phi.iter()).any(|v| !v.is_finite()) {
            return Err(MpcError::NotFinite(np));
        }
        let hess = phi.transpose() * &phi * cfg.q0 + DMatrix::identity(nc, nc) * cfg.r0;
        let chol = hess
            .clone()
            .cholesky()
            .ok_or(MpcError::SingularHessian { r0: cfg.r0 })?;
        // Eq 24 without R_s and x: K = (ΦᵀQΦ + R)⁻¹ΦᵀQ.
        let k = chol.solve(&(phi.transpose() * cfg.q0));
        if k.iter().any(|v| !v.is_finite()) || hess.iter().any(|v| !v.is_finite()) {
            return Err(MpcError::SingularHessian { r0: cfg.r0 });
        }
        let psi: Vec<f64> = k.row(0).iter().copied().collect();
        let psi_f = k.row(0) * &f;
        let psi_f1: Vec<f64> = psi_f.iter().take(n).copied().collect();
        let psi_f2 = psi_f[(0, n)];
        let mut psi_tail = vec![0.0; np + 1];
        for i in (0..np).rev() {
            psi_tail[i] = psi_tail[i + 1] + psi[i];
        }
        let psi_f1_ad: Vec<f64> = (DMatrix::from_row_slice(1, n, &psi_f1) * &ad)
            .iter()
            .copied()
            .collect();
        let psi_f1_bd = dot(&psi_f1, model.b_flat());
        let mut ad_row = Vec::with_capacity(n + 1);
        let mut ad_nz = Vec::new();
        ad_row.push(0);
        for row in model.a_flat().chunks_exact(n) {
            ad_nz.extend(
                row.iter()
                    .enumerate()
                    .filter(|(_, v)| **v != 0.0)
                    .map(|(j, &v)| (j, v)),
            );
            ad_row.push(ad_nz.len());
        }
        let rows: Vec<Vec<f64>> = model
            .a_flat()
            .chunks_exact(n)
            .map(<[f64]>::to_vec)
            .collect();
        let copy = DiscreteSs::new(
            rows,
            model.b_flat().to_vec(),
            psi_f1.clone(),
            0.0,
            model.ts_s(),
        )
        .ok()
        .and_then(|m| PaddedSs::new(&m));
        let qp = constraints.map(|c| ConstrainedQp::new(c, &hess, cfg.q0, &phi, &f, n));
        let outcome = match qp {
            None => MpcStepOutcome::Unconstrained,
            Some(_) => MpcStepOutcome::Qp(QpStatus::Solved),
        };
        Ok(Self {
            cfg,
            ts_s: model.ts_s(),
            ad_row,
            ad_nz,
            bd: model.b_flat().to_vec(),
            copy,
            dx: vec![0.0; n],
            scratch: vec![0.0; n],
            s: 0.0,
            psi_f1_ad,
            psi_f1_bd,
            psi,
            psi_f1,
            psi_f2,
            psi_tail,
            f,
            phi,
            u_prev: 0.0,
            v_prev: 0.0,
            qp,
            outcome,
        })
    }

    /// The horizons and weights.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }

    /// Sample time of the model, in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// `F` of eq 21 (`np × (n+1)`).
    pub fn f_matrix(&self) -> &DMatrix<f64> {
        &self.f
    }

    /// `Φ` of eq 21 (`np × nc`).
    pub fn phi_matrix(&self) -> &DMatrix<f64> {
        &self.phi
    }

    /// `Ψ` of eq 26, the first row of `(ΦᵀQΦ + R)⁻¹ΦᵀQ`.
    pub fn psi(&self) -> &[f64] {
        &self.psi
    }

    /// `Ψ F` of eq 26: the gains on `Δx̂` (first `n` entries) and on `y` (last entry).
    pub fn psi_f(&self) -> Vec<f64> {
        let mut v = self.psi_f1.clone();
        v.push(self.psi_f2);
        v
    }

    /// `Δx̂(k)`, the increment of the controller's model copy.
    pub fn delta_state(&self) -> &[f64] {
        match &self.copy {
            Some(p) => p.state(),
            None => &self.dx,
        }
    }

    /// `Ψ F_2` of eq 26, the gain on the measurement `y(k)`.
    pub fn psi_f2(&self) -> f64 {
        self.psi_f2
    }

    /// Whether the MPC solves the QP of eq 25 (else it applies the closed form of eq 26).
    pub fn is_constrained(&self) -> bool {
        self.qp.is_some()
    }

    /// The MPC's own previous output `u(k−1)`.
    pub fn previous_output(&self) -> f64 {
        self.u_prev
    }

    /// The constraints, if the MPC solves eq 25.
    pub fn constraints(&self) -> Option<&MpcConstraints> {
        self.qp.as_ref().map(|q| q.constraints())
    }

    /// Eq. (26) of 000: `Δu(k) = Ψ R_s − Ψ F_2 y(k) − Ψ F_1 Δx̂(k)`, the unconstrained move.
    ///
    /// `rs` holds `r(k+1) ..= r(k+np)`; a shorter window holds its last value (or 0 if empty).
    #[inline]
    pub fn unconstrained_increment(&self, rs: &[f64], y: f64) -> f64 {
        self.free_increment(rs) - self.psi_f2 * y
    }

    /// `Ψ R_s − Ψ F_1 Δx̂(k)`: the part of eq 26 that does not wait for the measurement.
    ///
    /// `rs` as in [`Mpc::unconstrained_increment`], which subtracts `Ψ F_2 y(k)` from it.
    #[inline]
    pub fn free_increment(&self, rs: &[f64]) -> f64 {
        let mut acc = dot(&self.psi, rs);
        if rs.len() < self.psi.len() {
            let last = rs.last().copied().unwrap_or(0.0);
            acc += last * self.psi_tail[rs.len()];
        }
        acc - self.s
    }

    /// Adds the move `Δu(k)` to `u(k−1)` and returns `u(k)`, for a caller that formed eq 26 itself.
    ///
    /// Without constraints, [`Mpc::compute`] is `commit_increment(unconstrained_increment(rs, y))`.
    #[inline]
    pub fn commit_increment(&mut self, du: f64) -> f64 {
        self.u_prev += du;
        self.u_prev
    }

    /// Computes `u(k) = u(k−1) + Δu(k)` from `rs = r(k+1) ..= r(k+np)` and the measurement `y(k)`.
    ///
    /// `bias` is added downstream to the output before it reaches the plant (the
    /// integral term of eq 29); the bounds of eq 25 then apply to `bias + u`, with
    /// `bias` held over the horizon. Without constraints it has no effect. Call
    /// [`Mpc::apply_input`] with what was applied before the next step.
    #[inline]
    pub fn compute(&mut self, rs: &[f64], y: f64, bias: f64) -> f64 {
        let du_free = self.unconstrained_increment(rs, y);
        let du = match &mut self.qp {
            None => du_free,
            Some(qp) => {
                let dx = match &self.copy {
                    Some(p) => p.state(),
                    None => &self.dx,
                };
                let (du, status) = qp.solve(rs, y, dx, self.u_prev, bias, du_free);
                self.outcome = MpcStepOutcome::Qp(status);
                du
            }
        };
        self.u_prev += du;
        self.u_prev
    }

    /// Feeds the input `u(k)` actually applied to the plant to the model copy: `Δx̂(k+1) = Ad Δx̂(k) + Bd Δu(k)`.
    #[inline(always)]
    pub fn apply_input(&mut self, u_applied: f64) {
        let du = u_applied - self.v_prev;
        self.v_prev = u_applied;
        if let Some(p) = &mut self.copy {
            self.s = p.advance(du);
            return;
        }
        self.s = dot(&self.psi_f1_ad, &self.dx) + self.psi_f1_bd * du;
        for ((out, bi), span) in self
            .scratch
            .iter_mut()
            .zip(&self.bd)
            .zip(self.ad_row.windows(2))
        {
            let mut acc = bi * du;
            for &(j, a) in &self.ad_nz[span[0]..span[1]] {
                acc += a * self.dx[j];
            }
            *out = acc;
        }
        std::mem::swap(&mut self.dx, &mut self.scratch);
    }

    /// What the last [`Mpc::compute`] did.
    pub fn last_outcome(&self) -> MpcStepOutcome {
        self.outcome
    }

    /// The status of the last QP, or `None` for an unconstrained MPC.
    pub fn last_qp_status(&self) -> Option<QpStatus> {
        match self.outcome {
            MpcStepOutcome::Unconstrained => None,
            MpcStepOutcome::Qp(s) => Some(s),
        }
    }

    /// How many steps fell back to the clamped closed form since construction or reset.
    pub fn fallbacks(&self) -> u64 {
        self.qp.as_ref().map_or(0, |q| q.fallbacks())
    }

    /// Active-set iterations of the last QP (0 for the unconstrained law or clarabel).
    pub fn last_qp_iterations(&self) -> usize {
        self.qp.as_ref().map_or(0, |q| q.last_iterations())
    }

    /// How many rows of eq 25 the last QP solution holds with zero slack (0 without constraints).
    ///
    /// Read from the solution, so it is meaningful for both backends; after a
    /// fallback it describes the failed iterate.
    pub fn last_active_constraints(&self) -> usize {
        self.qp.as_ref().map_or(0, |q| q.active_rows())
    }

    /// Sets the previous output `u(k−1)`, e.g. to fold a removed integral term into it in a parameter swap.
    pub fn set_previous_output(&mut self, u: f64) {
        self.u_prev = u;
    }

    /// Takes over `old`'s dynamic state for a parameter swap at a sample boundary; returns whether the model copy was taken over.
    ///
    /// `u(k−1)` and the applied `v(k−1)` are always taken over (they do not depend on
    /// the gains, horizons or bounds). `Δx̂` is taken over when both hold the same `Ad`
    /// and `Bd` (then the horizons and weights may differ freely: the state is the
    /// model's, not the controller's); with another model it restarts at zero, a
    /// transient of the increments only. The QP's next solve starts cold and the
    /// fallback count continues from `old`'s. No allocation.
    pub fn adopt_state(&mut self, old: &Mpc) -> bool {
        self.u_prev = old.u_prev;
        self.v_prev = old.v_prev;
        let same_model = self.ad_row == old.ad_row && self.ad_nz == old.ad_nz && self.bd == old.bd;
        if same_model {
            let dx = old.delta_state();
            match &mut self.copy {
                Some(p) => p.set_state(dx),
                None => self.dx.copy_from_slice(dx),
            }
            // s = Ψ F_1 Δx̂(k): the same bits as `old`'s when the gains are too.
            self.s = if self.psi_f1_ad == old.psi_f1_ad && self.psi_f1_bd == old.psi_f1_bd {
                old.s
            } else {
                dot(&self.psi_f1, dx)
            };
        } else {
            self.dx.fill(0.0);
            if let Some(p) = &mut self.copy {
                p.reset();
            }
            self.s = 0.0;
        }
        if let Some(qp) = &mut self.qp {
            qp.take_over(old.fallbacks());
            self.outcome = MpcStepOutcome::Qp(QpStatus::Solved);
        }
        same_model
    }

    /// Returns the model copy, the previous move and the counters to their initial values.
    pub fn reset(&mut self) {
        self.dx.fill(0.0);
        if let Some(p) = &mut self.copy {
            p.reset();
        }
        self.s = 0.0;
        self.u_prev = 0.0;
        self.v_prev = 0.0;
        if let Some(qp) = &mut self.qp {
            qp.reset();
            self.outcome = MpcStepOutcome::Qp(QpStatus::Solved);
        }
    }
}

/// `Σ a_i b_i` over the common length.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = 0.0;
    for i in 0..n {
        acc += a[i] * b[i];
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The recursion on `Δx̂` equals differencing an explicitly simulated model copy.
    #[test]
    fn delta_recursion_matches_state_difference() {
        let model = DiscreteSs::new(
            vec![vec![1.2, -0.5], vec![1.0, 0.0]],
            vec![0.5, 0.0],
            vec![0.1, 0.2],
            0.0,
            1e-3,
        )
        .unwrap();
        let mut mpc = Mpc::new(&model, MpcConfig::new(5, 2, 1.0, 0.1).unwrap(), None).unwrap();
        let mut s = model.zero_state();
        let mut x_prev = s.x.clone();
        for k in 0..50 {
            let u = (0.3 * k as f64).sin() + 0.1 * k as f64;
            let dx: Vec<f64> = s.x.iter().zip(&x_prev).map(|(a, b)| a - b).collect();
            for (a, b) in dx.iter().zip(mpc.delta_state()) {
                assert!(
                    (a - b).abs() <= 1e-12 * (1.0 + a.abs()),
                    "k={k}: {a} vs {b}"
                );
            }
            x_prev = s.x.clone();
            model.advance(&mut s, u);
            mpc.apply_input(u);
        }
    }
}
