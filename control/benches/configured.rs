//! A controller built from a configuration file against the loop it wraps: the enum
//! dispatch of `ConfiguredController::step` must cost nothing measurable. Also the
//! parameter swap `adopt_state`, which the real-time loop calls inside a tick.

use control::controller::Controller;
use control::controller_config::{ConfiguredController, ControllerConfig};
use control::model::Model;
use criterion::{Criterion, Throughput};
use std::hint::black_box;
use std::time::Duration;

const N: usize = 100_000;

fn example(name: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn build(config: &str, model: &Model) -> ConfiguredController {
    ControllerConfig::from_json(&example(config))
        .unwrap()
        .build(model)
        .unwrap()
}

/// `N` steps of `c` against a measurement that lags the reference, like a tracking loop.
#[inline(always)]
fn drive<C: Controller>(c: &mut C, r: &[f64]) -> f64 {
    let p = c.preview();
    c.reset();
    let mut acc = 0.0;
    for k in 0..N {
        acc += c.step(&r[k..=k + p], 0.9 * r[k]);
    }
    acc
}

fn bench(c: &mut Criterion) {
    let ming = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let yang = Model::from_json(&example("yang2014-stage.json")).unwrap();
    // 1 Hz sines: 50 um peak to peak in sensor volts at 5 kHz, 15 um at 20 kHz.
    let r_ming: Vec<f64> = (0..N + 8)
        .map(|k| 2.5 * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / 5000.0).cos()))
        .collect();
    let r_yang: Vec<f64> = (0..N + 8)
        .map(|k| 7.5 * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / 20_000.0).cos()))
        .collect();

    let mut group = c.benchmark_group("configured");
    group.throughput(Throughput::Elements(N as u64));
    for (name, model, r) in [
        ("ff-mpc-i.json", &ming, &r_ming),
        ("pi-hc-is-sp.json", &yang, &r_yang),
    ] {
        let configured = build(name, model);
        let label = name.trim_end_matches(".json");
        group.bench_function(format!("{label}/configured"), |b| {
            let mut ctrl = configured.clone();
            b.iter(|| black_box(drive(&mut ctrl, r)))
        });
        group.bench_function(format!("{label}/loop_itself"), |b| {
            match configured.clone() {
                ConfiguredController::Mpc(mut l) => b.iter(|| black_box(drive(&mut l, r))),
                ConfiguredController::Pi(mut l) => b.iter(|| black_box(drive(&mut l, r))),
                ConfiguredController::OpenLoop(mut l) => b.iter(|| black_box(drive(&mut l, r))),
            }
        });
    }
    group.finish();

    let mut group = c.benchmark_group("adopt_state");
    for (name, model, r) in [
        ("ff-mpc-i-constrained.json", &ming, &r_ming),
        ("pi-hc-is-sp.json", &yang, &r_yang),
    ] {
        let mut old = build(name, model);
        let p = old.preview();
        for k in 0..1000 {
            old.step(&r[k..=k + p], 0.9 * r[k]);
        }
        let mut new = build(name, model);
        group.bench_function(name.trim_end_matches(".json"), |b| {
            b.iter(|| black_box(new.adopt_state(black_box(&old))))
        });
    }
    group.finish();
}

fn main() {
    let mut c = Criterion::default()
        .measurement_time(Duration::from_secs(4))
        .configure_from_args();
    bench(&mut c);
    c.final_summary();
}
