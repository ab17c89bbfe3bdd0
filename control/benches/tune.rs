//! The gain search: candidate closed-loop simulations per second, on all cores (the
//! whole search) and on one (a single candidate).
//!
//! The problem is `piezolab retune`'s on 000's stage with a found 3-sample input delay:
//! FF+MPC+I (the inverse multiplicative feedforward on the stage's P-I, Np = 4),
//! two references (10 and 20 Hz sines, 0.5 s each at 5 kHz). Each candidate is a
//! build, the margins on 1000 frequencies and 5000 closed-loop samples.
//! `cargo bench -p control --bench tune`; criterion's throughput is in candidates.

use std::hint::black_box;
use std::time::Duration;

use control::controller_config::ControllerConfig;
use control::model::{ExtensionSpec, Model};
use control::tune::{Gains, TuneOptions, TuneReference, Tuner};
use criterion::{Criterion, Throughput};

fn problem() -> (Model, ControllerConfig, Vec<TuneReference>) {
    let model = Model::from_json(include_str!("../../examples/ming2018-stage.json"))
        .unwrap()
        .with_extra(&[ExtensionSpec::InputDelay { samples: 3 }])
        .unwrap();
    let base = ControllerConfig::from_json(include_str!("../../examples/ff-mpc-i.json")).unwrap();
    let fs = model.sample_rate_hz();
    let refs = [10.0, 20.0]
        .map(|f| {
            let r = (0..(0.5 * fs) as usize)
                .map(|k| 5.0 + 2.0 * (2.0 * std::f64::consts::PI * f * k as f64 / fs).sin())
                .collect();
            TuneReference::new(r, (0.1 * fs) as usize)
        })
        .to_vec();
    (model, base, refs)
}

fn bench(c: &mut Criterion) {
    let (model, base, refs) = problem();
    let tuner = Tuner::new(&model, &base, refs, TuneOptions::default()).unwrap();
    let report = tuner.run(&mut |_| {});
    let best = report.best.as_ref().unwrap();
    eprintln!(
        "{} candidates; own {:.5} V -> {} {:.5} V",
        report.evaluated, report.base.cost, best.gains, best.cost
    );
    let mut g = c.benchmark_group("tune");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(20));
    g.throughput(Throughput::Elements(report.evaluated as u64));
    g.bench_function("search_all_cores", |b| {
        b.iter(|| black_box(&tuner).run(&mut |_| {}))
    });
    let own = Gains::of(&base.file().controller).unwrap();
    g.throughput(Throughput::Elements(1));
    g.bench_function("one_candidate", |b| {
        b.iter(|| black_box(&tuner).evaluate(black_box(&own), true))
    });
    g.finish();
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
