//! Comparison tables: the best value and the direction of every metric on a Table 2
//! of Ming et al. (2018), the exact Markdown of a small table, the CSV read back, and
//! rows without values left out.

use api::run::{
    DelayShifted, LoopTelemetry, OsGrants, Quantiles, RUN_REPORT_FORMAT, RunReport, Step, Tracking,
};
use api::table::{
    Better, ComparisonColumn, ComparisonTable, METRICS, RunMetrics, best_index, comparison_table,
    to_csv, to_markdown,
};

fn column(run_id: i64, label: &str, metrics: RunMetrics) -> ComparisonColumn {
    ComparisonColumn {
        run_id,
        label: label.into(),
        reference: "sine 1 Hz, 50 um p-p".into(),
        metrics,
    }
}

/// The four controllers of Ming et al. (2018), Table 2 and 3 (sine 1 Hz), with step
/// and bandwidth values made up to exercise every direction rule.
fn ming_columns() -> Vec<ComparisonColumn> {
    let rmse = [3.878, 0.346, 0.123, 0.043];
    let maxe = [7.173, 0.500, 0.199, 0.085];
    let rmse_pct = [7.329, 0.692, 0.245, 0.087];
    let maxe_pct = [13.558, 0.999, 0.397, 0.169];
    let rise = [None, Some(0.0021), Some(0.0012), Some(0.0013)];
    let settling = [None, None, Some(f64::NAN), Some(0.004)];
    let overshoot = [12.5, 0.0, 3.1, 0.0];
    let n_v = [2.5, 0.5, 1.0, 0.5];
    let bandwidth = [35.2, 61.0, 118.4, 102.0];
    ["Without", "FF", "MPC", "FF+MPC+I"]
        .iter()
        .enumerate()
        .map(|(i, label)| {
            column(
                i as i64 + 10,
                label,
                RunMetrics {
                    rmse_um: Some(rmse[i]),
                    maxe_um: Some(maxe[i]),
                    rmse_pct: Some(rmse_pct[i]),
                    maxe_pct: Some(maxe_pct[i]),
                    rise_time_s: rise[i],
                    settling_time_s: settling[i],
                    overshoot_pct: Some(overshoot[i]),
                    n_v: Some(n_v[i]),
                    bandwidth_hz: Some(bandwidth[i]),
                    ..RunMetrics::default()
                },
            )
        })
        .collect()
}

#[test]
fn best_values_follow_each_metrics_direction() {
    let t = comparison_table("Sine 1 Hz", "um", &ming_columns());
    let got: Vec<(&str, Option<usize>, Better)> = t
        .rows
        .iter()
        .map(|r| (r.key.as_str(), r.best, r.better))
        .collect();
    // By hand: the proposed FF+MPC+I (column 3) has the smallest errors; MPC the
    // shortest rise time; the settling time has one value (the NaN is missing), so
    // nothing to compare; FF and FF+MPC+I tie at 0 % overshoot and N_v 0.5, the first
    // wins; the largest bandwidth is MPC's 118.4 Hz, not the proposed 102 Hz.
    assert_eq!(
        got,
        vec![
            ("rmse_um", Some(3), Better::Lower),
            ("maxe_um", Some(3), Better::Lower),
            ("rmse_pct", Some(3), Better::Lower),
            ("maxe_pct", Some(3), Better::Lower),
            ("rise_time_s", Some(2), Better::Lower),
            ("settling_time_s", None, Better::Lower),
            ("overshoot_pct", Some(1), Better::Lower),
            ("n_v", Some(1), Better::Lower),
            ("bandwidth_hz", Some(2), Better::Higher),
        ]
    );
    assert_eq!(t.rows[5].values, vec![None, None, None, Some(0.004)]);
    assert_eq!(t.rows[0].label, "RMSE (µm)");
    assert_eq!(t.rows[2].label, "RMSE (%)");
    assert_eq!(t.rows[8].label, "−3 dB bandwidth (Hz)");
    let headers: Vec<(i64, &str)> = t
        .columns
        .iter()
        .map(|c| (c.run_id, c.label.as_str()))
        .collect();
    assert_eq!(
        headers,
        vec![(10, "Without"), (11, "FF"), (12, "MPC"), (13, "FF+MPC+I")]
    );

    let md = to_markdown(&t);
    assert!(
        md.contains("| RMSE (µm) | 3.878 | 0.346 | 0.123 | **0.043** |"),
        "{md}"
    );
    assert!(
        md.contains("| MAXE (%) | 13.558 | 0.999 | 0.397 | **0.169** |"),
        "{md}"
    );
    assert!(
        md.contains("| t_r (s) | — | 0.0021 | **0.0012** | 0.0013 |"),
        "{md}"
    );
    assert!(md.contains("| t_s (s) | — | — | — | 0.004 |"), "{md}");
    assert!(
        md.contains("| M_p (%) | 12.5 | **0.0** | 3.1 | 0.0 |"),
        "{md}"
    );
    assert!(
        md.contains("| −3 dB bandwidth (Hz) | 35.2 | 61.0 | **118.4** | 102.0 |"),
        "{md}"
    );
    assert!(!md.contains("J_m"), "{md}");
}

#[test]
fn direction_rules_and_ties() {
    assert_eq!(best_index(&[Some(1.0), Some(1.0)], Better::Lower), Some(0));
    assert_eq!(
        best_index(&[Some(f64::NAN), Some(2.0), Some(1.0)], Better::Higher),
        Some(1)
    );
    assert_eq!(best_index(&[None, Some(3.0)], Better::Lower), None);
    assert_eq!(
        best_index(&[Some(f64::NAN), Some(3.0)], Better::Lower),
        None
    );
    assert_eq!(best_index(&[], Better::Lower), None);
    assert_eq!(
        best_index(&[Some(0.3), Some(-0.05), Some(0.05)], Better::CloserToZero),
        Some(1)
    );
    let errors_improve_downwards = METRICS
        .iter()
        .filter(|m| m.key != "bandwidth_hz")
        .all(|m| m.better == Better::Lower);
    assert!(errors_improve_downwards);
}

#[test]
fn markdown_of_a_two_run_table() {
    let columns = [
        column(
            1,
            "FF",
            RunMetrics {
                rmse_um: Some(0.346),
                maxe_um: Some(0.5),
                bandwidth_hz: Some(61.0),
                ..RunMetrics::default()
            },
        ),
        column(
            2,
            "FF+MPC+I",
            RunMetrics {
                rmse_um: Some(0.043),
                maxe_um: Some(0.085),
                n_v: Some(0.5),
                bandwidth_hz: Some(102.5),
                ..RunMetrics::default()
            },
        ),
    ];
    let t = comparison_table("Sine 1 Hz", "um", &columns);
    assert_eq!(
        to_markdown(&t),
        "**Sine 1 Hz**\n\
         \n\
         | Metric | FF | FF+MPC+I |\n\
         |---|---:|---:|\n\
         | RMSE (µm) | 0.346 | **0.043** |\n\
         | MAXE (µm) | 0.500 | **0.085** |\n\
         | N_v | — | 0.5 |\n\
         | −3 dB bandwidth (Hz) | 61.0 | **102.5** |\n"
    );
    assert_eq!(
        to_csv(&t),
        "metric,FF,FF+MPC+I\r\n\
         rmse_um,0.346,0.043\r\n\
         maxe_um,0.5,0.085\r\n\
         n_v,,0.5\r\n\
         bandwidth_hz,61,102.5\r\n"
    );
}

#[test]
fn markdown_escapes_pipes_and_uses_the_unit() {
    let t = comparison_table(
        "a | b",
        "nm",
        &[column(
            1,
            "PI|HC",
            RunMetrics {
                j_m_um: Some(12.0),
                ..RunMetrics::default()
            },
        )],
    );
    assert_eq!(
        to_markdown(&t),
        "**a \\| b**\n\n| Metric | PI\\|HC |\n|---|---:|\n| J_m (nm) | 12 |\n"
    );
}

/// Splits CSV text into records of fields, RFC 4180 quoting respected.
fn parse_csv(text: &str) -> Vec<Vec<String>> {
    let mut records = Vec::new();
    let mut record = Vec::new();
    let mut field = String::new();
    let mut quoted = false;
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if quoted {
            match c {
                '"' if chars.peek() == Some(&'"') => {
                    chars.next();
                    field.push('"');
                }
                '"' => quoted = false,
                _ => field.push(c),
            }
        } else {
            match c {
                '"' => quoted = true,
                ',' => record.push(std::mem::take(&mut field)),
                '\r' => assert_eq!(chars.next(), Some('\n'), "a CR alone"),
                '\n' => panic!("a line ends without CR"),
                _ => field.push(c),
            }
            if c == '\r' {
                record.push(std::mem::take(&mut field));
                records.push(std::mem::take(&mut record));
            }
        }
    }
    assert!(
        field.is_empty() && record.is_empty(),
        "the last line has no CRLF"
    );
    records
}

#[test]
fn csv_reads_back_bit_exactly() {
    let awkward = [
        0.1 + 0.2,
        1e-300,
        5e-324,
        f64::MAX,
        -0.0,
        1.0 / 3.0,
        f64::INFINITY,
        123456789.125,
    ];
    let mut columns = ming_columns();
    columns[0].label = "PI, tuned \"fast\"".into();
    columns[1].label = "two\nlines".into();
    columns[2].metrics.j_m_um = Some(awkward[0]);
    columns[3].metrics.j_m_um = Some(awkward[1]);
    columns[0].metrics.j_e_um = Some(awkward[2]);
    columns[1].metrics.j_e_um = Some(awkward[3]);
    columns[2].metrics.j_e_um = Some(awkward[4]);
    columns[3].metrics.j_e_um = Some(awkward[5]);
    columns[0].metrics.bandwidth_hz = Some(awkward[6]);
    columns[1].metrics.bandwidth_hz = Some(awkward[7]);
    let t = comparison_table("Sine 1 Hz", "um", &columns);
    let records = parse_csv(&to_csv(&t));

    let header: Vec<&str> = records[0].iter().map(String::as_str).collect();
    assert_eq!(
        header,
        vec![
            "metric",
            "PI, tuned \"fast\"",
            "two\nlines",
            "MPC",
            "FF+MPC+I"
        ]
    );
    assert_eq!(records.len(), t.rows.len() + 1);
    for (row, record) in t.rows.iter().zip(&records[1..]) {
        assert_eq!(record[0], row.key);
        assert_eq!(record.len(), row.values.len() + 1);
        for (v, cell) in row.values.iter().zip(&record[1..]) {
            let parsed = (!cell.is_empty()).then(|| cell.parse::<f64>().expect("a number"));
            assert_eq!(
                parsed.map(f64::to_bits),
                v.map(f64::to_bits),
                "{} {cell}",
                row.key
            );
        }
    }
}

#[test]
fn rows_without_any_value_are_left_out() {
    let only_tracking = RunMetrics {
        rmse_um: Some(0.1),
        maxe_um: Some(0.2),
        ..RunMetrics::default()
    };
    let t = comparison_table(
        "T",
        "um",
        &[
            column(1, "A", only_tracking),
            column(2, "B", RunMetrics::default()),
        ],
    );
    let keys: Vec<&str> = t.rows.iter().map(|r| r.key.as_str()).collect();
    assert_eq!(keys, vec!["rmse_um", "maxe_um"]);
    assert_eq!(t.rows[0].values, vec![Some(0.1), None]);
    assert_eq!(t.rows[0].best, None);

    let nan_only = RunMetrics {
        n_v: Some(f64::NAN),
        ..RunMetrics::default()
    };
    let empty = comparison_table("E", "um", &[column(1, "A", nan_only)]);
    assert!(empty.rows.is_empty());
    assert_eq!(to_markdown(&empty), "**E**\n\n| Metric | A |\n|---|---:|\n");
    assert_eq!(to_csv(&empty), "metric,A\r\n");
}

#[test]
fn json_is_the_serde_form() {
    let t = comparison_table("Sine 1 Hz", "um", &ming_columns());
    let json = serde_json::to_value(&t).unwrap();
    assert_eq!(json["rows"][0]["key"], "rmse_um");
    assert_eq!(json["rows"][0]["best"], 3);
    assert_eq!(json["rows"][8]["better"], "higher");
    assert_eq!(json["rows"][5]["values"][0], serde_json::Value::Null);
    assert_eq!(json["columns"][3]["label"], "FF+MPC+I");
    let back: ComparisonTable = serde_json::from_value(json).unwrap();
    assert_eq!(back, t);

    let partial: RunMetrics = serde_json::from_str(r#"{"rmse_um": 0.5}"#).unwrap();
    assert_eq!(partial.rmse_um, Some(0.5));
    assert_eq!(partial.bandwidth_hz, None);
}

#[test]
fn metrics_come_from_a_run_report() {
    let q = Quantiles {
        p50_us: 1.0,
        p99_us: 2.0,
        p999_us: 3.0,
        max_us: 4.0,
    };
    let report = RunReport {
        format: RUN_REPORT_FORMAT.into(),
        backend: "sim".into(),
        controller: "pi".into(),
        reference: "step".into(),
        sample_rate_hz: 20_000.0,
        samples: 100,
        tracked_samples: 90,
        end: "completed".into(),
        aborted: false,
        tracking: Some(Tracking {
            rmse: 0.2,
            maxe: 0.9,
            reference_range: 10.0,
            rmse_pct: 2.0,
            maxe_pct: 9.0,
        }),
        delay_shifted: Some(DelayShifted {
            k_star: 3,
            j_m: 0.4,
            j_e: f64::NAN,
        }),
        step: Some(Step {
            rise_time_s: Some(0.001),
            settling_time_s: None,
            overshoot_pct: 4.5,
            n_v: 0.5,
        }),
        bandwidth_hz: Some(f64::INFINITY),
        telemetry: LoopTelemetry {
            lateness: q,
            compute: q,
            missed_deadlines: 0,
            clamped: 0,
            slew_limited: 0,
            missing_readings: 0,
            qp_fallbacks: 0,
            samples_dropped: 0,
            link_lost: 0,
            link_stale: 0,
            link_malformed: 0,
            spin_us: 0.0,
        },
        os: OsGrants {
            priority: String::new(),
            affinity: String::new(),
            memory_lock: String::new(),
            timer_slack: String::new(),
        },
        recording: None,
        internal_model: None,
        front: None,
    };
    assert_eq!(
        RunMetrics::from_report(&report),
        RunMetrics {
            rmse_um: Some(0.2),
            maxe_um: Some(0.9),
            rmse_pct: Some(2.0),
            maxe_pct: Some(9.0),
            j_m_um: Some(0.4),
            j_e_um: None,
            rise_time_s: Some(0.001),
            settling_time_s: None,
            overshoot_pct: Some(4.5),
            n_v: Some(0.5),
            bandwidth_hz: None,
        }
    );
    let status = api::live::LiveStatus::from_telemetry(7, &report.telemetry);
    assert_eq!(status.ticks, 7);
    assert_eq!(status.lateness_p99_us, 2.0);
    assert_eq!(status.lateness_p999_us, 3.0);
    assert_eq!(status.lateness_max_us, 4.0);
}
