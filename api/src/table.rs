//! Comparison tables in the form of the papers' Tables 2 and 3: several runs side by
//! side, one column per run and one row per metric, with the best value of each row
//! marked; rendered as Markdown or CSV (the JSON form is the serde form of
//! [`ComparisonTable`]).

use serde::{Deserialize, Serialize};

use crate::run::RunReport;

/// The metrics of one run that a comparison table can show; `None` where the run
/// has no such metric (e.g. step metrics of a sine run).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub struct RunMetrics {
    /// RMSE of r − y, output unit (000 eq 30).
    pub rmse_um: Option<f64>,
    /// MAXE of r − y, output unit (000 eq 31).
    pub maxe_um: Option<f64>,
    /// RMSE, % of the reference range.
    pub rmse_pct: Option<f64>,
    /// MAXE, % of the reference range.
    pub maxe_pct: Option<f64>,
    /// Delay-shifted maximum error J_m, output unit (001 eq 21).
    pub j_m_um: Option<f64>,
    /// Delay-shifted RMS error J_e, output unit (001 eq 22).
    pub j_e_um: Option<f64>,
    /// 10-90 % rise time t_r, s.
    pub rise_time_s: Option<f64>,
    /// ±2 % settling time t_s, s.
    pub settling_time_s: Option<f64>,
    /// Overshoot M_p, % of the step.
    pub overshoot_pct: Option<f64>,
    /// Vibration count N_v (001).
    pub n_v: Option<f64>,
    /// −3 dB closed-loop bandwidth, Hz.
    pub bandwidth_hz: Option<f64>,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl RunMetrics {
    /// The metrics a run report carries; values that are not finite become `None`.
    pub fn from_report(report: &RunReport) -> Self {
        let t = report.tracking.as_ref();
        let d = report.delay_shifted.as_ref();
        let s = report.step.as_ref();
        Self {
            rmse_um: t.and_then(|t| finite(t.rmse)),
            maxe_um: t.and_then(|t| finite(t.maxe)),
            rmse_pct: t.and_then(|t| finite(t.rmse_pct)),
            maxe_pct: t.and_then(|t| finite(t.maxe_pct)),
            j_m_um: d.and_then(|d| finite(d.j_m)),
            j_e_um: d.and_then(|d| finite(d.j_e)),
            rise_time_s: s.and_then(|s| s.rise_time_s).and_then(finite),
            settling_time_s: s.and_then(|s| s.settling_time_s).and_then(finite),
            overshoot_pct: s.and_then(|s| finite(s.overshoot_pct)),
            n_v: s.and_then(|s| finite(s.n_v)),
            bandwidth_hz: report.bandwidth_hz.and_then(finite),
        }
    }

    /// The value of the metric whose key (a field name, e.g. `rmse_um`) is `key`.
    pub fn get(&self, key: &str) -> Option<f64> {
        METRICS
            .iter()
            .find(|m| m.key == key)
            .and_then(|m| (m.value)(self))
    }
}

/// Which way a metric improves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Better {
    /// Smaller is better (errors, times, overshoot, N_v).
    Lower,
    /// Larger is better (bandwidth).
    Higher,
    /// Smaller magnitude is better (a signed error).
    CloserToZero,
}

impl Better {
    /// Whether `a` is strictly better than `b` (false if either is NaN).
    pub fn prefers(self, a: f64, b: f64) -> bool {
        match self {
            Self::Lower => a < b,
            Self::Higher => a > b,
            Self::CloserToZero => a.abs() < b.abs(),
        }
    }
}

/// What a metric's values are measured in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MetricUnit {
    /// The model's output unit (the table's `unit`).
    Output,
    /// Percent.
    Percent,
    /// Seconds.
    Seconds,
    /// Hertz.
    Hertz,
    /// A plain number.
    Count,
}

/// One metric a comparison table can have a row for.
#[derive(Debug, Clone, Copy)]
pub struct Metric {
    /// The row key: the [`RunMetrics`] field name.
    pub key: &'static str,
    /// The row label without its unit, e.g. `RMSE`.
    pub name: &'static str,
    /// The unit of the values.
    pub unit: MetricUnit,
    /// Which way the metric improves.
    pub better: Better,
    /// Reads the metric from a run's metrics.
    pub value: fn(&RunMetrics) -> Option<f64>,
}

impl Metric {
    /// The row label for a table whose output unit is `unit`, e.g. `RMSE (µm)`.
    pub fn label(&self, unit: &str) -> String {
        let u = match self.unit {
            MetricUnit::Output => display_unit(unit),
            MetricUnit::Percent => "%",
            MetricUnit::Seconds => "s",
            MetricUnit::Hertz => "Hz",
            MetricUnit::Count => "",
        };
        if u.is_empty() {
            self.name.to_owned()
        } else {
            format!("{} ({u})", self.name)
        }
    }
}

/// A unit as a reader writes it: `um` is `µm`, any other as given.
pub fn display_unit(unit: &str) -> &str {
    if unit == "um" { "µm" } else { unit }
}

/// Every metric, in the order of a table's rows.
pub const METRICS: [Metric; 11] = [
    Metric {
        key: "rmse_um",
        name: "RMSE",
        unit: MetricUnit::Output,
        better: Better::Lower,
        value: |m| m.rmse_um,
    },
    Metric {
        key: "maxe_um",
        name: "MAXE",
        unit: MetricUnit::Output,
        better: Better::Lower,
        value: |m| m.maxe_um,
    },
    Metric {
        key: "rmse_pct",
        name: "RMSE",
        unit: MetricUnit::Percent,
        better: Better::Lower,
        value: |m| m.rmse_pct,
    },
    Metric {
        key: "maxe_pct",
        name: "MAXE",
        unit: MetricUnit::Percent,
        better: Better::Lower,
        value: |m| m.maxe_pct,
    },
    Metric {
        key: "j_m_um",
        name: "J_m",
        unit: MetricUnit::Output,
        better: Better::Lower,
        value: |m| m.j_m_um,
    },
    Metric {
        key: "j_e_um",
        name: "J_e",
        unit: MetricUnit::Output,
        better: Better::Lower,
        value: |m| m.j_e_um,
    },
    Metric {
        key: "rise_time_s",
        name: "t_r",
        unit: MetricUnit::Seconds,
        better: Better::Lower,
        value: |m| m.rise_time_s,
    },
    Metric {
        key: "settling_time_s",
        name: "t_s",
        unit: MetricUnit::Seconds,
        better: Better::Lower,
        value: |m| m.settling_time_s,
    },
    Metric {
        key: "overshoot_pct",
        name: "M_p",
        unit: MetricUnit::Percent,
        better: Better::Lower,
        value: |m| m.overshoot_pct,
    },
    Metric {
        key: "n_v",
        name: "N_v",
        unit: MetricUnit::Count,
        better: Better::Lower,
        value: |m| m.n_v,
    },
    Metric {
        key: "bandwidth_hz",
        name: "−3 dB bandwidth",
        unit: MetricUnit::Hertz,
        better: Better::Higher,
        value: |m| m.bandwidth_hz,
    },
];

/// One run to compare: the column of a table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComparisonColumn {
    /// The run.
    pub run_id: i64,
    /// The column header, e.g. `FF+MPC+I`.
    pub label: String,
    /// The run's reference in its text form.
    pub reference: String,
    /// The run's metrics.
    pub metrics: RunMetrics,
}

/// The header of one column of a table: which run it shows.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ColumnHeader {
    /// The run.
    pub run_id: i64,
    /// The column header, e.g. `FF+MPC+I`.
    pub label: String,
    /// The run's reference in its text form.
    pub reference: String,
}

/// One metric across the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComparisonRow {
    /// The metric's key, e.g. `rmse_um`.
    pub key: String,
    /// The metric's label, e.g. `RMSE (µm)`.
    pub label: String,
    /// One value per column, `None` where the run has none.
    pub values: Vec<Option<f64>>,
    /// Index of the column with the best value (see [`best_index`]).
    pub best: Option<usize>,
    /// Which way the metric improves.
    pub better: Better,
}

/// Runs side by side: one column per run, one row per metric.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComparisonTable {
    /// Title, e.g. `Sine 1 Hz`.
    pub title: String,
    /// The output unit of the model (`um`).
    pub unit: String,
    /// The runs, in column order.
    pub columns: Vec<ColumnHeader>,
    /// The metrics at least one run has, in the order of [`METRICS`].
    pub rows: Vec<ComparisonRow>,
}

/// The index of the best of `values` by `better`: `None` when fewer than two values
/// are present (nothing to compare); NaN and `None` are never best; of equal values
/// the first wins.
pub fn best_index(values: &[Option<f64>], better: Better) -> Option<usize> {
    let present = values.iter().flatten().filter(|v| !v.is_nan()).count();
    if present < 2 {
        return None;
    }
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in values.iter().enumerate() {
        let Some(v) = *v else { continue };
        if v.is_nan() {
            continue;
        }
        if best.is_none_or(|(_, b)| better.prefers(v, b)) {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

/// Builds the table of `columns`: a row for every metric that at least one run has
/// (a NaN counts as missing and is stored as `None`), its best column marked.
pub fn comparison_table(title: &str, unit: &str, columns: &[ComparisonColumn]) -> ComparisonTable {
    let rows = METRICS
        .iter()
        .filter_map(|m| {
            let values: Vec<Option<f64>> = columns
                .iter()
                .map(|c| (m.value)(&c.metrics).filter(|v| !v.is_nan()))
                .collect();
            values.iter().any(Option::is_some).then(|| ComparisonRow {
                key: m.key.to_owned(),
                label: m.label(unit),
                best: best_index(&values, m.better),
                values,
                better: m.better,
            })
        })
        .collect();
    ComparisonTable {
        title: title.to_owned(),
        unit: unit.to_owned(),
        columns: columns
            .iter()
            .map(|c| ColumnHeader {
                run_id: c.run_id,
                label: c.label.clone(),
                reference: c.reference.clone(),
            })
            .collect(),
        rows,
    }
}

/// Significant digits a Markdown cell shows.
const SIGNIFICANT: i32 = 4;

/// The most decimals a Markdown cell shows.
const MAX_DECIMALS: usize = 9;

/// The decimals that show `v` to [`SIGNIFICANT`] digits, trailing zeros dropped.
fn decimals_for(v: f64) -> usize {
    if !v.is_finite() || v == 0.0 {
        return 0;
    }
    let mag = v.abs().log10().floor() as i32;
    let d = (SIGNIFICANT - 1 - mag).clamp(0, MAX_DECIMALS as i32) as usize;
    let s = format!("{v:.d$}");
    match s.split_once('.') {
        Some((_, frac)) => frac.trim_end_matches('0').len(),
        None => 0,
    }
}

/// The number of decimals of a row: the fewest that show every value to four
/// significant digits, so that the row's numbers line up.
fn row_decimals(values: &[Option<f64>]) -> usize {
    values
        .iter()
        .flatten()
        .map(|&v| decimals_for(v))
        .max()
        .unwrap_or(0)
}

fn markdown_number(v: f64, decimals: usize) -> String {
    if v.is_nan() {
        "—".into()
    } else if v == f64::INFINITY {
        "∞".into()
    } else if v == f64::NEG_INFINITY {
        "−∞".into()
    } else {
        format!("{v:.decimals$}")
    }
}

fn markdown_text(s: &str) -> String {
    s.replace('|', "\\|").replace(['\r', '\n'], " ")
}

/// Renders `table` as a GitHub Markdown table under its title in bold: one column per
/// run, the best value of each row in **bold**, a missing value as `—`.
///
/// Each value is rounded to four significant digits and every value of a row is
/// printed with the same number of decimals, the fewest that show all of them.
pub fn to_markdown(table: &ComparisonTable) -> String {
    let mut s = format!("**{}**\n\n| Metric |", markdown_text(&table.title));
    for c in &table.columns {
        s.push_str(&format!(" {} |", markdown_text(&c.label)));
    }
    s.push_str("\n|---|");
    for _ in &table.columns {
        s.push_str("---:|");
    }
    s.push('\n');
    for row in &table.rows {
        let decimals = row_decimals(&row.values);
        s.push_str(&format!("| {} |", markdown_text(&row.label)));
        for (i, v) in row.values.iter().enumerate() {
            let text = v.map_or_else(|| "—".into(), |v| markdown_number(v, decimals));
            if row.best == Some(i) {
                s.push_str(&format!(" **{text}** |"));
            } else {
                s.push_str(&format!(" {text} |"));
            }
        }
        s.push('\n');
    }
    s
}

/// A CSV field, quoted (RFC 4180) if it holds a comma, a quote or a line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\r', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// Renders `table` as CSV (RFC 4180, CRLF line ends): the header
/// `metric,<label1>,<label2>,...`, then one line per row led by the metric's key.
///
/// Numbers are written in full precision (Rust's shortest round-trip form, so parsing
/// gives back the same `f64`; `inf`, `-inf` and `NaN` as such); a missing value is an
/// empty field.
pub fn to_csv(table: &ComparisonTable) -> String {
    let mut s = String::from("metric");
    for c in &table.columns {
        s.push(',');
        s.push_str(&csv_field(&c.label));
    }
    s.push_str("\r\n");
    for row in &table.rows {
        s.push_str(&csv_field(&row.key));
        for v in &row.values {
            s.push(',');
            if let Some(v) = v {
                s.push_str(&v.to_string());
            }
        }
        s.push_str("\r\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_the_field_names() {
        let m = RunMetrics {
            rmse_um: Some(1.0),
            maxe_um: Some(2.0),
            rmse_pct: Some(3.0),
            maxe_pct: Some(4.0),
            j_m_um: Some(5.0),
            j_e_um: Some(6.0),
            rise_time_s: Some(7.0),
            settling_time_s: Some(8.0),
            overshoot_pct: Some(9.0),
            n_v: Some(10.0),
            bandwidth_hz: Some(11.0),
        };
        let json = serde_json::to_value(m).unwrap();
        for (i, metric) in METRICS.iter().enumerate() {
            assert_eq!(json[metric.key], (i + 1) as f64, "{}", metric.key);
            assert_eq!(m.get(metric.key), Some((i + 1) as f64));
        }
        assert_eq!(json.as_object().unwrap().len(), METRICS.len());
        assert_eq!(m.get("nope"), None);
    }

    #[test]
    fn decimals_show_four_significant_digits() {
        assert_eq!(decimals_for(3.878), 3);
        assert_eq!(decimals_for(0.043), 3);
        assert_eq!(decimals_for(0.5), 1);
        assert_eq!(decimals_for(0.04321), 5);
        assert_eq!(decimals_for(110.58), 1);
        assert_eq!(decimals_for(123456.0), 0);
        assert_eq!(decimals_for(0.0), 0);
        assert_eq!(decimals_for(9.99996), 0);
        assert_eq!(decimals_for(f64::INFINITY), 0);
        assert_eq!(decimals_for(1e-30), 0);
        assert_eq!(row_decimals(&[Some(3.878), None, Some(0.5)]), 3);
        assert_eq!(row_decimals(&[None]), 0);
    }

    #[test]
    fn closer_to_zero_compares_magnitudes() {
        let v = [Some(-0.2), Some(0.1), Some(-0.1), None];
        assert_eq!(best_index(&v, Better::CloserToZero), Some(1));
        assert_eq!(best_index(&v, Better::Lower), Some(0));
        assert_eq!(best_index(&v, Better::Higher), Some(1));
    }

    #[test]
    fn csv_quotes_what_needs_it() {
        assert_eq!(csv_field("FF+MPC+I"), "FF+MPC+I");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_field("two\nlines"), "\"two\nlines\"");
    }
}
