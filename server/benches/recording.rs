//! Read and write of a 1 000 000-row, 3-column CSV recording (t, u, y).

use std::hint::black_box;

use criterion::{Criterion, criterion_main};
use server::recording::{Column, Mapping, Recording, csv};

const ROWS: usize = 1_000_000;

/// A 5 kHz recording whose values have the full 17 significant digits of a computed
/// signal (a worst case for formatting and parsing, unlike rounded lab data).
fn recording() -> Recording {
    let fs = 5000.0;
    let u: Vec<f64> = (0..ROWS)
        .map(|k| 150.0 * (2.0 * std::f64::consts::PI * k as f64 / fs).sin())
        .collect();
    let y: Vec<f64> = u
        .iter()
        .map(|v| 0.13 * v + 1e-3 * (v * 7.0).cos())
        .collect();
    Recording::new(
        fs,
        0.0,
        vec![Column::new("u", "V", u), Column::new("y", "um", y)],
    )
    .expect("valid recording")
}

fn bench(c: &mut Criterion) {
    let rec = recording();
    let mut text = Vec::new();
    csv::write(&rec, &mut text, Some("t")).expect("in-memory write");
    let mapping = Mapping::time_column("t", "u", "y");
    let dir = std::env::temp_dir().join(format!("piezolab-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("bench.csv");
    csv::write_file(&rec, &path, Some("t")).expect("file write");

    let mut group = c.benchmark_group("csv_1M_rows_3_columns");
    group.sample_size(10);
    group.bench_function("read_bytes", |b| {
        b.iter(|| csv::read(black_box(&text), &mapping).expect("valid csv"))
    });
    group.bench_function("write_bytes", |b| {
        let mut out = Vec::with_capacity(text.len());
        b.iter(|| {
            out.clear();
            csv::write(black_box(&rec), &mut out, Some("t")).expect("in-memory write");
        })
    });
    group.bench_function("write_file", |b| {
        b.iter(|| csv::write_file(black_box(&rec), &path, Some("t")).expect("file write"))
    });
    group.bench_function("read_file", |b| {
        b.iter(|| {
            server::recording::read_recording(black_box(&path), &mapping).expect("valid file")
        })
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
