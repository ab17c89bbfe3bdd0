//! `piezolab simulate` end to end on a 1 000 000-sample recording: read the CSV
//! (t, u), simulate a P-I + 6-state model, write the CSV (t, u, y).
//!
//! It runs the same library calls as the subcommand (`read_recording`,
//! `Model::simulate`, `write_recording`), without the process start; `read_only_1M`,
//! `simulate_only_1M` and `write_only_1M` time its three parts alone.

use std::hint::black_box;

use control::model::{
    DynamicsSpec, HysteresisSpec, InputSpec, MODEL_FORMAT, Model, ModelFile, OutputSpec,
};
use criterion::{Criterion, criterion_main};
use server::recording::{Column, Mapping, Recording, read_recording, write_recording};

const ROWS: usize = 1_000_000;
const FS_HZ: f64 = 5000.0;

fn model() -> Model {
    let g = control::plants::ming2018_repaired();
    let pi = control::hysteresis::PrandtlIshlinskii::ming2018_table1();
    let n = g.order();
    Model::new(ModelFile {
        format: MODEL_FORMAT.into(),
        sample_rate_hz: FS_HZ,
        input: InputSpec {
            unit: "V".into(),
            min: -10.0,
            max: 10.0,
        },
        output: OutputSpec { unit: "V".into() },
        hysteresis: Some(HysteresisSpec::PrandtlIshlinskii {
            thresholds: pi.thresholds().to_vec(),
            weights: pi.weights().to_vec(),
        }),
        dynamics: DynamicsSpec::DiscreteStateSpace {
            a: g.a_flat().chunks_exact(n).map(<[f64]>::to_vec).collect(),
            b: g.b_flat().to_vec(),
            c: g.c_flat().to_vec(),
            d: g.d(),
        },
        extensions: Vec::new(),
    })
    .expect("valid model")
}

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("piezolab-sim-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let input = dir.join("input.csv");
    let out = dir.join("out.csv");
    let u: Vec<f64> = (0..ROWS)
        .map(|k| (5.0 * (2.0 * std::f64::consts::PI * k as f64 / FS_HZ).sin() * 1e6).round() / 1e6)
        .collect();
    let rec = Recording::new(FS_HZ, 0.0, vec![Column::new("u", "V", u)]).expect("recording");
    write_recording(&rec, &input, Some("t")).expect("write input");
    let m = model();
    let mut mapping = Mapping::time_column("t", "u", "y");
    mapping.output = None;
    let mut g = c.benchmark_group("simulate");
    g.sample_size(10);
    g.bench_function("read_simulate_write_1M", |b| {
        b.iter(|| {
            let rec = read_recording(&input, &mapping).expect("read");
            let (fs, t0) = (rec.sample_rate_hz(), rec.t0_s());
            let u = rec.into_columns().remove(0).into_values();
            let y = m.simulate(&u).expect("simulate");
            let out_rec = Recording::new(
                fs,
                t0,
                vec![Column::new("u", "V", u), Column::new("y", "V", y)],
            )
            .expect("out");
            write_recording(&out_rec, &out, Some("t")).expect("write");
            black_box(out_rec.len())
        })
    });
    // The breakdown of the end-to-end time: the read, the model, the write.
    g.bench_function("read_only_1M", |b| {
        b.iter(|| black_box(read_recording(&input, &mapping).expect("read").len()))
    });
    g.bench_function("write_only_1M", |b| {
        let rec = read_recording(&input, &mapping).expect("read");
        let u = rec.values("u").expect("u").to_vec();
        let y = m.simulate(&u).expect("simulate");
        let out_rec = Recording::new(
            rec.sample_rate_hz(),
            rec.t0_s(),
            vec![Column::new("u", "V", u), Column::new("y", "V", y)],
        )
        .expect("out");
        b.iter(|| write_recording(black_box(&out_rec), &out, Some("t")).expect("write"))
    });
    g.bench_function("simulate_only_1M", |b| {
        let u = read_recording(&input, &mapping)
            .expect("read")
            .values("u")
            .expect("u")
            .to_vec();
        b.iter(|| black_box(m.simulate(&u).expect("simulate").len()))
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

/// The criterion group; its generated entry function carries no doc comment.
#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
criterion_main!(group::benches);
