//! Tests of the tiny dense QP solvers: the Goldfarb-Idnani active-set solver
//! against clarabel, against planted optima (closed form) and against its own KKT
//! certificate, on MPC-shaped, generic, degenerate and infeasible problems.

use control::qp::{ActiveSetQp, QpError, QpProblem, QpStatus, clarabel_reference, solve_clarabel};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Agreement required between the two solvers, relative to `max(1, |x|∞)`.
const AGREE_TOL: f64 = 1e-7;

/// Owned QP data, viewed as a [`QpProblem`].
#[derive(Debug, Clone)]
struct Case {
    n: usize,
    m: usize,
    h: Vec<f64>,
    g: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
}

impl Case {
    fn p(&self) -> QpProblem<'_> {
        QpProblem {
            n: self.n,
            m: self.m,
            h: &self.h,
            g: &self.g,
            a: &self.a,
            b: &self.b,
        }
    }

    fn push_row(&mut self, row: &[f64], b: f64) {
        self.a.extend_from_slice(row);
        self.b.push(b);
        self.m += 1;
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.a[i * self.n..(i + 1) * self.n]
    }
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

fn log_uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    10f64.powf(rng.random_range(lo.log10()..hi.log10()))
}

/// Random SPD matrix `s Q diag(λ) Qᵀ` with condition number exactly `kappa`, made exactly symmetric.
fn random_spd(rng: &mut ChaCha8Rng, n: usize, kappa: f64, scale: f64) -> Vec<f64> {
    let gauss = DMatrix::from_fn(n, n, |_, _| normal(rng));
    let q = gauss.qr().q();
    let mut eig: Vec<f64> = (0..n).map(|_| kappa.powf(rng.random::<f64>())).collect();
    eig[0] = 1.0;
    if n > 1 {
        eig[n - 1] = kappa;
    }
    let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(eig));
    let h = &q * d * q.transpose() * scale;
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = 0.5 * (h[(i, j)] + h[(j, i)]);
        }
    }
    out
}

fn mat_vec(n: usize, h: &[f64], x: &[f64]) -> Vec<f64> {
    (0..n)
        .map(|i| (0..n).map(|j| h[i * n + j] * x[j]).sum())
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |acc: f64, x| acc.max(x.abs()))
}

fn rel_diff(x: &[f64], y: &[f64]) -> f64 {
    let diff = x
        .iter()
        .zip(y)
        .fold(0.0, |acc: f64, (a, b)| acc.max((a - b).abs()));
    diff / inf_norm(y).max(1.0)
}

/// MPC-shaped QP of 000 eq. (25) with Nc = 3: rows ±L Δu for the u bounds, ±I Δu for the Δu bounds.
fn mpc_case(rng: &mut ChaCha8Rng) -> Case {
    let n = 3;
    let kappa = log_uniform(rng, 3.0, 1e5);
    let scale = log_uniform(rng, 1e-2, 1e3);
    let h = random_spd(rng, n, kappa, scale);
    let u_max_v = rng.random_range(1.0..10.0);
    let mut u_min_v = if rng.random_bool(0.3) {
        0.0
    } else {
        -rng.random_range(0.5..10.0)
    };
    let mut u_prev_v = match rng.random_range(0..10) {
        0 => u_max_v,
        1 => u_min_v,
        _ => rng.random_range(u_min_v..u_max_v),
    };
    if rng.random_bool(0.02) {
        // Equal u bounds pin every future input to the previous one.
        u_min_v = u_max_v;
        u_prev_v = u_max_v;
    }
    let du_max_v = rng.random_range(0.05..3.0);
    let du_min_v = if rng.random_bool(0.05) {
        0.0
    } else {
        -rng.random_range(0.05..3.0)
    };
    // Unconstrained minimiser from well inside to far outside the box.
    let spread = log_uniform(rng, 0.05, 20.0);
    let xu: Vec<f64> = (0..n).map(|_| normal(rng) * spread).collect();
    let g: Vec<f64> = mat_vec(n, &h, &xu).iter().map(|v| -v).collect();
    let mut c = Case {
        n,
        m: 0,
        h,
        g,
        a: vec![],
        b: vec![],
    };
    for i in 0..n {
        let l: Vec<f64> = (0..n).map(|j| if j <= i { 1.0 } else { 0.0 }).collect();
        c.push_row(&l, u_max_v - u_prev_v);
    }
    for i in 0..n {
        let l: Vec<f64> = (0..n).map(|j| if j <= i { -1.0 } else { 0.0 }).collect();
        c.push_row(&l, u_prev_v - u_min_v);
    }
    for i in 0..n {
        let e: Vec<f64> = (0..n).map(|j| if j == i { 1.0 } else { 0.0 }).collect();
        c.push_row(&e, du_max_v);
    }
    for i in 0..n {
        let e: Vec<f64> = (0..n).map(|j| if j == i { -1.0 } else { 0.0 }).collect();
        c.push_row(&e, -du_min_v);
    }
    c
}

/// Random feasible QP: rows Gaussian, `b = A x0 + slack` with many zero slacks.
fn generic_case(rng: &mut ChaCha8Rng, n: usize, m: usize) -> Case {
    let kappa = log_uniform(rng, 1.5, 1e4);
    let scale = log_uniform(rng, 1e-1, 1e2);
    let h = random_spd(rng, n, kappa, scale);
    let x0: Vec<f64> = (0..n).map(|_| normal(rng)).collect();
    let spread = log_uniform(rng, 0.1, 10.0);
    let xu: Vec<f64> = x0.iter().map(|v| v + normal(rng) * spread).collect();
    let g: Vec<f64> = mat_vec(n, &h, &xu).iter().map(|v| -v).collect();
    let mut c = Case {
        n,
        m: 0,
        h,
        g,
        a: vec![],
        b: vec![],
    };
    for _ in 0..m {
        let row: Vec<f64> = (0..n).map(|_| normal(rng)).collect();
        let slack = if rng.random_bool(0.3) {
            0.0
        } else {
            rng.random::<f64>() * 2.0
        };
        let b = dot(&row, &x0) + slack;
        c.push_row(&row, b);
    }
    c
}

/// Degenerate QP with a planted optimum `x*`: more rows tight at `x*` than variables,
/// duplicated and positively scaled rows, rows with zero multiplier, and `g` set so the
/// KKT conditions hold at `x*` with the chosen multipliers. Returns the case and `x*`.
fn planted_case(rng: &mut ChaCha8Rng, n: usize) -> (Case, Vec<f64>) {
    let kappa = log_uniform(rng, 1.5, 1e4);
    let scale = log_uniform(rng, 0.1, 100.0);
    let h = random_spd(rng, n, kappa, scale);
    let xs: Vec<f64> = (0..n).map(|_| normal(rng)).collect();
    let mut c = Case {
        n,
        m: 0,
        h,
        g: vec![0.0; n],
        a: vec![],
        b: vec![],
    };
    let mut grad = mat_vec(n, &c.h, &xs);
    let n_tight = rng.random_range(1..=n + 3);
    for _ in 0..n_tight {
        let row: Vec<f64> = (0..n).map(|_| normal(rng)).collect();
        // Positive multiplier for some tight rows, zero (weakly active) for the others.
        let lam = if rng.random_bool(0.6) {
            rng.random_range(0.1..5.0)
        } else {
            0.0
        };
        for k in 0..n {
            grad[k] += lam * row[k];
        }
        c.push_row(&row, dot(&row, &xs));
    }
    let extra = rng.random_range(0..8);
    for _ in 0..extra {
        match rng.random_range(0..3) {
            0 => {
                // Exact duplicate of an earlier row.
                let i = rng.random_range(0..c.m);
                let (row, b) = (c.row(i).to_vec(), c.b[i]);
                c.push_row(&row, b);
            }
            1 => {
                // Positively scaled copy: the same half-space.
                let i = rng.random_range(0..c.m);
                let s = log_uniform(rng, 0.01, 100.0);
                let row: Vec<f64> = c.row(i).iter().map(|v| v * s).collect();
                let b = c.b[i] * s;
                c.push_row(&row, b);
            }
            _ => {
                // Inactive row with positive slack at x*.
                let row: Vec<f64> = (0..n).map(|_| normal(rng)).collect();
                let b = dot(&row, &xs) + rng.random_range(0.01..2.0);
                c.push_row(&row, b);
            }
        }
    }
    // Stationarity: H x* + g + Aᵀλ = 0.
    c.g = grad.iter().map(|v| -v).collect();
    (c, xs)
}

/// Checks the returned point against its KKT certificate (active set and multipliers).
fn assert_kkt(c: &Case, x: &[f64], qp: &ActiveSetQp, what: &str) {
    let n = c.n;
    let act = qp.active_set();
    let lam = qp.multipliers();
    assert!(
        act.len() <= n,
        "{what}: {} active rows for n = {n}",
        act.len()
    );
    let mut res = mat_vec(n, &c.h, x);
    let mut scale = inf_norm(&res) + inf_norm(&c.g);
    for k in 0..n {
        res[k] += c.g[k];
    }
    let lam_max = inf_norm(lam);
    for (&i, &l) in act.iter().zip(lam) {
        assert!(l >= -1e-12 * lam_max.max(1.0), "{what}: multiplier {l} < 0");
        for k in 0..n {
            res[k] += l * c.row(i)[k];
        }
        scale += l.abs() * inf_norm(c.row(i));
    }
    assert!(
        inf_norm(&res) <= 1e-9 * scale.max(1.0),
        "{what}: stationarity residual {:e} (scale {scale:e})",
        inf_norm(&res)
    );
    let x_inf = inf_norm(x);
    for i in 0..c.m {
        let s = dot(c.row(i), x) - c.b[i];
        let tol =
            1e-9 * (c.b[i].abs() + c.row(i).iter().map(|v| v.abs()).sum::<f64>() * (1.0 + x_inf));
        assert!(s <= tol.max(1e-12), "{what}: row {i} violated by {s:e}");
        if act.contains(&i) {
            assert!(
                s.abs() <= tol.max(1e-12),
                "{what}: active row {i} not tight: {s:e}"
            );
        }
    }
}

/// How clarabel's raw and polished points compare with the active-set result.
#[derive(Debug, Default)]
struct RefStats {
    cases: usize,
    /// Cases where the reference is clarabel's point polished to its active set.
    polished: usize,
    /// Cases where clarabel's raw status was not `Solved` (polishing rescued them).
    raw_not_solved: usize,
    /// Largest active-set vs raw clarabel difference when clarabel said `Solved`.
    raw_solved_max_diff: f64,
    /// Cases clarabel said `Solved` but its raw point differs by more than 1e-7.
    raw_solved_over_tol: usize,
    /// Largest active-set vs reference difference.
    max_diff: f64,
}

fn objective(c: &Case, x: &[f64]) -> f64 {
    0.5 * dot(x, &mat_vec(c.n, &c.h, x)) + dot(&c.g, x)
}

/// Solves with a warm and a cold solver and clarabel; returns the active count.
fn check_against_clarabel(
    c: &Case,
    warm: &mut ActiveSetQp,
    cold: &mut ActiveSetQp,
    stats: &mut RefStats,
    what: &str,
) -> usize {
    let p = c.p();
    let r = clarabel_reference(&p).unwrap_or_else(|e| panic!("{what}: clarabel: {e}"));
    let reference = r.x.clone();
    let mut x = vec![0.0; c.n];
    cold.reset_warm_start();
    assert_eq!(
        cold.solve(&p, &mut x),
        QpStatus::Solved,
        "{what}: cold {c:?}"
    );
    let d = rel_diff(&x, &reference);
    assert!(
        d <= AGREE_TOL,
        "{what}: cold differs by {d:e}: {x:?} vs {reference:?}\n{c:?}"
    );
    assert_kkt(c, &x, cold, what);
    // Where clarabel's own point is feasible it must not beat the active-set objective.
    let raw_feasible = (0..c.m).all(|i| dot(c.row(i), &r.raw_x) <= c.b[i]);
    // Rounding of x at the 1e-12 level moves f by about |∇f|₁ times that much.
    let (f, f_raw) = (objective(c, &x), objective(c, &r.raw_x));
    let grad: Vec<f64> = mat_vec(c.n, &c.h, &x)
        .iter()
        .zip(&c.g)
        .map(|(a, b)| a + b)
        .collect();
    let grad1: f64 = grad.iter().map(|v| v.abs()).sum();
    let f_tol = 1e-10 * (1.0 + f.abs()) + 1e-12 * grad1 * inf_norm(&x).max(1.0);
    assert!(
        !raw_feasible || f_raw >= f - f_tol,
        "{what}: raw clarabel objective {f_raw:e} below {f:e}"
    );
    let raw_diff = rel_diff(&x, &r.raw_x);
    stats.cases += 1;
    stats.polished += usize::from(r.polished);
    if r.raw_status == "Solved" {
        stats.raw_solved_max_diff = stats.raw_solved_max_diff.max(raw_diff);
        stats.raw_solved_over_tol += usize::from(raw_diff > AGREE_TOL);
    } else {
        stats.raw_not_solved += 1;
    }
    stats.max_diff = stats.max_diff.max(d);
    let n_active = cold.active_set().len();
    let mut xw = vec![0.0; c.n];
    assert_eq!(
        warm.solve(&p, &mut xw),
        QpStatus::Solved,
        "{what}: warm {c:?}"
    );
    let d = rel_diff(&xw, &reference);
    assert!(
        d <= AGREE_TOL,
        "{what}: warm differs by {d:e}: {xw:?} vs {reference:?}"
    );
    assert_kkt(c, &xw, warm, what);
    n_active
}

#[test]
fn mpc_shape_agrees_with_clarabel_on_100k_cases() {
    let mut rng = ChaCha8Rng::seed_from_u64(25);
    let mut warm = ActiveSetQp::new(3, 12, 50);
    let mut cold = ActiveSetQp::new(3, 12, 50);
    let mut counts = [0usize; 4];
    let mut stats = RefStats::default();
    let cases = 100_000;
    for k in 0..cases {
        let c = mpc_case(&mut rng);
        let what = format!("mpc case {k}");
        let n_active = check_against_clarabel(&c, &mut warm, &mut cold, &mut stats, &what);
        counts[n_active] += 1;
    }
    let frac: Vec<f64> = counts.iter().map(|&c| c as f64 / cases as f64).collect();
    println!("mpc active-count fractions (0, 1, 2, 3): {frac:?}");
    println!("mpc reference: {stats:?}");
    // The generator is meant to exercise every active-set size.
    for (k, &f) in frac.iter().enumerate() {
        assert!(f > 0.05, "only {f} of the cases have {k} active rows");
    }
}

#[test]
fn generic_random_cases_agree_with_clarabel() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut warm = ActiveSetQp::new(6, 24, 200);
    let mut cold = ActiveSetQp::new(6, 24, 200);
    let mut stats = RefStats::default();
    for k in 0..20_000 {
        let n = rng.random_range(1..=6);
        let m = rng.random_range(0..=24);
        let c = generic_case(&mut rng, n, m);
        let what = format!("generic case {k}");
        check_against_clarabel(&c, &mut warm, &mut cold, &mut stats, &what);
    }
    println!("generic reference: {stats:?}");
}

#[test]
fn planted_degenerate_optima_are_recovered() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut warm = ActiveSetQp::new(6, 24, 200);
    let mut cold = ActiveSetQp::new(6, 24, 200);
    let mut stats = RefStats::default();
    for k in 0..10_000 {
        let n = rng.random_range(1..=6);
        let (c, xs) = planted_case(&mut rng, n);
        let what = format!("planted case {k}");
        check_against_clarabel(&c, &mut warm, &mut cold, &mut stats, &what);
        let mut x = vec![0.0; n];
        cold.reset_warm_start();
        assert_eq!(cold.solve(&c.p(), &mut x), QpStatus::Solved);
        let d = rel_diff(&x, &xs);
        assert!(d <= AGREE_TOL, "{what}: differs from planted x* by {d:e}");
    }
    println!("planted reference: {stats:?}");
}

#[test]
fn unconstrained_minimiser_when_no_bound_is_active() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut qp = ActiveSetQp::new(6, 24, 50);
    let mut checked = 0;
    for _ in 0..2_000 {
        let n = rng.random_range(1..=6);
        let mut c = generic_case(&mut rng, n, 0);
        let h = DMatrix::from_row_slice(n, n, &c.h);
        let g = nalgebra::DVector::from_column_slice(&c.g);
        let x_unc = -h.lu().solve(&g).expect("SPD is invertible");
        // Box rows |x_i| <= bound, loose for some cases, tight for others.
        let bound = inf_norm(x_unc.as_slice()) * rng.random_range(0.5..3.0);
        for i in 0..n {
            let mut e = vec![0.0; n];
            e[i] = 1.0;
            c.push_row(&e, bound);
            e[i] = -1.0;
            c.push_row(&e, bound);
        }
        let mut x = vec![0.0; n];
        assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
        let inside = inf_norm(x_unc.as_slice()) < bound * (1.0 - 1e-9);
        if inside {
            assert!(qp.active_set().is_empty(), "active {:?}", qp.active_set());
            let d = rel_diff(&x, x_unc.as_slice());
            assert!(d <= 1e-10, "unconstrained minimiser differs by {d:e}");
            checked += 1;
        } else {
            assert!(!qp.active_set().is_empty());
        }
    }
    assert!(checked > 500, "only {checked} unconstrained cases");
}

fn case_1d(h: f64, g: f64, rows: &[(f64, f64)]) -> Case {
    let mut c = Case {
        n: 1,
        m: 0,
        h: vec![h],
        g: vec![g],
        a: vec![],
        b: vec![],
    };
    for &(a, b) in rows {
        c.push_row(&[a], b);
    }
    c
}

#[test]
fn equal_bounds_and_parallel_rows_in_one_dimension() {
    let mut qp = ActiveSetQp::new(2, 8, 20);
    let mut x = [0.0];
    // x <= 1 and x >= 1 (equal bounds), minimiser of (x - 5)² pulled to 1 from either side.
    for g in [-5.0, 5.0, 0.0] {
        let c = case_1d(1.0, g, &[(1.0, 1.0), (-1.0, -1.0)]);
        assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
        assert!((x[0] - 1.0).abs() < 1e-14, "g = {g}: x = {}", x[0]);
        assert_eq!(qp.active_set().len(), 1);
    }
    // Parallel duplicates: x <= 1, 2x <= 2, 0.5x <= 0.5, x <= 3.
    let c = case_1d(
        2.0,
        -10.0,
        &[(1.0, 1.0), (2.0, 2.0), (0.5, 0.5), (1.0, 3.0)],
    );
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
    assert!((x[0] - 1.0).abs() < 1e-14);
    // Multiplier: 2x - 10 + λ a = 0 at x = 1 gives λ a = 8 whichever copy is active.
    let i = qp.active_set()[0];
    assert!((qp.multipliers()[0] * c.a[i] - 8.0).abs() < 1e-12);
    // Zero row with b >= 0 is always satisfied.
    let c = case_1d(1.0, -2.0, &[(0.0, 0.0), (0.0, 1.0)]);
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
    assert!((x[0] - 2.0).abs() < 1e-14);
}

#[test]
fn constraint_active_at_the_unconstrained_minimiser() {
    // Minimiser (1, 2) lies exactly on x + y <= 3 and x <= 1: zero multipliers.
    let h = vec![2.0, 0.0, 0.0, 2.0];
    let g = vec![-2.0, -4.0];
    let c = Case {
        n: 2,
        m: 3,
        h,
        g,
        a: vec![1.0, 1.0, 1.0, 0.0, 0.0, 1.0],
        b: vec![3.0, 1.0, 5.0],
    };
    let mut qp = ActiveSetQp::new(2, 3, 20);
    let mut x = [0.0; 2];
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
    assert!(rel_diff(&x, &[1.0, 2.0]) < 1e-14);
    // Warm start from an active set containing both tight rows must not change x.
    let c2 = Case {
        b: vec![2.5, 1.0, 5.0],
        ..c.clone()
    };
    assert_eq!(qp.solve(&c2.p(), &mut x), QpStatus::Solved);
    let reference = solve_clarabel(&c2.p()).unwrap();
    assert!(rel_diff(&x, &reference) < AGREE_TOL);
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
    assert!(rel_diff(&x, &[1.0, 2.0]) < 1e-14);
    assert_kkt(&c, &x, &qp, "tight at start");
}

#[test]
fn equal_u_bounds_pin_the_mpc_increments_to_zero() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut qp = ActiveSetQp::new(3, 12, 50);
    for _ in 0..200 {
        let mut c = mpc_case(&mut rng);
        // u_min = u_max = u_prev: rows 0..6 have b = 0.
        for i in 0..6 {
            c.b[i] = 0.0;
        }
        let mut x = [0.0; 3];
        assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
        assert!(inf_norm(&x) < 1e-12, "x = {x:?}");
        assert_kkt(&c, &x, &qp, "pinned");
    }
}

#[test]
fn infeasible_problems_are_reported_by_both_solvers() {
    let mut qp = ActiveSetQp::new(6, 30, 100);
    let mut x = [0.0];
    // x <= 0 and x >= 1.
    let c = case_1d(1.0, 0.3, &[(1.0, 0.0), (-1.0, -1.0)]);
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Infeasible);
    assert_eq!(solve_clarabel(&c.p()), Err(QpError::Infeasible));
    // 0 x <= -1.
    let c = case_1d(1.0, 0.3, &[(0.0, -1.0)]);
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Infeasible);
    // Planted Farkas certificate: Σ λᵢ aᵢ = 0 with Σ λᵢ bᵢ < 0, among random feasible rows.
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for k in 0..2_000 {
        let n = rng.random_range(1..=6);
        let m = rng.random_range(0..=12);
        let mut c = generic_case(&mut rng, n, m);
        let k_rows = rng.random_range(2..=n + 2);
        let mut sum = vec![0.0; n];
        let mut lam_b = 0.0;
        for _ in 0..k_rows - 1 {
            let row: Vec<f64> = (0..n).map(|_| normal(&mut rng)).collect();
            let lam = rng.random_range(0.2..3.0);
            let b = normal(&mut rng);
            for i in 0..n {
                sum[i] += lam * row[i];
            }
            lam_b += lam * b;
            c.push_row(&row, b);
        }
        // Last row with multiplier 1 closes the certificate with margin.
        let row: Vec<f64> = sum.iter().map(|v| -v).collect();
        c.push_row(&row, -lam_b - rng.random_range(0.1..2.0));
        let mut x = vec![0.0; n];
        qp.reset_warm_start();
        assert_eq!(
            qp.solve(&c.p(), &mut x),
            QpStatus::Infeasible,
            "case {k}: {c:?}"
        );
        assert_eq!(solve_clarabel(&c.p()), Err(QpError::Infeasible), "case {k}");
    }
    // MPC with u_prev far above u_max and small Δu steps: three steps cannot reach the band.
    let mut c = mpc_case(&mut ChaCha8Rng::seed_from_u64(1));
    let du = 0.1;
    for i in 0..3 {
        c.b[i] = -1.0; // u_max - u_prev
        c.b[3 + i] = 5.0; // u_prev - u_min
        c.b[6 + i] = du;
        c.b[9 + i] = du;
    }
    let mut x = [0.0; 3];
    let mut qp = ActiveSetQp::new(3, 12, 50);
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Infeasible);
    assert_eq!(solve_clarabel(&c.p()), Err(QpError::Infeasible));
    // Every horizon input must be <= u_max, so the first step alone must drop u by 1:
    // still infeasible with du = 0.9, feasible with du = 1.5.
    for (du, want) in [(0.9, QpStatus::Infeasible), (1.5, QpStatus::Solved)] {
        for i in 0..3 {
            c.b[6 + i] = du;
            c.b[9 + i] = du;
        }
        assert_eq!(qp.solve(&c.p(), &mut x), want, "du = {du}");
    }
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
    assert!(rel_diff(&x, &solve_clarabel(&c.p()).unwrap()) < AGREE_TOL);
}

#[test]
fn warm_start_keeps_the_answer_and_saves_iterations() {
    // Slowly varying g with constant H, as in a receding-horizon MPC.
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let base = mpc_case(&mut rng);
    let mut warm = ActiveSetQp::new(3, 12, 50);
    let mut cold = ActiveSetQp::new(3, 12, 50);
    let (mut it_warm, mut it_cold) = (0, 0);
    let mut c = base.clone();
    let xu0 = [4.0, -1.0, 2.0];
    for k in 0..2_000 {
        let t = k as f64 * 0.01;
        let xu = [
            xu0[0] * t.sin(),
            xu0[1] * (0.7 * t).cos(),
            xu0[2] * (1.3 * t).sin(),
        ];
        c.g = mat_vec(3, &base.h, &xu).iter().map(|v| -v).collect();
        let (mut xw, mut xc) = ([0.0; 3], [0.0; 3]);
        assert_eq!(warm.solve(&c.p(), &mut xw), QpStatus::Solved);
        cold.reset_warm_start();
        assert_eq!(cold.solve(&c.p(), &mut xc), QpStatus::Solved);
        assert!(rel_diff(&xw, &xc) < 1e-10, "step {k}: {xw:?} vs {xc:?}");
        it_warm += warm.last_iterations();
        it_cold += cold.last_iterations();
    }
    println!("iterations over 2000 steps: warm {it_warm}, cold {it_cold}");
    assert!(it_cold > 1000, "the sequence hardly touches the bounds");
    assert!(it_warm * 3 < it_cold, "warm {it_warm} vs cold {it_cold}");
}

#[test]
fn hessian_change_is_detected_in_the_same_buffer() {
    let mut qp = ActiveSetQp::new(2, 0, 10);
    let mut c = Case {
        n: 2,
        m: 0,
        h: vec![2.0, 0.0, 0.0, 2.0],
        g: vec![-2.0, -4.0],
        a: vec![],
        b: vec![],
    };
    let mut x = [0.0; 2];
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
    assert!(rel_diff(&x, &[1.0, 2.0]) < 1e-15);
    c.h[3] = 4.0;
    assert_eq!(qp.solve(&c.p(), &mut x), QpStatus::Solved);
    assert!(rel_diff(&x, &[1.0, 1.0]) < 1e-15, "{x:?}");
    assert_eq!(
        solve_clarabel(&c.p()).map(|v| rel_diff(&v, &[1.0, 1.0]) < 1e-9),
        Ok(true)
    );
}

#[test]
fn iteration_limit_is_reported() {
    // Minimiser (5, 5) outside x <= 0, y <= 0: two additions needed.
    let c = Case {
        n: 2,
        m: 2,
        h: vec![1.0, 0.0, 0.0, 1.0],
        g: vec![-5.0, -5.0],
        a: vec![1.0, 0.0, 0.0, 1.0],
        b: vec![0.0, 0.0],
    };
    let mut x = [0.0; 2];
    for (limit, want) in [
        (0, QpStatus::IterationLimit),
        (1, QpStatus::IterationLimit),
        (2, QpStatus::Solved),
    ] {
        let mut qp = ActiveSetQp::new(2, 2, limit);
        assert_eq!(qp.solve(&c.p(), &mut x), want, "limit {limit}");
        assert!(qp.last_iterations() <= limit);
    }
    assert!(inf_norm(&x) < 1e-15, "{x:?}");
}

#[test]
fn invalid_problems_are_rejected_with_named_fields() {
    let mut qp = ActiveSetQp::new(2, 2, 10);
    let good = Case {
        n: 2,
        m: 1,
        h: vec![1.0, 0.0, 0.0, 1.0],
        g: vec![0.0, 0.0],
        a: vec![1.0, 1.0],
        b: vec![1.0],
    };
    let mut x = [7.0; 2];
    let bad_cases: Vec<(Case, usize, QpError)> = vec![
        (
            Case {
                h: vec![1.0, 2.0, 2.0, 1.0],
                ..good.clone()
            },
            2,
            QpError::NotPositiveDefinite {
                pivot: 1,
                value: -3.0,
            },
        ),
        (
            Case {
                h: vec![1.0, 0.5, 0.0, 1.0],
                ..good.clone()
            },
            2,
            QpError::NotSymmetric {
                row: 0,
                col: 1,
                diff: 0.5,
            },
        ),
        (
            Case {
                g: vec![0.0, f64::NAN],
                ..good.clone()
            },
            2,
            QpError::NonFinite {
                field: "g",
                index: 1,
            },
        ),
        (
            Case {
                b: vec![],
                ..good.clone()
            },
            2,
            QpError::Length {
                field: "b",
                got: 0,
                expected: 1,
            },
        ),
        (
            good.clone(),
            3,
            QpError::Length {
                field: "x",
                got: 3,
                expected: 2,
            },
        ),
        (
            Case {
                m: 3,
                a: vec![0.0; 6],
                b: vec![0.0; 3],
                ..good.clone()
            },
            2,
            QpError::TooLarge {
                field: "m",
                got: 3,
                max: 2,
            },
        ),
    ];
    for (c, x_len, err) in bad_cases {
        assert_eq!(qp.check(&c.p(), x_len), Err(err.clone()));
        let mut xv = vec![7.0; x_len];
        assert_eq!(qp.solve(&c.p(), &mut xv), QpStatus::InvalidProblem, "{err}");
        assert!(xv.iter().all(|&v| v == 7.0), "x was written for {err}");
    }
    let empty = QpProblem {
        n: 0,
        m: 0,
        h: &[],
        g: &[],
        a: &[],
        b: &[],
    };
    assert_eq!(empty.validate(), Err(QpError::NoVariables));
    assert_eq!(solve_clarabel(&empty), Err(QpError::NoVariables));
    // The solver still works after rejecting invalid input.
    assert_eq!(qp.solve(&good.p(), &mut x), QpStatus::Solved);
    assert!(inf_norm(&x) < 1e-15, "{x:?}");
    let msg = QpError::TooLarge {
        field: "m",
        got: 3,
        max: 2,
    }
    .to_string();
    assert!(msg.contains("field `m`") && msg.contains("m <= 2"), "{msg}");
}
