//! Benchmarks the active-set QP solver on MPC-shaped problems (000 eq. 25, Nc = 3:
//! 3 variables, 12 rows) against clarabel.
//!
//! Criterion measures the per-solve time distribution; a plain timing loop over
//! 100 000 varied problems then prints p50 / p99 / p99.9 / max of single solves,
//! since the real-time budget is about the tail, not the mean.

use std::hint::black_box;
use std::time::{Duration, Instant};

use control::qp::{ActiveSetQp, QpProblem, QpStatus, solve_clarabel};
use criterion::{Criterion, criterion_main};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

const N: usize = 3;
const M: usize = 12;

/// One MPC-shaped QP, owned.
#[derive(Clone)]
struct Case {
    h: [f64; N * N],
    g: [f64; N],
    a: [f64; M * N],
    b: [f64; M],
}

impl Case {
    fn p(&self) -> QpProblem<'_> {
        QpProblem {
            n: N,
            m: M,
            h: &self.h,
            g: &self.g,
            a: &self.a,
            b: &self.b,
        }
    }
}

fn log_uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    10f64.powf(rng.random_range(lo.log10()..hi.log10()))
}

/// SPD Hessian with condition number `kappa` and scale `scale`.
fn random_spd(rng: &mut ChaCha8Rng, kappa: f64, scale: f64) -> [f64; N * N] {
    let gauss = DMatrix::from_fn(N, N, |_, _| rng.sample::<f64, _>(StandardNormal));
    let q = gauss.qr().q();
    let eig = DVector::from_vec(vec![1.0, kappa.powf(rng.random::<f64>()), kappa]);
    let h = &q * DMatrix::from_diagonal(&eig) * q.transpose() * scale;
    let mut out = [0.0; N * N];
    for i in 0..N {
        for j in 0..N {
            out[i * N + j] = 0.5 * (h[(i, j)] + h[(j, i)]);
        }
    }
    out
}

/// Rows ±L (u bounds through the cumulative sum) and ±I (Δu bounds).
fn mpc_rows() -> [f64; M * N] {
    let mut a = [0.0; M * N];
    for i in 0..N {
        for j in 0..N {
            let l = if j <= i { 1.0 } else { 0.0 };
            let e = if j == i { 1.0 } else { 0.0 };
            a[i * N + j] = l;
            a[(N + i) * N + j] = -l;
            a[(2 * N + i) * N + j] = e;
            a[(3 * N + i) * N + j] = -e;
        }
    }
    a
}

fn mpc_b(u_min_v: f64, u_max_v: f64, u_prev_v: f64, du_max_v: f64) -> [f64; M] {
    let mut b = [0.0; M];
    for i in 0..N {
        b[i] = u_max_v - u_prev_v;
        b[N + i] = u_prev_v - u_min_v;
        b[2 * N + i] = du_max_v;
        b[3 * N + i] = du_max_v;
    }
    b
}

fn minus_h_times(h: &[f64; N * N], x: &[f64; N]) -> [f64; N] {
    let mut g = [0.0; N];
    for i in 0..N {
        g[i] = -(0..N).map(|j| h[i * N + j] * x[j]).sum::<f64>();
    }
    g
}

/// Independent random problems: new Hessian, bounds and minimiser every time.
fn independent_cases(count: usize, seed: u64) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a = mpc_rows();
    (0..count)
        .map(|_| {
            let kappa = log_uniform(&mut rng, 3.0, 1e5);
            let scale = log_uniform(&mut rng, 1e-2, 1e3);
            let h = random_spd(&mut rng, kappa, scale);
            let u_max_v = rng.random_range(1.0..10.0);
            let u_min_v = -rng.random_range(0.0..10.0);
            let u_prev_v = rng.random_range(u_min_v..u_max_v);
            let du_max_v = rng.random_range(0.05..3.0);
            let spread = log_uniform(&mut rng, 0.05, 20.0);
            let xu = [0; N].map(|_| rng.sample::<f64, _>(StandardNormal) * spread);
            Case {
                h,
                g: minus_h_times(&h, &xu),
                a,
                b: mpc_b(u_min_v, u_max_v, u_prev_v, du_max_v),
            }
        })
        .collect()
}

/// A receding-horizon sequence: constant Hessian, a reference that sweeps past the
/// bounds, and the previous input following the first planned increment.
fn receding_cases(count: usize, seed: u64) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let h = random_spd(&mut rng, 1e3, 10.0);
    let a = mpc_rows();
    let (u_min_v, u_max_v, du_max_v) = (-5.0, 5.0, 0.5);
    let mut u_prev_v = 0.0;
    let mut qp = ActiveSetQp::new(N, M, 50);
    let mut x = [0.0; N];
    (0..count)
        .map(|k| {
            let t = k as f64 * 2e-3;
            let target = 8.0 * t.sin() + 0.3 * rng.sample::<f64, _>(StandardNormal);
            let xu = [0.6, 0.3, 0.1].map(|w| w * (target - u_prev_v));
            let c = Case {
                h,
                g: minus_h_times(&h, &xu),
                a,
                b: mpc_b(u_min_v, u_max_v, u_prev_v, du_max_v),
            };
            if qp.solve(&c.p(), &mut x) == QpStatus::Solved {
                u_prev_v = (u_prev_v + x[0]).clamp(u_min_v, u_max_v);
            }
            c
        })
        .collect()
}

fn bench_qp(c: &mut Criterion) {
    let independent = independent_cases(1000, 1);
    let receding = receding_cases(1000, 2);
    let mut x = [0.0; N];

    let mut qp = ActiveSetQp::new(N, M, 50);
    let mut k = 0;
    c.bench_function("qp/active_set/independent_warm", |b| {
        b.iter(|| {
            k = (k + 1) % independent.len();
            black_box(qp.solve(black_box(&independent[k].p()), &mut x))
        })
    });
    c.bench_function("qp/active_set/independent_cold", |b| {
        b.iter(|| {
            k = (k + 1) % independent.len();
            qp.reset_warm_start();
            black_box(qp.solve(black_box(&independent[k].p()), &mut x))
        })
    });
    c.bench_function("qp/active_set/receding_warm", |b| {
        b.iter(|| {
            k = (k + 1) % receding.len();
            black_box(qp.solve(black_box(&receding[k].p()), &mut x))
        })
    });
    c.bench_function("qp/clarabel_default/independent", |b| {
        b.iter(|| {
            k = (k + 1) % independent.len();
            black_box(clarabel_default(black_box(&independent[k])))
        })
    });
    c.bench_function("qp/solve_clarabel/independent", |b| {
        b.iter(|| {
            k = (k + 1) % independent.len();
            black_box(solve_clarabel(black_box(&independent[k].p())))
        })
    });
    tail_latency();
}

/// Prints percentiles of single-solve times (ns resolution from `Instant`).
fn report(name: &str, mut t_ns: Vec<u64>, iterations: Option<&[usize]>) {
    t_ns.sort_unstable();
    let q = |f: f64| t_ns[((t_ns.len() as f64 * f) as usize).min(t_ns.len() - 1)] as f64 * 1e-3;
    print!(
        "{name:<34} n={:<6} p50 {:>7.3} us  p99 {:>7.3} us  p99.9 {:>7.3} us  max {:>8.3} us",
        t_ns.len(),
        q(0.5),
        q(0.99),
        q(0.999),
        *t_ns.last().unwrap_or(&0) as f64 * 1e-3
    );
    if let Some(it) = iterations {
        let max = it.iter().max().copied().unwrap_or(0);
        let mean = it.iter().sum::<usize>() as f64 / it.len().max(1) as f64;
        print!("  iterations mean {mean:.2} max {max}");
    }
    println!();
}

fn time_active_set(cases: &[Case], cold: bool) -> (Vec<u64>, Vec<usize>) {
    let mut qp = ActiveSetQp::new(N, M, 50);
    let mut x = [0.0; N];
    let mut t = Vec::with_capacity(cases.len());
    let mut it = Vec::with_capacity(cases.len());
    for c in cases {
        if cold {
            qp.reset_warm_start();
        }
        let p = c.p();
        let start = Instant::now();
        let status = qp.solve(black_box(&p), &mut x);
        t.push(start.elapsed().as_nanos() as u64);
        black_box((status, x));
        it.push(qp.last_iterations());
    }
    (t, it)
}

/// Per problem, the fastest of `repeats` solves from the same solver state: removes
/// preemption noise from the shared machine, leaving the algorithm's own spread.
fn time_active_set_min(cases: &[Case], cold: bool, repeats: usize) -> Vec<u64> {
    let mut qp = ActiveSetQp::new(N, M, 50);
    let mut x = [0.0; N];
    let mut t = Vec::with_capacity(cases.len());
    for c in cases {
        if cold {
            qp.reset_warm_start();
        }
        let p = c.p();
        let mut best = u64::MAX;
        let mut trial = qp.clone();
        for _ in 0..repeats {
            trial.clone_from(&qp);
            let start = Instant::now();
            let status = trial.solve(black_box(&p), &mut x);
            best = best.min(start.elapsed().as_nanos() as u64);
            black_box((status, x));
        }
        qp.clone_from(&trial);
        t.push(best);
    }
    t
}

/// clarabel at its default settings, raw, as an MPC would call it (setup included).
fn clarabel_default(c: &Case) -> Vec<f64> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SupportedConeT};
    let upper: Vec<[f64; N]> = (0..N)
        .map(|i| [0, 1, 2].map(|j| if j >= i { c.h[i * N + j] } else { 0.0 }))
        .collect();
    let rows: Vec<[f64; N]> = (0..M).map(|i| [0, 1, 2].map(|j| c.a[i * N + j])).collect();
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .expect("default settings are valid");
    let cones = [SupportedConeT::NonnegativeConeT(M)];
    let mut solver = DefaultSolver::new(
        &CscMatrix::from(&upper),
        &c.g,
        &CscMatrix::from(&rows),
        &c.b,
        &cones,
        settings,
    )
    .expect("MPC-shaped data is well formed");
    solver.solve();
    solver.solution.x.clone()
}

fn time_clarabel(cases: &[Case], solve: impl Fn(&Case)) -> Vec<u64> {
    cases
        .iter()
        .map(|c| {
            let start = Instant::now();
            solve(black_box(c));
            start.elapsed().as_nanos() as u64
        })
        .collect()
}

fn tail_latency() {
    let independent = independent_cases(100_000, 3);
    let receding = receding_cases(100_000, 4);
    println!("\nsingle-solve latency over varied MPC-shaped problems (n = 3, m = 12):");
    let (t, it) = time_active_set(&independent, false);
    report("active set, independent, warm", t, Some(&it));
    let (t, it) = time_active_set(&independent, true);
    report("active set, independent, cold", t, Some(&it));
    let (t, it) = time_active_set(&receding, false);
    report("active set, receding, warm", t, Some(&it));
    let (t, it) = time_active_set(&receding, true);
    report("active set, receding, cold", t, Some(&it));
    println!("fastest of 5 repeats per problem (same solver state), to remove preemption noise:");
    report(
        "active set, independent, warm",
        time_active_set_min(&independent, false, 5),
        None,
    );
    report(
        "active set, independent, cold",
        time_active_set_min(&independent, true, 5),
        None,
    );
    report(
        "active set, receding, warm",
        time_active_set_min(&receding, false, 5),
        None,
    );
    // clarabel is ~100x slower; 20 000 solves give a stable p99.9.
    let few = &independent[..20_000];
    let t = time_clarabel(few, |c| {
        black_box(clarabel_default(c));
    });
    report("clarabel default settings, raw", t, None);
    let t = time_clarabel(few, |c| {
        black_box(solve_clarabel(&c.p())).ok();
    });
    report("solve_clarabel (1e-10 + polish)", t, None);
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(50)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
}

/// The criterion group; its generated entry function carries no doc comment.
#[allow(missing_docs)]
mod group {
    criterion::criterion_group! {
        name = benches;
        config = super::config();
        targets = super::bench_qp
    }
}
criterion_main!(group::benches);
