//! Read and write of a 1 000 000-row, 3-column CSV recording (t, u, y) at 5 kHz, and
//! of the same recording as HDF5 (float64 datasets t, u, y).
//!
//! Two kinds of values: `lab` rounded to 6 decimals like the real recording in
//! `tests/data/real-piezo-5khz` (about 29 bytes a row), and `full` with the 17
//! significant digits of a computed signal (about 46 bytes a row), the worst case for
//! both parsing and formatting.

use std::hint::black_box;

use criterion::{Criterion, criterion_main};
use server::recording::{Column, Mapping, Recording, csv, h5, read_recording};

const ROWS: usize = 1_000_000;
const FS_HZ: f64 = 5000.0;

/// A 1 Hz, ±150 V sine and a hysteresis-like output; `decimals` rounds them.
fn recording(decimals: Option<i32>) -> Recording {
    let round = |v: f64| match decimals {
        Some(d) => (v * 10f64.powi(d)).round() / 10f64.powi(d),
        None => v,
    };
    let u: Vec<f64> = (0..ROWS)
        .map(|k| round(150.0 * (2.0 * std::f64::consts::PI * k as f64 / FS_HZ).sin()))
        .collect();
    let y: Vec<f64> = u
        .iter()
        .map(|v| round(0.13 * v + 2.9 * (v / 150.0 * 7.0).cos()))
        .collect();
    Recording::new(
        FS_HZ,
        0.0,
        vec![Column::new("u", "V", u), Column::new("y", "um", y)],
    )
    .expect("valid recording")
}

fn bench(c: &mut Criterion) {
    let mapping = Mapping::time_column("t", "u", "y");
    let dir = std::env::temp_dir().join(format!("piezolab-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");

    let mut group = c.benchmark_group("csv_1M_rows_3_columns");
    group.sample_size(10);
    for (name, decimals) in [("lab", Some(6)), ("full", None)] {
        let rec = recording(decimals);
        let mut text = Vec::new();
        csv::write(&rec, &mut text, Some("t")).expect("in-memory write");
        let path = dir.join(format!("{name}.csv"));
        csv::write_file(&rec, &path, Some("t")).expect("file write");

        group.bench_function(format!("read_{name}_from_memory"), |b| {
            b.iter(|| csv::read(black_box(&text), &mapping).expect("valid csv"))
        });
        group.bench_function(format!("write_{name}_to_memory"), |b| {
            let mut out = Vec::with_capacity(text.len());
            b.iter(|| {
                out.clear();
                csv::write(black_box(&rec), &mut out, Some("t")).expect("in-memory write");
            })
        });
        group.bench_function(format!("read_{name}_file"), |b| {
            b.iter(|| read_recording(black_box(&path), &mapping).expect("valid file"))
        });
        group.bench_function(format!("write_{name}_file"), |b| {
            b.iter(|| csv::write_file(black_box(&rec), &path, Some("t")).expect("file write"))
        });
    }
    group.finish();

    let mut group = c.benchmark_group("h5_1M_rows_3_columns");
    group.sample_size(10);
    let rec = recording(None);
    let path = dir.join("full.h5");
    h5::write_file(&rec, &path, Some("t")).expect("file write");
    group.bench_function("read_full_file", |b| {
        b.iter(|| read_recording(black_box(&path), &mapping).expect("valid file"))
    });
    group.bench_function("write_full_file", |b| {
        b.iter(|| h5::write_file(black_box(&rec), &path, Some("t")).expect("file write"))
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

/// The criterion group; its generated entry function carries no doc comment.
#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
criterion_main!(group::benches);
