//! A 1 000 000-sample run exported from the lab database to a file as CSV, MAT and
//! HDF5: what `piezolab export` does (and, but for the socket, the download), with the
//! size of each file printed first.
//!
//! The run (t, r, u, y at 5 kHz, 200 s) is stored in quarter-second chunks as the
//! recorder writes them, straight into a fresh lab database.
//!
//! `cargo bench -p server --bench export`

use std::path::Path;

use criterion::{Criterion, criterion_main};
use realtime::Sample;
use server::serve::stream::Format;
use server::serve::{chunks, db, export};

const N: usize = 1_000_000;
const FS_HZ: f64 = 5000.0;
const CHUNK: usize = 1250;

/// Stores a completed run of `n` samples of the ming2018 stage; returns its id.
async fn store_run(pool: &sqlx::SqlitePool, n: usize) -> i64 {
    let model = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/ming2018-stage.json"
    ))
    .expect("the example model");
    let config = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/mpc-i.json"
    ))
    .expect("the example controller");
    sqlx::query("INSERT INTO stages (id, name, created_at) VALUES (1, 'bench', 'now')")
        .execute(pool)
        .await
        .expect("a stage");
    let id: i64 = sqlx::query_scalar(
        "INSERT INTO runs (stage_id, label, model_json, config_json, reference, duration_s, backend, \
         software_version, sample_rate_hz, output_unit, created_at, status, samples) \
         VALUES (1, 'mpc', ?, ?, 'sine:amp_um=2.5,freq_hz=5', ?, 'sim', 'bench', ?, 'V', 'now', 'completed', ?) RETURNING id",
    )
    .bind(&model)
    .bind(&config)
    .bind(n as f64 / FS_HZ)
    .bind(FS_HZ)
    .bind(n as i64)
    .fetch_one(pool)
    .await
    .expect("a run");
    let mut data = Vec::new();
    let mut tx = pool.begin().await.expect("a transaction");
    for (seq, k0) in (0..n).step_by(CHUNK).enumerate() {
        let samples: Vec<Sample> = (k0..(k0 + CHUNK).min(n))
            .map(|k| {
                let t = k as f64 / FS_HZ;
                let r = 2.5 + 2.5 * (std::f64::consts::TAU * 5.0 * t).sin();
                Sample {
                    k: k as u64,
                    r,
                    u_v: 0.7 * r + 0.01 * (t * 977.0).sin(),
                    y: r + 1e-3 * (t * 1733.0).cos(),
                    flags: 0,
                }
            })
            .collect();
        data.clear();
        chunks::encode(&samples, &mut data);
        sqlx::query("INSERT INTO run_chunks (run_id, seq, k0, n, data) VALUES (?, ?, ?, ?, ?)")
            .bind(id)
            .bind(seq as i64)
            .bind(k0 as i64)
            .bind(samples.len() as i64)
            .bind(&data)
            .execute(&mut *tx)
            .await
            .expect("a chunk");
    }
    tx.commit().await.expect("the chunks stored");
    id
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Runtime::new().expect("a runtime");
    let dir = tempfile::tempdir().expect("a temp dir");
    let data = dir.path().join("data");
    let pool = rt.block_on(db::open(&data)).expect("the lab database");
    let id = rt.block_on(store_run(&pool, N));
    let write = |format: Format, path: &Path| {
        rt.block_on(export::write(&pool, &data, id, format, path))
            .expect("the export");
    };
    let formats = [Format::Csv, Format::Mat, Format::H5];
    for format in formats {
        let path = dir.path().join(format!("run.{}", format.name()));
        write(format, &path);
        let bytes = std::fs::metadata(&path).expect("the file").len();
        println!(
            "{}: {bytes} bytes for {N} samples ({:.1} bytes a sample)",
            format.name(),
            bytes as f64 / N as f64
        );
    }
    let mut group = c.benchmark_group("export_1M_samples");
    group.sample_size(10);
    for format in formats {
        let path = dir.path().join(format!("run.{}", format.name()));
        group.bench_function(format.name(), |b| b.iter(|| write(format, &path)));
    }
    group.finish();
}

/// The criterion group; its generated entry function carries no doc comment.
#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
criterion_main!(group::benches);
