//! The mismatch finder on a 16 s, 5 kHz recording (80 000 samples), every candidate.
//! Target: 3 s on one core (`taskset -c 0 cargo bench -p control --bench diagnose`).
//!
//! The recording is 000's stage model plus a hidden 3-sample delay and 3 % creep
//! (τ = 2 s), under a multi-sine with ±0.05 V of broadband command, 10 nm of sensor
//! noise and 16-bit quantisation: the finder runs three rounds (two findings and the
//! round that finds nothing more), the longest path it takes.

use std::hint::black_box;
use std::time::Duration;

use control::diagnose::{DiagnoseOptions, diagnose};
use control::model::{ExtensionSpec, Model};
use criterion::Criterion;

const TS_S: f64 = 2e-4;

fn recording() -> (Model, Vec<f64>, Vec<f64>) {
    let model = Model::from_json(include_str!("../../examples/ming2018-stage.json")).unwrap();
    let n = (16.0 / TS_S) as usize;
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let u: Vec<f64> = (0..n)
        .map(|k| {
            let t = k as f64 * TS_S;
            let m: f64 = [0.3, 1.1, 2.3, 4.7]
                .iter()
                .map(|f| (2.0 * std::f64::consts::PI * f * t).sin())
                .sum::<f64>()
                / 4.0;
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let r = (s >> 11) as f64 / (1u64 << 53) as f64;
            5.0 + 4.0 * m + 0.05 * (2.0 * r - 1.0)
        })
        .collect();
    let truth = model
        .with_extra(&[
            ExtensionSpec::InputDelay { samples: 3 },
            ExtensionSpec::Creep {
                tau_s: 2.0,
                gain: 0.03,
            },
            ExtensionSpec::SensorNoise {
                rms: 0.001,
                seed: 5,
            },
        ])
        .unwrap();
    let lsb = 10.0 / 65536.0;
    let y = truth
        .simulate(&u)
        .unwrap()
        .iter()
        .map(|v| (v / lsb).round() * lsb)
        .collect();
    (model, u, y)
}

fn bench(c: &mut Criterion) {
    let (model, u, y) = recording();
    let d = diagnose(
        &model,
        TS_S,
        &u,
        &y,
        DiagnoseOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let names: Vec<_> = d.findings.iter().map(|f| f.effect).collect();
    eprintln!("findings: {names:?}");
    let mut g = c.benchmark_group("diagnose");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(30));
    g.bench_function("all_candidates_16s_5khz", |b| {
        b.iter(|| {
            diagnose(
                black_box(&model),
                TS_S,
                black_box(&u),
                black_box(&y),
                DiagnoseOptions::default(),
                &mut |_| {},
            )
            .unwrap()
        })
    });
    g.finish();
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
