//! Closed-loop throughput: 000's FF + MPC + integral on the 000 plant (Table 1 P-I
//! followed by the repaired eq-4 dynamics), samples per second on one core.

use control::controller::{
    Controller, IntegralCompensator, IntegralConfig, InverseMultiplicativeFf, Mpc, MpcConfig,
    MpcLoop,
};
use control::hysteresis::PrandtlIshlinskii;
use control::plants;
use control::scenario::{HammersteinPlant, Plant};
use criterion::{Criterion, Throughput};
use std::hint::black_box;

const TS_S: f64 = 1.0 / 5000.0;
const N: usize = 100_000;

fn proposed() -> MpcLoop {
    let g = plants::ming2018_repaired();
    let mpc = Mpc::new(&g, MpcConfig::new(4, 3, 1.0, 0.1).unwrap(), None).unwrap();
    let integral = IntegralCompensator::new(IntegralConfig::new(350.0, TS_S).unwrap());
    let ff = InverseMultiplicativeFf::new(PrandtlIshlinskii::ming2018_table1()).unwrap();
    MpcLoop::new(mpc, Some(integral), Some(ff.into())).unwrap()
}

fn bench(c: &mut Criterion) {
    let g = plants::ming2018_repaired();
    // 1 Hz sine of 50 um peak to peak in sensor volts, padded for the preview of 4.
    let r: Vec<f64> = (0..N + 4)
        .map(|k| 2.5 * (1.0 - (2.0 * std::f64::consts::PI * k as f64 * TS_S).cos()))
        .collect();
    let mut group = c.benchmark_group("closed_loop");
    group.throughput(Throughput::Elements(N as u64));
    group.bench_function("ff_mpc_i_000_plant", |b| {
        let mut plant =
            HammersteinPlant::new(Some(PrandtlIshlinskii::ming2018_table1()), g.clone());
        let mut ctrl = proposed();
        b.iter(|| {
            plant.reset();
            ctrl.reset();
            let mut acc = 0.0;
            for k in 0..N {
                let y = plant.measure();
                let u = ctrl.step(&r[k..k + 5], y).clamp(0.0, 10.0);
                plant.apply(u);
                acc += y;
            }
            black_box(acc)
        })
    });
    // The two halves alone, to show where a sample's time goes.
    group.bench_function("plant_only", |b| {
        let mut plant =
            HammersteinPlant::new(Some(PrandtlIshlinskii::ming2018_table1()), g.clone());
        b.iter(|| {
            plant.reset();
            let mut acc = 0.0;
            for &u in &r[..N] {
                acc += plant.measure();
                plant.apply(u);
            }
            black_box(acc)
        })
    });
    group.bench_function("controller_only", |b| {
        let mut ctrl = proposed();
        b.iter(|| {
            ctrl.reset();
            let mut acc = 0.0;
            for k in 0..N {
                acc += ctrl.step(&r[k..k + 5], 0.9 * r[k]);
            }
            black_box(acc)
        })
    });
    group.finish();
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
