//! Recordings in and out: CSV, MAT level 5 and JSON readers and writers, their error
//! messages, bit-exact round trips, the real 5 kHz piezo recording, and fuzzing of the
//! readers.
//!
//! Independent truths: literal files whose values are written out in the test; MAT
//! files written by SciPy (`tests/data/mat/make_golden.py`); the MAT writer (`mat5`)
//! read back by a different implementation (`matfile`); the real recording's first and
//! last rows and its step time as its PROVENANCE states them.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use server::recording::{
    Column, CsvError, JsonError, Mapping, MatError, ReadError, Recording, RecordingError, TimeUnit,
    WriteError, csv, json, mat, read_recording, write_recording,
};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn tuy() -> Mapping {
    Mapping::time_column("t", "u", "y")
}

/// Writes `content` to `name` in a fresh temp dir and reads it with `mapping`.
fn read_literal(name: &str, content: &[u8], mapping: &Mapping) -> Result<Recording, ReadError> {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join(name);
    std::fs::write(&path, content).expect("write temp file");
    read_recording(&path, mapping)
}

/// The message of a CSV read that must fail, after checking it names the file.
fn csv_error(content: &str) -> (CsvError, String) {
    match read_literal("rec.csv", content.as_bytes(), &tuy()) {
        Err(ReadError::Csv { path, source }) => {
            let message = ReadError::Csv {
                path: path.clone(),
                source: source.clone(),
            }
            .to_string();
            assert!(message.contains("rec.csv"), "{message}");
            (source, message)
        }
        other => panic!("expected a CSV error for {content:?}, got {other:?}"),
    }
}

fn two_columns(fs: f64, t0: f64, u: Vec<f64>, y: Vec<f64>) -> Recording {
    Recording::new(
        fs,
        t0,
        vec![Column::new("u", "V", u), Column::new("y", "um", y)],
    )
    .expect("valid recording")
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}

// ---------------------------------------------------------------- Recording

#[test]
fn recording_validates_on_construction() {
    let ok = || {
        vec![
            Column::new("u", "V", vec![0.0, 1.0]),
            Column::new("y", "um", vec![2.0, 3.0]),
        ]
    };
    let err = |fs: f64, t0: f64, cols: Vec<Column>| Recording::new(fs, t0, cols).unwrap_err();

    assert_eq!(err(0.0, 0.0, ok()), RecordingError::SampleRate(0.0));
    assert!(matches!(
        err(f64::NAN, 0.0, ok()),
        RecordingError::SampleRate(_)
    ));
    assert_eq!(err(-5.0, 0.0, ok()), RecordingError::SampleRate(-5.0));
    assert_eq!(
        err(f64::INFINITY, 0.0, ok()),
        RecordingError::SampleRate(f64::INFINITY)
    );
    assert_eq!(
        err(1.0, f64::INFINITY, ok()),
        RecordingError::T0(f64::INFINITY)
    );
    assert_eq!(err(1.0, 0.0, vec![]), RecordingError::NoColumns);
    let e = err(1.0, 0.0, vec![Column::new("u", "V", vec![1.0])]);
    assert!(
        e.to_string()
            .contains("1 samples are not allowed (allowed: 2 or more)"),
        "{e}"
    );

    let e = err(
        1.0,
        0.0,
        vec![
            Column::new("u", "V", vec![0.0, 1.0, 2.0]),
            Column::new("y", "um", vec![2.0, 3.0]),
        ],
    );
    assert_eq!(
        e.to_string(),
        "field `columns[1].values` (column `y`): 2 samples, but column `u` has 3 (allowed: equal lengths)"
    );
    let e = err(
        1.0,
        0.0,
        vec![
            Column::new("u", "V", vec![0.0, 1.0]),
            Column::new("y", "um", vec![2.0, f64::NAN]),
        ],
    );
    assert_eq!(
        e.to_string(),
        "field `columns[1].values[1]` (column `y`): NaN is not allowed (allowed: finite numbers)"
    );
    let e = err(
        1.0,
        0.0,
        vec![
            Column::new("u", "V", vec![0.0, 1.0]),
            Column::new("u", "um", vec![2.0, 3.0]),
        ],
    );
    assert!(
        matches!(
            e,
            RecordingError::DuplicateName {
                index: 1,
                first: 0,
                ..
            }
        ),
        "{e}"
    );
    let e = err(1.0, 0.0, vec![Column::new("", "V", vec![0.0, 1.0])]);
    assert_eq!(e, RecordingError::EmptyName(0));
    assert!(e.to_string().contains("field `columns[0].name`"));
}

#[test]
fn recording_time_is_t0_plus_k_over_fs() {
    let rec = two_columns(4.0, 10.0, vec![0.0; 5], vec![1.0; 5]);
    // k / 4 is exact in binary, so these are exact.
    assert_eq!(rec.time_s(), vec![10.0, 10.25, 10.5, 10.75, 11.0]);
    assert_eq!(rec.ts_s(), 0.25);
    assert_eq!(rec.len(), 5);
    assert_eq!(rec.values("y"), Some(&[1.0; 5][..]));
    assert_eq!(rec.column("u").map(Column::unit), Some("V"));
    assert!(rec.column("t").is_none());
}

#[test]
fn time_unit_parses_the_allowed_units_only() {
    assert_eq!("ms".parse::<TimeUnit>(), Ok(TimeUnit::Ms));
    assert_eq!("us".parse::<TimeUnit>(), Ok(TimeUnit::Us));
    assert_eq!("s".parse::<TimeUnit>(), Ok(TimeUnit::S));
    let e = "min".parse::<TimeUnit>().unwrap_err();
    assert_eq!(
        e.to_string(),
        "field `time unit`: `min` is not allowed (allowed: s, ms, us)"
    );
}

// ---------------------------------------------------------------- CSV read

#[test]
fn csv_reads_time_input_output_by_header_name() {
    let text = "y,t,extra,u\n0.5,0.000,a,1\n0.25,0.001,b,-2.5\n-1e-3,0.002,c,3e2\n";
    let rec = read_literal("r.csv", text.as_bytes(), &tuy()).expect("valid");
    assert_eq!(rec.columns().len(), 2);
    assert_eq!(rec.columns()[0].name(), "u");
    assert_eq!(rec.columns()[0].unit(), "V");
    assert_eq!(rec.columns()[1].name(), "y");
    assert_eq!(rec.columns()[1].unit(), "um");
    assert_eq!(rec.values("u"), Some(&[1.0, -2.5, 300.0][..]));
    assert_eq!(rec.values("y"), Some(&[0.5, 0.25, -0.001][..]));
    // Mean step: 2 steps over 0.002 s.
    assert!(
        (rec.sample_rate_hz() - 1000.0).abs() < 1e-9,
        "{}",
        rec.sample_rate_hz()
    );
    assert_eq!(rec.t0_s(), 0.0);
}

#[test]
fn csv_reads_without_time_column_at_the_given_rate_and_units() {
    let text = "u,y\n1,2\n3,4\n";
    let mapping = Mapping::sample_rate(20_000.0, "u", "y").with_units("mV", "nm");
    let rec = csv::read(text.as_bytes(), &mapping).expect("valid");
    assert_eq!(rec.sample_rate_hz(), 20_000.0);
    assert_eq!(rec.t0_s(), 0.0);
    assert_eq!(rec.column("u").map(Column::unit), Some("mV"));
    assert_eq!(rec.column("y").map(Column::unit), Some("nm"));
    assert_eq!(rec.values("y"), Some(&[2.0, 4.0][..]));
}

#[test]
fn csv_time_in_milliseconds_gives_seconds() {
    let text = "t,u,y\n100,0,0\n100.5,1,1\n101,2,2\n";
    let mapping = tuy().with_time_unit(TimeUnit::Ms);
    let rec = csv::read(text.as_bytes(), &mapping).expect("valid");
    // 0.5 ms steps: 2000 Hz, starting at 0.1 s.
    assert!((rec.sample_rate_hz() - 2000.0).abs() < 1e-9);
    assert!((rec.t0_s() - 0.1).abs() < 1e-15);
}

#[test]
fn csv_tolerates_bom_blanks_quotes_and_crlf() {
    let text = "\u{feff} t , u ,y\r\n 0 ,\"1.5\", 2\r\n\r\n0.5,\t-1\t,3\r\n";
    let rec = csv::read(text.as_bytes(), &tuy()).expect("valid");
    assert_eq!(rec.values("u"), Some(&[1.5, -1.0][..]));
    assert_eq!(rec.values("y"), Some(&[2.0, 3.0][..]));
    assert_eq!(rec.sample_rate_hz(), 2.0);
}

#[test]
fn csv_text_in_a_numeric_cell_is_quoted_with_line_and_column() {
    let (e, msg) = csv_error("t,u,y\n0,1,2\n0.001,abc,3\n0.002,1,2\n");
    assert!(matches!(e, CsvError::Text { line: 3, .. }), "{e:?}");
    assert!(
        msg.contains("line 3, column `u`: \"abc\" is not a number"),
        "{msg}"
    );
}

#[test]
fn csv_errors_after_crlf_and_empty_lines_name_the_rows_own_line() {
    // Without quotes (split in place) and with them (the csv crate): the same lines.
    for u in ["1", "\"1\""] {
        let (e, _) = csv_error(&format!("t,u,y\r\n0,{u},2\r\n0.001,abc,3\r\n"));
        assert!(matches!(e, CsvError::Text { line: 3, .. }), "{u}: {e:?}");
        let (e, _) = csv_error(&format!("t,u,y\n0,{u},2\n\n\r\n0.001,4\n"));
        assert!(
            matches!(e, CsvError::FieldCount { line: 5, .. }),
            "{u}: {e:?}"
        );
    }
}

#[test]
fn csv_nan_and_infinity_are_rejected_with_line_and_column() {
    for (cell, shown) in [
        ("NaN", "\"NaN\""),
        ("inf", "\"inf\""),
        ("-infinity", "\"-infinity\""),
        ("1e999", "\"1e999\""),
    ] {
        let (e, msg) = csv_error(&format!("t,u,y\n0,1,2\n0.001,3,{cell}\n"));
        assert!(matches!(e, CsvError::NonFinite { line: 3, .. }), "{e:?}");
        assert!(
            msg.contains(&format!(
                "line 3, column `y`: {shown} is not allowed (allowed: a finite number)"
            )),
            "{msg}"
        );
    }
}

#[test]
fn csv_empty_cell_is_a_missing_sample() {
    let (e, msg) = csv_error("t,u,y\n0,1,2\n0.001, ,3\n0.002,1,2\n");
    assert!(matches!(e, CsvError::EmptyCell { line: 3, .. }), "{e:?}");
    assert!(
        msg.contains("line 3, column `u`: empty cell, a missing sample"),
        "{msg}"
    );
}

#[test]
fn csv_rows_with_too_few_or_too_many_fields_are_rejected() {
    let (e, msg) = csv_error("t,u,y\n0,1,2\n0.001,3\n0.002,1,2\n");
    assert!(
        matches!(
            e,
            CsvError::FieldCount {
                line: 3,
                found: 2,
                expected: 3,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        msg.contains("line 3: 2 fields, but the header has 3"),
        "{msg}"
    );
    assert!(msg.contains("column `y` is missing"), "{msg}");

    let (e, msg) = csv_error("t,u,y\n0,1,2\n0.001,3,4\n0.002,1,2,7,8\n");
    assert!(
        matches!(
            e,
            CsvError::FieldCount {
                line: 4,
                found: 5,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        msg.contains("line 4: 5 fields, but the header has 3") && msg.contains("2 extra"),
        "{msg}"
    );
}

#[test]
fn csv_missing_named_column_lists_the_header() {
    let (e, msg) = csv_error("time,u,x\n0,1,2\n0.001,3,4\n");
    assert!(
        matches!(e, CsvError::MissingColumn { role: "time", .. }),
        "{e:?}"
    );
    assert!(
        msg.contains("line 1: no column `t` for the time (columns: time, u, x)"),
        "{msg}"
    );
    let mapping = Mapping::time_column("time", "u", "y");
    let e = csv::read(b"time,u,x\n0,1,2\n0.001,3,4\n", &mapping).unwrap_err();
    assert!(
        e.to_string()
            .contains("no column `y` for the output (columns: time, u, x)"),
        "{e}"
    );
}

#[test]
fn csv_non_uniform_time_names_the_line() {
    // Step 0.0015 against a median of 0.001: 50 % off.
    let (e, msg) =
        csv_error("t,u,y\n0,0,0\n0.001,0,0\n0.002,0,0\n0.0035,0,0\n0.0045,0,0\n0.0055,0,0\n");
    assert!(matches!(e, CsvError::NonUniform { line: 5, .. }), "{e:?}");
    assert!(msg.contains("line 5, column `t`: time step"), "{msg}");
    assert!(
        msg.contains("differs from the median step 0.001") && msg.contains("by more than 1 %"),
        "{msg}"
    );

    // 0.5 % jitter is allowed.
    let ok = csv::read(
        b"t,u,y\n0,0,0\n0.001,0,0\n0.002005,0,0\n0.003,0,0\n",
        &tuy(),
    );
    assert!(ok.is_ok(), "{ok:?}");
}

#[test]
fn csv_gap_of_missing_samples_is_non_uniform_time() {
    let (e, msg) = csv_error("t,u,y\n0,0,0\n0.001,0,0\n0.002,0,0\n0.004,0,0\n0.005,0,0\n");
    assert!(matches!(e, CsvError::NonUniform { line: 5, .. }), "{e:?}");
    assert!(msg.contains("missing samples make a gap"), "{msg}");
}

#[test]
fn csv_time_that_does_not_increase_names_the_line() {
    let (e, msg) = csv_error("t,u,y\n0,0,0\n0.001,0,0\n0.001,0,0\n0.003,0,0\n");
    assert!(
        matches!(e, CsvError::NotIncreasing { line: 4, .. }),
        "{e:?}"
    );
    assert!(
        msg.contains("line 4, column `t`: time 0.001 is not greater than the previous 0.001"),
        "{msg}"
    );
    let (e, _) = csv_error("t,u,y\n0.002,0,0\n0.001,0,0\n0,0,0\n");
    assert!(
        matches!(e, CsvError::NotIncreasing { line: 3, .. }),
        "{e:?}"
    );
}

#[test]
fn csv_line_numbers_count_file_lines_not_records() {
    // The quoted `note` cell spans lines 3-4, so the bad cell is on line 5.
    let text = "t,u,y,note\n0,0,0,a\n0.001,0,0,\"two\nlines\"\n0.002,x,0,b\n";
    let (e, _) = csv_error(text);
    assert!(matches!(e, CsvError::Text { line: 5, .. }), "{e:?}");
    let text = "t,u,y,note\n0,0,0,a\n0.001,0,0,\"two\nlines\"\n0.0025,0,0,b\n0.0035,0,0,c\n";
    let (e, _) = csv_error(text);
    assert!(matches!(e, CsvError::NonUniform { line: 5, .. }), "{e:?}");
}

#[test]
fn csv_fewer_than_two_rows_empty_files_and_non_utf8_are_rejected() {
    let (e, msg) = csv_error("t,u,y\n0,1,2\n");
    assert_eq!(e, CsvError::TooFewRows { rows: 1 });
    assert!(
        msg.contains("1 data rows are not allowed (allowed: 2 or more)"),
        "{msg}"
    );
    let (e, _) = csv_error("t,u,y\n");
    assert_eq!(e, CsvError::TooFewRows { rows: 0 });
    let (e, msg) = csv_error("");
    assert_eq!(e, CsvError::Empty);
    assert!(msg.contains("the file is empty"), "{msg}");
    let (e, _) = csv_error(" \n\n\t\n");
    assert_eq!(e, CsvError::Empty);

    let mut bytes = b"t,u,y\n0,1,2\n0.001,".to_vec();
    bytes.extend_from_slice(&[0xff, 0xfe]);
    bytes.extend_from_slice(b",3\n");
    match read_literal("bin.csv", &bytes, &tuy()) {
        Err(ReadError::Csv { source, .. }) => {
            assert_eq!(source, CsvError::NotUtf8 { line: 3 });
            assert_eq!(
                source.to_string(),
                "line 3: not valid UTF-8 (allowed: UTF-8 text)"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn csv_input_and_output_on_one_column_is_a_recording_error() {
    let e = csv::read(b"t,u\n0,1\n1,2\n", &Mapping::time_column("t", "u", "u")).unwrap_err();
    assert!(
        matches!(e, CsvError::Recording(RecordingError::DuplicateName { .. })),
        "{e:?}"
    );
}

// ---------------------------------------------------------------- CSV write

#[test]
fn csv_writes_header_and_shortest_round_trip_decimals() {
    let rec = two_columns(4.0, 0.5, vec![0.1, -1e-9, 150.0], vec![-0.0, 1e21, 2.5e-5]);
    let mut out = Vec::new();
    csv::write(&rec, &mut out, Some("t")).expect("write");
    // t = 0.5 + k / 4 is exact.
    assert_eq!(
        String::from_utf8(out).expect("utf8"),
        "t,u,y\n0.5,0.1,-0.0\n0.75,-1e-9,1e+21\n1.0,150.0,0.000025\n"
    );
    let mut out = Vec::new();
    csv::write(&rec, &mut out, None).expect("write");
    assert!(
        String::from_utf8(out)
            .expect("utf8")
            .starts_with("u,y\n0.1,-0.0\n")
    );
}

#[test]
fn csv_header_names_with_commas_are_quoted() {
    let rec = Recording::new(
        1.0,
        0.0,
        vec![
            Column::new("u, volts", "V", vec![1.0, 2.0]),
            Column::new("y", "um", vec![3.0, 4.0]),
        ],
    )
    .expect("valid");
    let mut out = Vec::new();
    csv::write(&rec, &mut out, Some("t")).expect("write");
    let text = String::from_utf8(out).expect("utf8");
    assert!(text.starts_with("t,\"u, volts\",y\n"), "{text}");
    let back =
        csv::read(text.as_bytes(), &Mapping::time_column("t", "u, volts", "y")).expect("read");
    assert_eq!(back.values("u, volts"), Some(&[1.0, 2.0][..]));
}

#[test]
fn csv_write_rejects_a_time_column_named_like_a_data_column() {
    let rec = two_columns(1.0, 0.0, vec![1.0, 2.0], vec![3.0, 4.0]);
    let e = csv::write(&rec, Vec::new(), Some("u")).unwrap_err();
    assert!(
        matches!(e, WriteError::TimeName(ref n) if n == "u"),
        "{e:?}"
    );
}

/// Finite f64 of every class (normal, subnormal, ±0), from raw bit patterns.
fn finite_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<u64>().prop_map(f64::from_bits),
        any::<u64>().prop_map(|b| f64::from_bits(b & 0x800F_FFFF_FFFF_FFFF)),
        Just(0.0),
        Just(-0.0),
        -200.0..200.0f64,
    ]
    .prop_filter("finite", |v| v.is_finite())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn csv_round_trip_is_bit_exact(
        u in prop::collection::vec(finite_f64(), 2..60),
        fs in 1.0..1e6f64,
        t0 in -1e3..1e3f64,
    ) {
        let y: Vec<f64> = u.iter().rev().copied().collect();
        let rec = two_columns(fs, t0, u.clone(), y.clone());
        let mut text = Vec::new();
        csv::write(&rec, &mut text, Some("t")).expect("write");
        let back = csv::read(&text, &tuy()).expect("read back");
        prop_assert_eq!(bits(back.values("u").expect("u")), bits(&u));
        prop_assert_eq!(bits(back.values("y").expect("y")), bits(&y));
        // The time base is re-derived from the written times: equal to rounding.
        prop_assert_eq!(back.t0_s().to_bits(), t0.to_bits());
        // Each written time is within half an ulp of the exact one, so the span
        // (n - 1) / fs is off by at most 2 ulp of the largest |t|.
        let span_s = (u.len() - 1) as f64 / fs;
        let bound = 4.0 * f64::EPSILON * (t0.abs() + span_s) / span_s + 1e-13;
        let rel = (back.sample_rate_hz() - fs).abs() / fs;
        prop_assert!(rel < bound, "fs {} back {} rel {} bound {}", fs, back.sample_rate_hz(), rel, bound);

        // Written again, the text is identical.
        let mut again = Vec::new();
        csv::write(&back, &mut again, Some("t")).expect("write");
        let back2 = csv::read(&again, &tuy()).expect("read back");
        prop_assert_eq!(bits(back2.values("u").expect("u")), bits(&u));
    }

    #[test]
    fn json_round_trip_is_bit_exact(
        u in prop::collection::vec(finite_f64(), 2..60),
        fs in finite_f64().prop_filter("positive", |f| *f > 0.0),
        t0 in finite_f64(),
    ) {
        let y: Vec<f64> = u.iter().map(|v| -v).collect();
        let rec = two_columns(fs, t0, u, y);
        let mut text = Vec::new();
        json::write(&rec, &mut text).expect("write");
        let back = json::read(&text).expect("read back");
        prop_assert_eq!(back.sample_rate_hz().to_bits(), fs.to_bits());
        prop_assert_eq!(back.t0_s().to_bits(), t0.to_bits());
        for (a, b) in back.columns().iter().zip(rec.columns()) {
            prop_assert_eq!(a.name(), b.name());
            prop_assert_eq!(a.unit(), b.unit());
            prop_assert_eq!(bits(a.values()), bits(b.values()));
        }
    }

    #[test]
    fn mat_round_trip_is_bit_exact(u in prop::collection::vec(finite_f64(), 2..60)) {
        let y: Vec<f64> = u.iter().rev().copied().collect();
        let rec = two_columns(5000.0, 0.0, u.clone(), y.clone());
        let bytes = mat::write_bytes(&rec, None).expect("write");
        let back = mat::read(&bytes, &Mapping::sample_rate(5000.0, "u", "y")).expect("read back");
        prop_assert_eq!(bits(back.values("u").expect("u")), bits(&u));
        prop_assert_eq!(bits(back.values("y").expect("y")), bits(&y));
    }
}

// ---------------------------------------------------------------- real data

#[test]
fn real_piezo_recording_reads_as_its_provenance_says() {
    let path = data_dir().join("real-piezo-5khz/recording.csv");
    let rec = read_recording(&path, &tuy()).expect("the real recording reads");
    assert_eq!(rec.len(), 50_001);
    // t is printed with 7 decimals: 50 000 steps of 0.0002 s from 0 to 10 s.
    assert!(
        (rec.sample_rate_hz() - 5000.0).abs() < 5000.0 * 1e-9,
        "{}",
        rec.sample_rate_hz()
    );
    assert_eq!(rec.t0_s(), 0.0);
    let u = rec.values("u").expect("u");
    let y = rec.values("y").expect("y");
    assert!(u.iter().all(|v| v.abs() <= 150.0));
    assert!(
        u.iter().any(|v| v.abs() == 150.0),
        "the sine reaches ±150 V"
    );
    // First and last rows of the file.
    assert_eq!((u[0], y[0]), (0.0, -1.617432));
    assert_eq!((u[50_000], y[50_000]), (-118.05964, -13.938904));
    assert!((rec.time_at_s(50_000) - 10.0).abs() < 1e-9);
    // PROVENANCE: V = 0 until t = 3.2572 s, then a step to -87.1 V.
    let first_nonzero = u.iter().position(|v| *v != 0.0).expect("a step");
    assert!(
        (rec.time_at_s(first_nonzero) - 3.2572).abs() < 1e-9,
        "{first_nonzero}"
    );
    assert!(
        (u[first_nonzero] + 87.1).abs() < 0.01,
        "{}",
        u[first_nonzero]
    );
}

// ---------------------------------------------------------------- MAT

fn golden(name: &str) -> Vec<u8> {
    std::fs::read(data_dir().join("mat").join(name)).expect("golden MAT file")
}

const T: [f64; 8] = [0.0, 0.001, 0.002, 0.003, 0.004, 0.005, 0.006, 0.007];
const U: [f64; 8] = [0.0, 1.5, -2.25, 3.125, 150.0, -150.0, 0.1, 1e-9];
const Y: [f64; 8] = [
    -1.617432, -1.724243, -1.655579, -1.754761, 19.721985, -19.729614, 0.0, 2.5e-5,
];

#[test]
fn mat_reads_scipy_double_column_vectors_next_to_other_types() {
    let rec = mat::read(&golden("double_columns.mat"), &tuy()).expect("valid");
    assert_eq!(bits(rec.values("u").expect("u")), bits(&U));
    assert_eq!(bits(rec.values("y").expect("y")), bits(&Y));
    assert!(
        (rec.sample_rate_hz() - 1000.0).abs() < 1e-9,
        "{}",
        rec.sample_rate_hz()
    );
    assert_eq!(rec.t0_s(), T[0]);
    assert_eq!(rec.column("u").map(Column::unit), Some("V"));
}

#[test]
fn mat_reads_scipy_compressed_rows_of_single_and_integer_classes() {
    let bytes = golden("mixed_rows_compressed.mat");
    let mapping = Mapping::time_column("t_ms", "u", "y").with_time_unit(TimeUnit::Ms);
    let rec = mat::read(&bytes, &mapping).expect("valid");
    assert_eq!(
        rec.values("u"),
        Some(&[0.0, 1.0, -2.0, 3.0, 150.0, -150.0, 7.0, -32768.0][..])
    );
    assert_eq!(
        rec.values("y"),
        Some(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 255.0][..])
    );
    assert!(
        (rec.sample_rate_hz() - 1000.0).abs() < 1e-9,
        "{}",
        rec.sample_rate_hz()
    );

    let single = mat::read(&bytes, &Mapping::sample_rate(10.0, "u_single", "y")).expect("valid");
    let widened: Vec<f64> = U.iter().map(|&v| f64::from(v as f32)).collect();
    assert_eq!(
        bits(single.values("u_single").expect("u_single")),
        bits(&widened)
    );
}

#[test]
fn mat_reads_scipy_int32_vectors() {
    let rec = mat::read(&golden("int32_compressed.mat"), &tuy()).expect("valid");
    let u = [0.0, 1.0, -1.0, 2147483647.0, -2147483648.0, 7.0, 8.0, 9.0];
    assert_eq!(rec.values("u"), Some(&u[..]));
    assert_eq!(bits(rec.values("y").expect("y")), bits(&Y));
    assert!((rec.sample_rate_hz() - 1000.0).abs() < 1e-9);
}

#[test]
fn mat_errors_name_the_variable() {
    let bytes = golden("double_columns.mat");
    let read = |t: Option<&str>, u: &str, y: &str| {
        let mapping = match t {
            Some(t) => Mapping::time_column(t, u, y),
            None => Mapping::sample_rate(100.0, u, y),
        };
        mat::read(&bytes, &mapping).unwrap_err()
    };

    let e = read(Some("t"), "volts", "y");
    let msg = e.to_string();
    assert!(
        matches!(e, MatError::MissingVariable { role: "input", .. }),
        "{e:?}"
    );
    assert!(
        msg.starts_with("no numeric variable `volts` for the input (numeric variables: "),
        "{msg}"
    );
    // The char array and the struct are skipped, not listed.
    assert!(
        msg.contains("t, ") && !msg.contains("note") && !msg.contains("meta"),
        "{msg}"
    );

    assert_eq!(
        read(None, "m", "y").to_string(),
        "variable `m`: size 3×2 is not allowed (allowed: a 1×N or N×1 vector)"
    );
    assert_eq!(
        read(None, "u", "z").to_string(),
        "variable `z`: complex values are not allowed (allowed: real)"
    );
    assert_eq!(
        read(None, "one", "y").to_string(),
        "variable `one`: 1 samples are not allowed (allowed: 2 or more)"
    );
    assert_eq!(
        read(None, "u_nan", "y").to_string(),
        "variable `u_nan`, element 3: NaN is not allowed (allowed: finite numbers)"
    );
    let e = read(Some("t_gap"), "u", "y");
    assert!(
        matches!(e, MatError::NonUniform { element: 4, .. }),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("variable `t_gap`, element 4: time step"),
        "{e}"
    );
    let e = read(Some("t_back"), "u", "y");
    assert!(
        matches!(e, MatError::NotIncreasing { element: 4, .. }),
        "{e:?}"
    );
    assert_eq!(
        read(Some("t"), "u", "y_short").to_string(),
        "variable `y_short`: 5 samples, but `t` has 8 (allowed: equal lengths)"
    );
}

#[test]
fn mat_rejects_non_mat_truncated_and_v73_files_without_panicking() {
    let m = Mapping::sample_rate(1.0, "u", "y");
    assert!(matches!(mat::read(b"", &m), Err(MatError::Parse(_))));
    assert!(matches!(
        mat::read(b"t,u,y\n0,1,2\n", &m),
        Err(MatError::Parse(_))
    ));
    let mut v73 = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 .".to_vec();
    v73.resize(512, 0);
    let e = mat::read(&v73, &m).unwrap_err();
    assert_eq!(e, MatError::V73);
    assert!(e.to_string().contains("save with -v7"), "{e}");

    let whole = golden("double_columns.mat");
    for cut in [130, 200, whole.len() / 2, whole.len() - 3] {
        let e = mat::read(&whole[..cut], &m).unwrap_err();
        assert!(
            e.to_string().contains("truncated file"),
            "cut at {cut}: {e}"
        );
    }
    let compressed = golden("mixed_rows_compressed.mat");
    let mut broken = compressed.clone();
    let n = broken.len();
    broken[n - 20..].fill(0);
    assert!(mat::read(&broken, &m).is_err());
}

/// A miCOMPRESSED data element (little-endian tag) holding `n` zero bytes.
fn compressed_zeros_element(n: usize) -> Vec<u8> {
    use std::io::Write;
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
    z.write_all(&vec![0u8; n]).expect("in memory");
    let z = z.finish().expect("in memory");
    let mut element = 15u32.to_le_bytes().to_vec();
    element.extend_from_slice(&(z.len() as u32).to_le_bytes());
    element.extend_from_slice(&z);
    element
}

#[test]
fn mat_refuses_more_top_level_elements_than_the_limit() {
    let m = Mapping::sample_rate(1.0, "u", "y");
    let mut bytes = golden("double_columns.mat");
    bytes.truncate(128);
    // Empty miINT8 elements: an 8-byte tag each.
    for _ in 0..=mat::MAX_ELEMENTS {
        bytes.extend_from_slice(&1u32.to_le_bytes());
        bytes.extend_from_slice(&0u32.to_le_bytes());
    }
    let e = mat::read(&bytes, &m).unwrap_err();
    assert_eq!(
        e,
        MatError::TooManyElements {
            limit: mat::MAX_ELEMENTS
        }
    );
    assert_eq!(
        e.to_string(),
        "more than 4096 data elements (allowed: at most 4096 variables)"
    );
}

#[test]
fn mat_inflation_cap_leaves_real_files_and_small_extra_elements_alone() {
    // The cap (1 GiB) is far above a golden file plus an element of 1 MiB of zeros;
    // the unit tests of `mat` refuse a bomb under a lowered cap.
    assert_eq!(mat::MAX_INFLATED_BYTES, 1 << 30);
    let mut bytes = golden("mixed_rows_compressed.mat");
    let whole = mat::read(&bytes, &Mapping::sample_rate(10.0, "u_single", "y"));
    bytes.extend_from_slice(&compressed_zeros_element(1 << 20));
    let e = mat::read(&bytes, &Mapping::sample_rate(10.0, "u_single", "y"));
    assert!(
        !matches!(e, Err(MatError::Inflated { .. })),
        "{e:?} (the file alone: {whole:?})"
    );
}

#[test]
fn mat_writer_output_is_double_column_vectors_named_by_column() {
    let rec = two_columns(4.0, 1.0, U.to_vec(), Y.to_vec());
    let bytes = mat::write_bytes(&rec, Some("t")).expect("write");
    // Read by a second, independent implementation: the writer's own crate.
    let file = mat5::MatFile::read_bytes(&bytes).expect("mat5 reads it");
    let names: Vec<&str> = file.arrays.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, ["t", "u", "y"]);
    for (name, want) in [("t", rec.time_s()), ("u", U.to_vec()), ("y", Y.to_vec())] {
        match file.get(name) {
            Some(mat5::Matrix::Dense(d)) => {
                assert_eq!((d.rows, d.cols), (8, 1), "{name}");
                match &d.values {
                    mat5::Values::F64(v) => assert_eq!(bits(v), bits(&want), "{name}"),
                    other => panic!("{name}: {other:?}"),
                }
            }
            other => panic!("{name}: {other:?}"),
        }
    }
    // And back through the reader, with the time vector giving the time base.
    let back = mat::read(&bytes, &tuy()).expect("read back");
    assert_eq!(back.sample_rate_hz(), 4.0);
    assert_eq!(back.t0_s(), 1.0);
    assert_eq!(bits(back.values("y").expect("y")), bits(&Y));
}

#[test]
fn mat_writer_rejects_names_matlab_cannot_use() {
    let rec =
        Recording::new(1.0, 0.0, vec![Column::new("y (um)", "um", vec![1.0, 2.0])]).expect("valid");
    let e = mat::write_bytes(&rec, None).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("column `y (um)`: not a MATLAB variable name"),
        "{e}"
    );
    let rec = two_columns(1.0, 0.0, vec![1.0, 2.0], vec![3.0, 4.0]);
    assert!(matches!(
        mat::write_bytes(&rec, Some("2t")),
        Err(WriteError::MatName(_))
    ));
    assert!(matches!(
        mat::write_bytes(&rec, Some("y")),
        Err(WriteError::TimeName(_))
    ));
}

// ---------------------------------------------------------------- JSON

const JSON_OK: &str = r#"{"format": "piezolab.recording/1", "sample_rate_hz": 5000.0, "t0_s": 0.5,
 "columns": [{"name": "u", "unit": "V", "values": [0.0, 1.5, -2.0]},
             {"name": "y", "unit": "um", "values": [0.1, 0.2, 0.3]},
             {"name": "i", "unit": "mA", "values": [7, 8, 9]}]}"#;

#[test]
fn json_reads_every_column_with_its_units() {
    let rec = json::read(JSON_OK.as_bytes()).expect("valid");
    assert_eq!(rec.sample_rate_hz(), 5000.0);
    assert_eq!(rec.t0_s(), 0.5);
    assert_eq!(rec.columns().len(), 3);
    assert_eq!(rec.values("i"), Some(&[7.0, 8.0, 9.0][..]));
    assert_eq!(rec.column("i").map(Column::unit), Some("mA"));

    let mapped = read_literal(
        "r.json",
        JSON_OK.as_bytes(),
        &Mapping::sample_rate(1.0, "y", "u"),
    )
    .expect("valid");
    let names: Vec<&str> = mapped.columns().iter().map(Column::name).collect();
    assert_eq!(names, ["y", "u"]);
    // The file's time base and units, not the mapping's.
    assert_eq!(mapped.sample_rate_hz(), 5000.0);
    assert_eq!(mapped.column("y").map(Column::unit), Some("um"));
}

fn json_error(text: &str) -> String {
    json::read(text.as_bytes()).unwrap_err().to_string()
}

#[test]
fn json_errors_name_the_field() {
    let msg = json_error(&JSON_OK.replace("\"t0_s\": 0.5", "\"t0_s\": 0.5, \"comment\": 1"));
    assert!(
        msg.starts_with("field `comment`: unknown field `comment`"),
        "{msg}"
    );
    let msg = json_error(&JSON_OK.replace("\"unit\": \"mA\"", "\"unit\": \"mA\", \"gain\": 2"));
    assert!(
        msg.starts_with("field `columns[2].gain`: unknown field `gain`"),
        "{msg}"
    );
    let msg = json_error(&JSON_OK.replace("piezolab.recording/1", "piezolab.recording/2"));
    assert_eq!(
        msg,
        "field `format`: \"piezolab.recording/2\" is not allowed (allowed: \"piezolab.recording/1\")"
    );
    let msg = json_error(&JSON_OK.replace("\"t0_s\": 0.5,", ""));
    assert!(msg.contains("missing field `t0_s`"), "{msg}");
    let msg = json_error(&JSON_OK.replace("[0.1, 0.2, 0.3]", "[0.1, null, 0.3]"));
    assert!(
        msg.starts_with("field `columns[1].values[1]`: invalid type: null"),
        "{msg}"
    );
    let msg = json_error(&JSON_OK.replace("[0.1, 0.2, 0.3]", "[0.1, 0.2, 1e999]"));
    assert!(msg.starts_with("field `columns[1].values[2]`:"), "{msg}");
    let msg = json_error(&JSON_OK.replace("[0.1, 0.2, 0.3]", "[0.1, 0.2]"));
    assert_eq!(
        msg,
        "field `columns[1].values` (column `y`): 2 samples, but column `u` has 3 (allowed: equal lengths)"
    );
    let msg = json_error(&JSON_OK.replace("\"sample_rate_hz\": 5000.0", "\"sample_rate_hz\": 0"));
    assert_eq!(
        msg,
        "field `sample_rate_hz`: 0 is not allowed (allowed: positive and finite)"
    );
    let msg = json_error(&JSON_OK.replace("\"name\": \"i\"", "\"name\": \"u\""));
    assert!(
        msg.starts_with("field `columns[2].name`: `u` is already the name of columns[0]"),
        "{msg}"
    );
    let msg = json_error(&format!("{JSON_OK} {{}}"));
    assert!(msg.contains("trailing characters"), "{msg}");
    let msg = json_error("");
    assert!(msg.contains("EOF"), "{msg}");

    let e =
        json::read_mapped(JSON_OK.as_bytes(), &Mapping::sample_rate(1.0, "u", "x")).unwrap_err();
    assert!(
        matches!(e, JsonError::MissingColumn { role: "output", .. }),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        "field `columns`: no column named `x` for the output (columns: u, y, i)"
    );
}

// ---------------------------------------------------------------- by extension

#[test]
fn read_and_write_choose_the_format_by_extension() {
    let dir = tempfile::tempdir().expect("temp dir");
    let rec = two_columns(5000.0, 0.0, U.to_vec(), Y.to_vec());
    let mapping = tuy();
    for name in ["r.csv", "r.MAT", "r.json", "r.h5", "r.HDF5"] {
        let path = dir.path().join(name);
        write_recording(&rec, &path, Some("t")).expect("write");
        let back = read_recording(&path, &mapping).expect("read");
        assert_eq!(bits(back.values("u").expect("u")), bits(&U), "{name}");
        assert_eq!(bits(back.values("y").expect("y")), bits(&Y), "{name}");
        assert!((back.sample_rate_hz() - 5000.0).abs() < 1e-9, "{name}");
    }

    let e = read_recording(dir.path().join("r.txt"), &mapping).unwrap_err();
    assert!(
        e.to_string().ends_with(
            "extension `.txt` is not supported (allowed: .csv, .mat, .json, .h5, .hdf5)"
        ),
        "{e}"
    );
    let e = read_recording(dir.path().join("noext"), &mapping).unwrap_err();
    assert!(
        e.to_string()
            .contains("extension `(none)` is not supported"),
        "{e}"
    );
    let e = write_recording(&rec, dir.path().join("r.xlsx"), None).unwrap_err();
    assert!(
        matches!(e, WriteError::Extension { ref ext, .. } if ext == "xlsx"),
        "{e:?}"
    );
    for missing in ["missing.csv", "missing.h5"] {
        let e = read_recording(dir.path().join(missing), &mapping).unwrap_err();
        assert!(
            matches!(e, ReadError::Io { .. }) && e.to_string().contains(missing),
            "{e}"
        );
    }
    let e = write_recording(&rec, dir.path().join("no/such/dir/r.csv"), None).unwrap_err();
    assert!(matches!(e, WriteError::Io { .. }), "{e:?}");
}

// ---------------------------------------------------------------- fuzzing

/// Cells that break a CSV file in different ways.
fn bad_cell() -> impl Strategy<Value = String> {
    prop_oneof![
        Just(String::new()),
        Just("nan".to_owned()),
        Just("-inf".to_owned()),
        Just("1e999".to_owned()),
        Just("abc".to_owned()),
        Just("1,2".to_owned()),
        Just("\"".to_owned()),
        Just("\"1\n2\"".to_owned()),
        Just("  3 ".to_owned()),
        Just("\u{feff}".to_owned()),
        Just("0x10".to_owned()),
        Just("1e".to_owned()),
        Just("\r".to_owned()),
        "\\PC{0,6}",
        (-1e3..1e3f64).prop_map(|v| v.to_string()),
    ]
}

fn valid_csv_cells(rows: usize) -> Vec<Vec<String>> {
    let mut cells = vec![vec!["t".to_owned(), "u".to_owned(), "y".to_owned()]];
    for k in 0..rows {
        cells.push(vec![
            format!("{}", k as f64 * 0.001),
            format!("{}", (k as f64).sin()),
            format!("{}", (k as f64).cos()),
        ]);
    }
    cells
}

fn valid_json(rows: usize) -> String {
    let rec = two_columns(
        5000.0,
        0.0,
        (0..rows).map(|k| k as f64).collect(),
        (0..rows).map(|k| (k as f64).sin()).collect(),
    );
    let mut out = Vec::new();
    json::write(&rec, &mut out).expect("write");
    String::from_utf8(out).expect("utf8")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn csv_reader_survives_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        if let Ok(rec) = csv::read(&bytes, &tuy()) {
            prop_assert!(rec.len() >= 2);
        }
        let _ = csv::read(&bytes, &Mapping::sample_rate(1.0, "u", "y"));
    }

    #[test]
    fn csv_reader_survives_near_valid_files(
        rows in 0usize..12,
        edits in prop::collection::vec((0usize..13, 0usize..4, bad_cell()), 1..4),
        drop_line in prop::option::of(0usize..13),
    ) {
        let mut cells = valid_csv_cells(rows);
        for (r, c, text) in edits {
            let r = r % cells.len();
            if c < cells[r].len() {
                cells[r][c] = text;
            } else {
                cells[r].push(text);
            }
        }
        if let Some(d) = drop_line.filter(|&d| d < cells.len()) {
            cells.remove(d);
        }
        let text: String = cells.iter().map(|r| r.join(",") + "\n").collect();
        match csv::read(text.as_bytes(), &tuy()) {
            Ok(rec) => {
                prop_assert!(rec.len() >= 2);
                prop_assert!(rec.columns().iter().all(|c| c.values().iter().all(|v| v.is_finite())));
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn json_reader_survives_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        if let Ok(rec) = json::read(&bytes) {
            prop_assert!(rec.len() >= 2);
        }
    }

    #[test]
    fn json_reader_survives_near_valid_files(
        rows in 2usize..6,
        cut in any::<prop::sample::Index>(),
        len in 0usize..8,
        insert in prop_oneof![
            Just(""), Just("null"), Just("\"x\""), Just("1e999"), Just("-"), Just(","),
            Just("]"), Just("}"), Just("{"), Just("NaN"), Just("\"extra\": 1,"), Just("[]"),
        ],
    ) {
        let text = valid_json(rows);
        let at = cut.index(text.len());
        let end = (at + len).min(text.len());
        let (Some(head), Some(tail)) = (text.get(..at), text.get(end..)) else {
            return Ok(());
        };
        let mutated = format!("{head}{insert}{tail}");
        match json::read(mutated.as_bytes()) {
            Ok(rec) => prop_assert!(rec.len() >= 2),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn mat_reader_survives_corrupted_files(
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        compressed in any::<bool>(),
        // A highly compressed element of zeros appended (the zip-bomb shape), then
        // corrupted like the rest.
        zeros in prop::option::of(0usize..200_000),
    ) {
        let mut bytes = golden(if compressed { "mixed_rows_compressed.mat" } else { "double_columns.mat" });
        if let Some(n) = zeros {
            bytes.extend_from_slice(&compressed_zeros_element(n));
        }
        let n = bytes.len();
        for (i, b) in flips {
            bytes[i.index(n)] = b;
        }
        let _ = mat::read(&bytes, &tuy());
    }
}

#[test]
fn row_writer_rows_read_back_bit_for_bit_with_the_default_mapping() {
    let mut text = Vec::new();
    let fs = 20_000.0;
    let n = 500;
    let values: Vec<[f64; 4]> = (0..n)
        .map(|k| {
            let t = k as f64 / fs;
            [
                t,
                (t * 7.3).sin() * 25.0,
                1.0 / 3.0 + k as f64,
                -(t * 1e-3).exp(),
            ]
        })
        .collect();
    {
        let mut w = csv::RowWriter::new(&mut text, &["t", "r", "u", "y"]).expect("header");
        for row in &values {
            w.write_row(row).expect("row");
        }
        assert!(w.write_row(&[1.0, 2.0]).is_err(), "a short row is refused");
        assert_eq!(w.rows(), n as u64);
        w.flush().expect("flush");
    }
    let rec = csv::read(&text, &tuy()).expect("reads back");
    let u: Vec<f64> = values.iter().map(|v| v[2]).collect();
    let y: Vec<f64> = values.iter().map(|v| v[3]).collect();
    assert_eq!(bits(rec.values("u").expect("u")), bits(&u));
    assert_eq!(bits(rec.values("y").expect("y")), bits(&y));
    assert!((rec.sample_rate_hz() - fs).abs() < 1e-6);
}
