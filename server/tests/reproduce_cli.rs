//! The `piezolab reproduce` subcommand run as a process: JSON for scripts, Markdown
//! for people, and a clear error for a paper it does not know.

use api::reproduce::{FORMAT, Report};
use std::process::Command;

fn piezolab(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(args)
        .output()
        .expect("the piezolab binary runs")
}

fn json_report(paper: &str) -> Report {
    let out = piezolab(&["reproduce", paper, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON report")
}

fn cell(report: &Report, table: &str, row: &str, col: &str) -> f64 {
    let t = report
        .tables
        .iter()
        .find(|t| t.title.starts_with(table))
        .unwrap_or_else(|| panic!("table {table}"));
    let j = t
        .columns
        .iter()
        .position(|c| c == col)
        .unwrap_or_else(|| panic!("column {col}"));
    let r = t
        .rows
        .iter()
        .find(|r| r.label == row)
        .unwrap_or_else(|| panic!("row {row}"));
    r.cells[j]
        .simulated
        .unwrap_or_else(|| panic!("{table} / {row} / {col} is n/a"))
}

#[test]
fn ming2018_json_holds_every_table_and_passing_checks() {
    let r = json_report("ming2018");
    assert_eq!(r.format, FORMAT);
    assert_eq!(r.paper, "ming2018");
    for c in &r.checks {
        assert!(c.passed, "{}", c.name);
    }
    assert!(r.checks.len() >= 4);
    // Table 2's rows are the five signals, each with the four controllers.
    let t2 = &r.tables[0];
    assert_eq!(t2.rows.len(), 5);
    assert!(t2.rows.iter().all(|row| row.cells.len() == 4));
    assert_eq!(t2.rows[0].cells[0].published, Some(3.878));
    // The repaired model meets the stated DC gain.
    let dc = cell(&r, "Eq 4 dynamics", "repaired", "DC gain");
    assert!((dc - 0.84).abs() <= 1e-3, "{dc}");
    assert!(r.assumptions.iter().any(|a| a.contains("Ki Ts")));
}

#[test]
fn yang2014_json_has_margins_beside_table1() {
    let r = json_report("yang2014");
    for c in &r.checks {
        assert!(c.passed, "{}", c.name);
    }
    let gm = cell(&r, "Table 1", "GM continuous (dB)", "PI+HC+IS+SP");
    assert!((gm - 14.37).abs() <= 0.1, "{gm}");
    let pm = cell(&r, "Table 1", "PM continuous (deg)", "PI+HC+IS");
    assert!((pm - 77.9).abs() <= 0.5, "{pm}");
    let gm_d = cell(&r, "Table 1", "GM discrete 20 kHz (dB)", "PI+HC");
    assert!(gm_d > 0.0 && gm_d < 7.72, "{gm_d}");
    // PI alone holds the hysteresis in its loop: no linear margins, said as such.
    let t1 = r
        .tables
        .iter()
        .find(|t| t.title.starts_with("Table 1"))
        .unwrap();
    assert_eq!(t1.rows[0].cells[0].simulated, None);
    let bw = cell(
        &r,
        "Closed-loop -3 dB bandwidth",
        "from white noise (H1)",
        "PI+HC+IS",
    );
    assert!(bw > 500.0, "{bw}");
}

#[test]
fn markdown_is_the_default_and_names_the_assumptions() {
    let out = piezolab(&["reproduce", "ming2018"]);
    assert!(out.status.success());
    let md = String::from_utf8(out.stdout).unwrap();
    assert!(md.starts_with("# Reproduction: ming2018"));
    assert!(md.contains("| Sine 1 Hz |"));
    assert!(md.contains("## Assumptions"));
}

#[test]
fn an_unknown_paper_is_a_clear_error() {
    let out = piezolab(&["reproduce", "smith1959"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("ming2018") && err.contains("yang2014"),
        "{err}"
    );
}
