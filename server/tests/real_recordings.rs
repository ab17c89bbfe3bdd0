//! The real recordings under tests/data/*/ that come with a PROVENANCE.md: each reads
//! with the command line's reader (`read_recording` with a time/input/output mapping,
//! as `--time --input --output` build it) for every input/output pair it holds, with
//! the rows and sample rate its PROVENANCE states, and each PROVENANCE names a licence,
//! a source and the sha256 of every file copied.
//!
//! Independent truths: the expected rows, rates and columns are the PROVENANCE's
//! statements written out below; the values are compared with a plain line split and
//! `str::parse` of the same file; the hashes with the ones the PROVENANCE lists.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use server::recording::{Mapping, read_recording};
use sha2::{Digest, Sha256};

/// What a PROVENANCE.md says about one data set.
struct DataSet {
    /// Folder under tests/data.
    dir: &'static str,
    /// The recordings in it.
    files: &'static [&'static str],
    /// Data rows per file.
    rows: usize,
    /// Sample rate, Hz.
    fs_hz: f64,
    /// Decimals of the time column: the rate is exact up to that rounding.
    time_decimals: i32,
    /// The input columns, and the output column each drives.
    pairs: &'static [(&'static str, &'static str)],
}

const DATA_SETS: &[DataSet] = &[
    DataSet {
        dir: "real-piezo-5khz",
        files: &["recording.csv"],
        rows: 50_001,
        fs_hz: 5000.0,
        time_decimals: 7,
        pairs: &[("u", "y")],
    },
    DataSet {
        dir: "cubespec-fsm-6400hz",
        files: &[
            "test_300mV_r1.csv",
            "train_100mV_r1.csv",
            "train_300mV_r1.csv",
            "train_300mV_r2.csv",
        ],
        rows: 16_384,
        fs_hz: 6400.0,
        time_decimals: 7,
        pairs: &[("u1", "y1"), ("u2", "y2"), ("u3", "y3"), ("u1", "y3")],
    },
];

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

/// The folders under tests/data that hold a PROVENANCE.md.
fn folders_with_provenance() -> BTreeSet<String> {
    std::fs::read_dir(data_dir())
        .expect("tests/data lists")
        .map(|entry| entry.expect("a directory entry").path())
        .filter(|p| p.join("PROVENANCE.md").is_file())
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect()
}

/// The recording files (.csv, .mat, .json) in `dir`.
fn recordings_in(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .expect("the data set lists")
        .map(|entry| entry.expect("a directory entry").path())
        .filter(|p| {
            matches!(
                p.extension().and_then(|e| e.to_str()),
                Some("csv" | "mat" | "json")
            )
        })
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect()
}

/// The file's header and rows, split at commas and parsed by `str::parse`.
fn plain_parse(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).expect("the recording reads as text");
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("a header")
        .split(',')
        .map(str::to_owned)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|c| c.parse().expect("a number")).collect())
        .collect();
    (header, rows)
}

#[test]
fn every_folder_with_a_provenance_is_checked_here_with_all_its_recordings() {
    let listed: BTreeSet<String> = DATA_SETS.iter().map(|d| d.dir.to_owned()).collect();
    assert_eq!(folders_with_provenance(), listed);
    for set in DATA_SETS {
        let files: BTreeSet<String> = set.files.iter().map(|f| (*f).to_owned()).collect();
        assert_eq!(
            recordings_in(&data_dir().join(set.dir)),
            files,
            "{}",
            set.dir
        );
    }
}

#[test]
fn every_recording_reads_with_its_rows_rate_and_columns() {
    for set in DATA_SETS {
        for file in set.files {
            let path = data_dir().join(set.dir).join(file);
            let (header, rows) = plain_parse(&path);
            assert_eq!(rows.len(), set.rows, "{file}");
            let col = |name: &str| header.iter().position(|h| h == name).expect(name);
            // The mean step of a time column rounded to q = 10^-d s is off by at most
            // q over the span: the rate's relative error is at most q · fs / (n − 1).
            let q = 10f64.powi(-set.time_decimals);
            let rate_tol = q * set.fs_hz / (set.rows - 1) as f64;
            for (input, output) in set.pairs {
                let rec = read_recording(&path, &Mapping::time_column("t", input, output))
                    .unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(rec.len(), set.rows, "{file}");
                let rel = (rec.sample_rate_hz() - set.fs_hz).abs() / set.fs_hz;
                assert!(
                    rel <= rate_tol,
                    "{file}: {} Hz, relative error {rel:e} > {rate_tol:e}",
                    rec.sample_rate_hz()
                );
                assert_eq!(rec.t0_s(), rows[0][col("t")]);
                let names: Vec<&str> = rec.columns().iter().map(|c| c.name()).collect();
                assert_eq!(names, [*input, *output]);
                for name in [input, output] {
                    let expected: Vec<f64> = rows.iter().map(|r| r[col(name)]).collect();
                    assert_eq!(rec.values(name).unwrap(), expected, "{file}: {name}");
                }
                // Every sampling instant within half a rounding step of the file's.
                let worst = rows
                    .iter()
                    .enumerate()
                    .map(|(k, r)| (rec.time_at_s(k) - r[col("t")]).abs())
                    .fold(0.0, f64::max);
                assert!(worst <= q, "{file}: time off by {worst:e} s");
            }
        }
    }
}

/// The sha256 of `bytes` in lower-case hex.
fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn every_provenance_names_a_licence_a_source_and_each_copys_sha256() {
    for set in DATA_SETS {
        let dir = data_dir().join(set.dir);
        let text = std::fs::read_to_string(dir.join("PROVENANCE.md")).expect("PROVENANCE.md");
        let entry = |prefixes: &[&str]| {
            text.lines()
                .map(str::trim_start)
                .filter_map(|l| l.strip_prefix("- "))
                .find(|l| prefixes.iter().any(|p| l.starts_with(p)))
                .and_then(|l| l.split_once(':'))
                .map(|(_, rest)| rest.trim().to_owned())
                .filter(|rest| !rest.is_empty())
        };
        let licence = entry(&["Licence", "License"])
            .unwrap_or_else(|| panic!("{}: no `- Licence:` line", set.dir));
        let source =
            entry(&["Source"]).unwrap_or_else(|| panic!("{}: no `- Source` line", set.dir));
        assert!(
            source.contains("github") || source.contains("http"),
            "{}: the source names no repository or address: {source}",
            set.dir
        );
        assert!(licence.len() >= 3, "{}: {licence}", set.dir);
        let copy = text
            .split("\n\n")
            .find(|p| p.starts_with("Copy:"))
            .unwrap_or_else(|| panic!("{}: no `Copy:` paragraph", set.dir));
        for file in set.files {
            let hash = sha256_hex(&std::fs::read(dir.join(file)).expect("the recording"));
            assert!(
                copy.contains(&hash),
                "{}: the Copy paragraph lacks {file}'s sha256 {hash}",
                set.dir
            );
        }
    }
}
