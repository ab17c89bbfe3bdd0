//! Cost of one constrained MPC step (000 eq 25) on 000's plant.
//!
//! The constrained MPC (Np = 4, Nc = 3, Q0 = 1, R0 = 0.1, u ∈ [0, 10] V,
//! Δu ∈ [−0.1, 0.1] V per sample) runs in closed loop on the repaired 000 model
//! along a trajectory of set-point steps, a 20 Hz triangle raster and 000's complex
//! signal (eq 32) scaled past the reachable range, so the rate and input bounds are
//! active part of the time. A timing loop prints the median, p99 and p99.9 of one
//! step for the active-set backend and the clarabel reference; criterion then times
//! the active-set step. The unconstrained closed-loop throughput is in `closed_loop.rs`.

use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Instant;

use control::controller::{Controller, Mpc, MpcConfig, MpcConstraints, MpcLoop, QpBackend};
use control::hysteresis::PrandtlIshlinskii;
use control::plants;
use control::scenario::{HammersteinPlant, Plant};
use criterion::Criterion;

const TS_S: f64 = plants::MING2018_TS_S;

/// Steps, a triangle raster and 000 eq 32 (f_max = 9 Hz, scaled to 0..11 µm, above the 8.4 µm reach).
fn trajectory() -> Vec<f64> {
    let mut r = Vec::new();
    for &sp in &[0.5, 6.0, 2.0, 8.2, 0.0, 4.0] {
        r.extend(std::iter::repeat_n(sp, 1000));
    }
    let (lo, hi, f_hz) = (0.2, 8.0, 20.0);
    for k in 0..10_000 {
        let phase = (k as f64 * TS_S * f_hz).fract();
        let tri = if phase < 0.5 {
            2.0 * phase
        } else {
            2.0 - 2.0 * phase
        };
        r.push(lo + (hi - lo) * tri);
    }
    let f = 9.0;
    for k in 0..10_000 {
        let t = k as f64 * TS_S;
        let cs = 0.77 * (1.0 - (2.0 * PI * f * t / 9.0).cos())
            + 0.69 * (1.0 - (10.0 * PI * f * t / 9.0).cos())
            + 1.05 * (1.0 - (2.0 * PI * f * t).cos());
        r.push(2.2 * cs);
    }
    r
}

/// The stage as the scenario runner simulates it, `[P-I →] G` with the repaired 000 model.
fn plant(hyst: Option<PrandtlIshlinskii>) -> HammersteinPlant {
    HammersteinPlant::new(hyst, plants::ming2018_repaired())
}

fn constrained(backend: QpBackend) -> MpcLoop {
    let cfg = MpcConfig::new(4, 3, 1.0, 0.1).unwrap();
    let cons = MpcConstraints::new(0.0, 10.0, -0.1, 0.1)
        .unwrap()
        .with_backend(backend);
    MpcLoop::new(
        Mpc::new(&plants::ming2018_repaired(), cfg, Some(cons)).unwrap(),
        None,
        None,
    )
    .unwrap()
}

/// One pass of the trajectory timing every step; returns (step times in µs, steps with an active bound, fallbacks, max iterations).
fn timed_pass(ctrl: &mut MpcLoop, r: &[f64], times: &mut Vec<f64>) -> (usize, u64, usize) {
    ctrl.reset();
    let mut plant = plant(None);
    let mut win = [0.0; 5];
    let (mut active, mut max_iter) = (0, 0);
    let last = r.len() - 1;
    for k in 0..r.len() {
        for (i, w) in win.iter_mut().enumerate() {
            *w = r[(k + i).min(last)];
        }
        let y = plant.measure();
        let t0 = Instant::now();
        let u = ctrl.step(black_box(&win), black_box(y));
        times.push(t0.elapsed().as_secs_f64() * 1e6);
        plant.apply(u);
        active += usize::from(ctrl.mpc().last_active_constraints() > 0);
        max_iter = max_iter.max(ctrl.mpc().last_qp_iterations());
    }
    (active, ctrl.mpc().fallbacks(), max_iter)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn report_percentiles() {
    let r = trajectory();
    for (name, backend, passes) in [
        ("active-set", QpBackend::ActiveSet, 10),
        ("clarabel", QpBackend::Clarabel, 1),
    ] {
        let mut ctrl = constrained(backend);
        let mut times = Vec::with_capacity(r.len() * passes);
        timed_pass(&mut ctrl, &r, &mut Vec::new()); // warm-up
        let mut stats = (0, 0, 0);
        for _ in 0..passes {
            stats = timed_pass(&mut ctrl, &r, &mut times);
        }
        times.sort_by(f64::total_cmp);
        println!(
            "constrained MPC step, {name}: n = {}, median {:.3} µs, p99 {:.3} µs, p99.9 {:.3} µs, max {:.3} µs; \
             bound active in {:.1} % of steps, fallbacks {}, max active-set iterations {}",
            times.len(),
            percentile(&times, 0.5),
            percentile(&times, 0.99),
            percentile(&times, 0.999),
            times[times.len() - 1],
            100.0 * stats.0 as f64 / r.len() as f64,
            stats.1,
            stats.2,
        );
    }
}

fn bench(c: &mut Criterion) {
    let r = trajectory();
    let last = r.len() - 1;
    let mut g = c.benchmark_group("constrained_mpc");
    {
        let mut ctrl = constrained(QpBackend::ActiveSet);
        let mut plant = plant(None);
        let mut k = 0;
        let mut win = [0.0; 5];
        g.bench_function("active_set_step_in_closed_loop", |b| {
            b.iter(|| {
                for (i, w) in win.iter_mut().enumerate() {
                    *w = r[(k + i).min(last)];
                }
                let u = ctrl.step(&win, plant.measure());
                plant.apply(u);
                k = if k == last { 0 } else { k + 1 };
            })
        });
    }
    g.finish();
}

fn main() {
    // The percentile report runs only under `cargo bench`, not when tests build and smoke-run benches.
    if std::env::args().any(|a| a == "--bench") {
        report_percentiles();
    }
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
