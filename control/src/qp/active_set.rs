//! Goldfarb-Idnani dual active-set solver for tiny dense strictly convex QPs.
//!
//! Why a dual method: the primal active-set method needs a feasible starting
//! point (a phase 1) and its own infeasibility logic, whereas the dual method of
//! Goldfarb & Idnani (Math. Programming 27, 1983) starts from the unconstrained
//! minimiser `−H⁻¹g`, which is always available, adds the most violated
//! constraint at each iteration while keeping the iterate optimal on the current
//! active set with non-negative multipliers, and proves infeasibility exactly
//! when a violated constraint is a non-positive combination of the active
//! normals (Farkas). Linearly dependent (redundant, parallel, equal-bound)
//! constraints are handled by the dual-only step of the method. The objective
//! rises strictly at every full step, so the method terminates; the iteration
//! limit only guards against rounding-induced cycling.
//!
//! Factorisation: with `H = L Lᵀ`, the solver keeps `J = L⁻ᵀ Q` and an upper
//! triangular `R` with `Jᵀ N = [R; 0]`, `N` the active normals, updating both with
//! Givens rotations when a constraint enters or leaves (O(n²) per change). The
//! Cholesky factor is recomputed only when `H` differs bitwise from the previous
//! call's, so an MPC with a constant Hessian factors it once.
//!
//! Warm start: the previous call's active set is re-imposed as equalities (dependent
//! rows skipped), the equality-constrained minimiser and its multipliers are
//! computed in closed form from `J` and `R`, and constraints with negative
//! multipliers are dropped one at a time until all are non-negative. The result is
//! a valid starting pair for the dual method, so warm starting never changes the
//! answer, only the number of iterations (usually zero for the next MPC sample).

use super::{QpError, QpProblem, QpStatus, SYMMETRY_TOL};

/// Relative slack violation `(aᵀx − b) / (|b| + ‖a‖₁ (1 + ‖x‖∞))` treated as feasible.
const FEAS_TOL: f64 = 1e-11;
/// Squared relative size `‖J₂ᵀ n‖² / ‖Jᵀ n‖²` below which a normal counts as dependent.
const DEP_TOL_SQ: f64 = 1e-20;

/// Allocation-free dual active-set QP solver with a workspace sized in [`ActiveSetQp::new`].
#[derive(Debug, Clone)]
pub struct ActiveSetQp {
    n_max: usize,
    m_max: usize,
    max_iter: usize,
    /// `n` of the cached Hessian; 0 when no valid factor is cached.
    h_n: usize,
    h_cache: Vec<f64>,
    /// `L⁻ᵀ` of the cached Hessian, row-major `n×n`.
    j0: Vec<f64>,
    /// Scratch for the Cholesky factor `L`.
    l: Vec<f64>,
    /// Current `J`, row-major `n×n`; its first `q` columns span the active normals.
    j: Vec<f64>,
    /// Upper triangular `R` (`q×q` used), row-major with stride `n`.
    r: Vec<f64>,
    /// Active constraint rows, in factorisation order.
    act: Vec<usize>,
    /// Multipliers of `act`, plus one slot for the constraint being added.
    u: Vec<f64>,
    q: usize,
    /// Active set carried to the next call.
    warm: Vec<usize>,
    n_warm: usize,
    is_active: Vec<bool>,
    x: Vec<f64>,
    normal: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rv: Vec<f64>,
    y: Vec<f64>,
    nrm1: Vec<f64>,
    nrm2: Vec<f64>,
    iters: usize,
}

impl ActiveSetQp {
    /// Allocates a workspace for up to `n_max` variables, `m_max` rows and `max_iter` active-set changes.
    pub fn new(n_max: usize, m_max: usize, max_iter: usize) -> Self {
        let nn = n_max * n_max;
        Self {
            n_max,
            m_max,
            max_iter,
            h_n: 0,
            h_cache: vec![0.0; nn],
            j0: vec![0.0; nn],
            l: vec![0.0; nn],
            j: vec![0.0; nn],
            r: vec![0.0; nn],
            act: vec![0; n_max],
            u: vec![0.0; n_max + 1],
            q: 0,
            warm: vec![0; n_max],
            n_warm: 0,
            is_active: vec![false; m_max],
            x: vec![0.0; n_max],
            normal: vec![0.0; n_max],
            d: vec![0.0; n_max],
            z: vec![0.0; n_max],
            rv: vec![0.0; n_max],
            y: vec![0.0; n_max],
            nrm1: vec![0.0; m_max],
            nrm2: vec![0.0; m_max],
            iters: 0,
        }
    }

    /// Names why [`ActiveSetQp::solve`] would return [`QpStatus::InvalidProblem`] (allocates).
    pub fn check(&self, p: &QpProblem<'_>, x_len: usize) -> Result<(), QpError> {
        self.check_sizes(p, x_len)?;
        p.validate()
    }

    fn check_sizes(&self, p: &QpProblem<'_>, x_len: usize) -> Result<(), QpError> {
        if p.n > self.n_max {
            return Err(QpError::TooLarge {
                field: "n",
                got: p.n,
                max: self.n_max,
            });
        }
        if p.m > self.m_max {
            return Err(QpError::TooLarge {
                field: "m",
                got: p.m,
                max: self.m_max,
            });
        }
        if x_len != p.n {
            return Err(QpError::Length {
                field: "x",
                got: x_len,
                expected: p.n,
            });
        }
        p.validate_shape()
    }

    /// Solves into x (len n). Warm-started from the previous call's active set; never allocates.
    pub fn solve(&mut self, p: &QpProblem<'_>, x: &mut [f64]) -> QpStatus {
        self.iters = 0;
        if self.check_sizes(p, x.len()).is_err() || !self.factor_if_new(p.n, p.h) {
            return QpStatus::InvalidProblem;
        }
        let status = self.run(p);
        x.copy_from_slice(&self.x[..p.n]);
        self.n_warm = self.q;
        self.warm[..self.q].copy_from_slice(&self.act[..self.q]);
        status
    }

    /// Forgets the previous active set, so the next solve starts from the unconstrained minimiser.
    pub fn reset_warm_start(&mut self) {
        self.n_warm = 0;
    }

    /// Active-set changes (additions and drops, warm-start drops included) of the last solve.
    pub fn last_iterations(&self) -> usize {
        self.iters
    }

    /// Rows of `A` active at the last solve's result, in factorisation order.
    pub fn active_set(&self) -> &[usize] {
        &self.act[..self.q]
    }

    /// Multipliers `λ ≥ 0` of [`ActiveSetQp::active_set`]: `H x + g + Σ λᵢ aᵢ = 0`.
    pub fn multipliers(&self) -> &[f64] {
        &self.u[..self.q]
    }

    /// Factors `h` unless it equals the cached Hessian; false when `h` is not SPD.
    fn factor_if_new(&mut self, n: usize, h: &[f64]) -> bool {
        let nn = n * n;
        if self.h_n == n && self.h_cache[..nn] == h[..nn] {
            return true;
        }
        self.h_n = 0;
        if check_symmetric(n, h).is_err() || cholesky(n, h, &mut self.l[..nn]).is_err() {
            return false;
        }
        self.h_cache[..nn].copy_from_slice(h);
        // J0 = L⁻ᵀ: solve L W = I column by column, then transpose.
        let (l, j0) = (&self.l, &mut self.j0);
        j0[..nn].fill(0.0);
        for col in 0..n {
            for i in col..n {
                let mut s = if i == col { 1.0 } else { 0.0 };
                for k in col..i {
                    s -= l[i * n + k] * j0[col * n + k];
                }
                // Stored transposed: j0[col][i] = W[i][col].
                j0[col * n + i] = s / l[i * n + i];
            }
        }
        self.h_n = n;
        true
    }

    fn run(&mut self, p: &QpProblem<'_>) -> QpStatus {
        let (n, m) = (p.n, p.m);
        for i in 0..m {
            let row = &p.a[i * n..(i + 1) * n];
            self.nrm1[i] = row.iter().map(|v| v.abs()).sum();
            self.nrm2[i] = row.iter().map(|v| v * v).sum::<f64>().sqrt();
            self.is_active[i] = false;
        }
        self.j[..n * n].copy_from_slice(&self.j0[..n * n]);
        self.q = 0;
        // Re-impose the previous active set as equalities.
        for w in 0..self.n_warm {
            let row = self.warm[w];
            if row >= m || self.is_active[row] || self.q == n {
                continue;
            }
            self.load_normal(p, row);
            let d2sq = self.compute_d(n);
            if self.is_dependent(n, d2sq) {
                continue;
            }
            self.add(n, row);
        }
        self.equality_solution(p);
        while let Some(k) = self.most_negative_multiplier() {
            if self.iters >= self.max_iter {
                return QpStatus::IterationLimit;
            }
            self.iters += 1;
            self.drop(n, k);
            self.equality_solution(p);
        }
        loop {
            let Some(pr) = self.most_violated(p) else {
                return QpStatus::Solved;
            };
            self.u[self.q] = 0.0;
            loop {
                if self.iters >= self.max_iter {
                    return QpStatus::IterationLimit;
                }
                self.iters += 1;
                self.load_normal(p, pr);
                let d2sq = self.compute_d(n);
                let q = self.q;
                // r = R⁻¹ J₁ᵀ n (back substitution).
                for i in (0..q).rev() {
                    let mut s = self.d[i];
                    for k in i + 1..q {
                        s -= self.r[i * n + k] * self.rv[k];
                    }
                    self.rv[i] = s / self.r[i * n + i];
                }
                // Partial (dual) step: largest step keeping every multiplier >= 0.
                let mut t1 = f64::INFINITY;
                let mut k_drop = usize::MAX;
                for i in 0..q {
                    if self.rv[i] > 0.0 {
                        let t = self.u[i] / self.rv[i];
                        if t < t1 {
                            t1 = t;
                            k_drop = i;
                        }
                    }
                }
                if self.is_dependent(n, d2sq) {
                    if k_drop == usize::MAX {
                        return QpStatus::Infeasible;
                    }
                    for i in 0..q {
                        self.u[i] -= t1 * self.rv[i];
                    }
                    self.u[q] += t1;
                    self.drop(n, k_drop);
                    continue;
                }
                // z = J₂ J₂ᵀ n, the primal direction that keeps the active rows tight.
                for i in 0..n {
                    let mut s = 0.0;
                    for k in q..n {
                        s += self.j[i * n + k] * self.d[k];
                    }
                    self.z[i] = s;
                }
                let row = &p.a[pr * n..(pr + 1) * n];
                let slack = p.b[pr] - dot(row, &self.x[..n]);
                let t2 = -slack / d2sq;
                let t = t1.min(t2);
                for i in 0..n {
                    self.x[i] += t * self.z[i];
                }
                for i in 0..q {
                    self.u[i] -= t * self.rv[i];
                }
                self.u[q] += t;
                if t2 <= t1 {
                    self.add(n, pr);
                    break;
                }
                self.drop(n, k_drop);
            }
        }
    }

    /// GI normal of row `i` is `−aᵢ` (constraint `−aᵢᵀx ≥ −bᵢ`).
    fn load_normal(&mut self, p: &QpProblem<'_>, i: usize) {
        let n = p.n;
        for (dst, src) in self.normal[..n].iter_mut().zip(&p.a[i * n..(i + 1) * n]) {
            *dst = -src;
        }
    }

    /// `d = Jᵀ normal`; returns `‖d₂‖²`, the part outside the active span.
    fn compute_d(&mut self, n: usize) -> f64 {
        for k in 0..n {
            let mut s = 0.0;
            for i in 0..n {
                s += self.j[i * n + k] * self.normal[i];
            }
            self.d[k] = s;
        }
        self.d[self.q..n].iter().map(|v| v * v).sum()
    }

    fn is_dependent(&self, n: usize, d2sq: f64) -> bool {
        let dsq: f64 = self.d[..n].iter().map(|v| v * v).sum();
        d2sq <= DEP_TOL_SQ * dsq
    }

    /// Appends the row whose `d` was just computed: rotates `d₂` onto its first entry.
    fn add(&mut self, n: usize, row: usize) {
        let q = self.q;
        for k in (q + 1..n).rev() {
            let (a, b) = (self.d[k - 1], self.d[k]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (c, s) = (a / h, b / h);
            self.d[k - 1] = h;
            self.d[k] = 0.0;
            rotate_cols(&mut self.j, n, k - 1, c, s);
        }
        for i in 0..=q {
            self.r[i * n + q] = self.d[i];
        }
        self.act[q] = row;
        self.is_active[row] = true;
        self.q = q + 1;
    }

    /// Removes active position `k`, restoring `R` to triangular form; shifts `u` including the extra slot.
    fn drop(&mut self, n: usize, k: usize) {
        let q = self.q;
        self.is_active[self.act[k]] = false;
        for col in k..q - 1 {
            for i in 0..q {
                self.r[i * n + col] = self.r[i * n + col + 1];
            }
            self.act[col] = self.act[col + 1];
        }
        for i in k..q {
            self.u[i] = self.u[i + 1];
        }
        // Columns k..q-2 now have one subdiagonal entry each.
        for i in k..q - 1 {
            let (a, b) = (self.r[i * n + i], self.r[(i + 1) * n + i]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (c, s) = (a / h, b / h);
            for col in i..q - 1 {
                let (ri, ri1) = (self.r[i * n + col], self.r[(i + 1) * n + col]);
                self.r[i * n + col] = c * ri + s * ri1;
                self.r[(i + 1) * n + col] = -s * ri + c * ri1;
            }
            self.r[(i + 1) * n + i] = 0.0;
            rotate_cols(&mut self.j, n, i, c, s);
        }
        self.q = q - 1;
    }

    /// Minimiser on the active rows as equalities: `x = J₁R⁻ᵀc − J₂J₂ᵀg`, `u = R⁻¹(R⁻ᵀc + J₁ᵀg)`.
    fn equality_solution(&mut self, p: &QpProblem<'_>) {
        let (n, q) = (p.n, self.q);
        // z holds Jᵀg.
        for k in 0..n {
            let mut s = 0.0;
            for i in 0..n {
                s += self.j[i * n + k] * p.g[i];
            }
            self.z[k] = s;
        }
        // y = R⁻ᵀ c with c = −b_act (forward substitution on Rᵀ).
        for i in 0..q {
            let mut s = -p.b[self.act[i]];
            for k in 0..i {
                s -= self.r[k * n + i] * self.y[k];
            }
            self.y[i] = s / self.r[i * n + i];
        }
        for i in 0..n {
            let mut s = 0.0;
            for k in 0..q {
                s += self.j[i * n + k] * self.y[k];
            }
            for k in q..n {
                s -= self.j[i * n + k] * self.z[k];
            }
            self.x[i] = s;
        }
        for i in (0..q).rev() {
            let mut s = self.y[i] + self.z[i];
            for k in i + 1..q {
                s -= self.r[i * n + k] * self.u[k];
            }
            self.u[i] = s / self.r[i * n + i];
        }
    }

    fn most_negative_multiplier(&self) -> Option<usize> {
        let mut best = None;
        let mut best_u = 0.0;
        for i in 0..self.q {
            if self.u[i] < best_u {
                best_u = self.u[i];
                best = Some(i);
            }
        }
        best
    }

    /// Inactive row with the largest violation per unit normal, if any exceeds the tolerance.
    fn most_violated(&self, p: &QpProblem<'_>) -> Option<usize> {
        let n = p.n;
        let x = &self.x[..n];
        let x_inf = x.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
        let mut best = None;
        let mut best_v = 0.0;
        for i in 0..p.m {
            if self.is_active[i] {
                continue;
            }
            let viol = dot(&p.a[i * n..(i + 1) * n], x) - p.b[i];
            let thr = FEAS_TOL * (p.b[i].abs() + self.nrm1[i] * (1.0 + x_inf));
            if viol > thr {
                let v = if self.nrm2[i] > 0.0 {
                    viol / self.nrm2[i]
                } else {
                    f64::INFINITY
                };
                if best.is_none() || v > best_v {
                    best = Some(i);
                    best_v = v;
                }
            }
        }
        best
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Right-multiplies the row-major `n×n` matrix by a Givens rotation on columns `k`, `k+1`.
fn rotate_cols(j: &mut [f64], n: usize, k: usize, c: f64, s: f64) {
    for i in 0..n {
        let (a, b) = (j[i * n + k], j[i * n + k + 1]);
        j[i * n + k] = c * a + s * b;
        j[i * n + k + 1] = -s * a + c * b;
    }
}

/// Rejects `h` whose asymmetry exceeds [`SYMMETRY_TOL`] relative to its largest entry.
pub(crate) fn check_symmetric(n: usize, h: &[f64]) -> Result<(), QpError> {
    let scale = h[..n * n].iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
    for row in 0..n {
        for col in row + 1..n {
            let diff = (h[row * n + col] - h[col * n + row]).abs();
            if diff > SYMMETRY_TOL * scale {
                return Err(QpError::NotSymmetric { row, col, diff });
            }
        }
    }
    Ok(())
}

/// Lower Cholesky factor of `h` (lower triangle read) into `l`, row-major `n×n`.
pub(crate) fn cholesky(n: usize, h: &[f64], l: &mut [f64]) -> Result<(), QpError> {
    l[..n * n].fill(0.0);
    for i in 0..n {
        for k in 0..=i {
            let mut s = h[i * n + k];
            for t in 0..k {
                s -= l[i * n + t] * l[k * n + t];
            }
            if i == k {
                // A pivot tiny against the diagonal (or <= 0) means H is numerically singular.
                if s <= 1e-14 * h[i * n + i].abs() {
                    return Err(QpError::NotPositiveDefinite { pivot: i, value: s });
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + k] = s / l[k * n + k];
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// J R from the factorisation must reproduce Jᵀ N = [R; 0] after adds and a drop.
    #[test]
    fn factorisation_invariant_after_add_and_drop() {
        let h = [4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0];
        let a = [1.0, 2.0, -1.0, 0.0, 1.0, 1.0, 1.0, 0.0, 3.0];
        let b = [0.0; 3];
        let g = [0.0; 3];
        let p = QpProblem {
            n: 3,
            m: 3,
            h: &h,
            g: &g,
            a: &a,
            b: &b,
        };
        let mut s = ActiveSetQp::new(3, 3, 10);
        assert!(s.factor_if_new(3, &h));
        s.j[..9].copy_from_slice(&s.j0[..9]);
        // J0ᵀ H J0 = I.
        for r in 0..3 {
            for c in 0..3 {
                let mut v = 0.0;
                for i in 0..3 {
                    for k in 0..3 {
                        v += s.j0[i * 3 + r] * h[i * 3 + k] * s.j0[k * 3 + c];
                    }
                }
                let want = if r == c { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-13, "JᵀHJ[{r}][{c}] = {v}");
            }
        }
        for row in 0..3 {
            s.load_normal(&p, row);
            s.compute_d(3);
            s.add(3, row);
        }
        s.drop(3, 1);
        assert_eq!(s.active_set(), &[0, 2]);
        for (col, &row) in s.active_set().iter().enumerate() {
            for k in 0..3 {
                let jt_n: f64 = (0..3).map(|i| -s.j[i * 3 + k] * a[row * 3 + i]).sum();
                let want = if k <= col { s.r[k * 3 + col] } else { 0.0 };
                assert!(
                    (jt_n - want).abs() < 1e-13,
                    "col {col} k {k}: {jt_n} vs {want}"
                );
            }
        }
    }
}
