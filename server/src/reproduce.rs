//! `piezolab reproduce`: runs a paper's experiments on the simulator and prints the
//! tables (Markdown, or JSON for scripts).

use anyhow::{Context, Result};
use api::reproduce::{Cell, Check, FORMAT, Report, Row, Table};
use clap::{Args as ClapArgs, ValueEnum};
use control::papers::{ming2018, yang2014};
use std::io::Write;

/// Which paper to reproduce.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Paper {
    /// Ming, Ling, Feng, Xiao (IJPEM 2018): FF + MPC + integral compensation.
    Ming2018,
    /// Yang, Gu, Zhu (Mechatronics 2014): PI + hysteresis compensation + ZV shaper + Smith predictor.
    Yang2014,
}

/// Arguments of `piezolab reproduce`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The paper.
    #[arg(value_enum)]
    paper: Paper,
    /// Print the report as JSON (`piezolab.reproduction/1`) instead of Markdown.
    #[arg(long)]
    json: bool,
}

/// Runs the reproduction and prints it.
pub fn run(args: &Args) -> Result<()> {
    let report = match args.paper {
        Paper::Ming2018 => ming2018_report(&ming2018::reproduce().context("reproducing ming2018")?),
        Paper::Yang2014 => yang2014_report(&yang2014::reproduce().context("reproducing yang2014")?),
    };
    let text = if args.json {
        serde_json::to_string_pretty(&report).context("encoding the report as JSON")?
    } else {
        report.to_markdown()
    };
    let mut out = std::io::stdout().lock();
    writeln!(out, "{text}").context("writing the report")?;
    Ok(())
}

fn strings(items: &[&str]) -> Vec<String> {
    items.iter().map(|s| s.to_string()).collect()
}

/// Tables 2 and 3 of 000, the constrained runs, and the model check.
fn ming2018_report(m: &ming2018::Ming2018) -> Report {
    let columns: Vec<String> = ming2018::COLUMNS
        .iter()
        .map(|c| c.label().to_string())
        .collect();
    let mut tables = Vec::new();
    type PickPub = fn(&ming2018::Published) -> ([f64; 4], [f64; 4]);
    type PickSim = fn(&control::scenario::Tracking) -> f64;
    let picks: [(&str, PickPub, PickSim); 2] = [
        ("Table 2: RMSE", |p| (p.rmse_um, p.rmse_pct), |t| t.rmse),
        ("Table 3: MAXE", |p| (p.maxe_um, p.maxe_pct), |t| t.maxe),
    ];
    for (title, pick_pub, pick_sim) in picks {
        let table = |unit: &str, pct: bool| {
            let rows = m
                .signals
                .iter()
                .map(|s| {
                    let (um, pc) = pick_pub(&s.published);
                    let published = if pct { pc } else { um };
                    Row {
                        label: s.signal.label(),
                        cells: published
                            .iter()
                            .zip(&s.unconstrained)
                            .map(|(p, t)| {
                                let v = pick_sim(t);
                                Cell::new(
                                    Some(*p),
                                    if pct {
                                        100.0 * v / t.reference_range
                                    } else {
                                        v
                                    },
                                )
                            })
                            .collect(),
                    }
                })
                .collect();
            let title = if pct {
                format!("{title} as % of the motion range")
            } else {
                title.to_string()
            };
            Table {
                title,
                unit: unit.into(),
                columns: columns.clone(),
                rows,
            }
        };
        tables.push(table("um", false));
        tables.push(table("%", true));
    }
    let constrained_rows = m
        .signals
        .iter()
        .map(|s| Row {
            label: s.signal.label(),
            cells: vec![
                Cell::new(None, s.constrained[0].rmse),
                Cell::new(None, s.constrained[1].rmse),
                Cell::new(None, s.constrained[0].maxe),
                Cell::new(None, s.constrained[1].maxe),
                Cell::new(None, s.qp_fallbacks as f64),
            ],
        })
        .collect();
    tables.push(Table {
        title: "Constrained MPC (eq 25): u in [0, 10] V, du in [-0.1, 0.1] V".into(),
        unit: "um".into(),
        columns: strings(&[
            "MPC RMSE",
            "FF+MPC+I RMSE",
            "MPC MAXE",
            "FF+MPC+I MAXE",
            "QP fallbacks",
        ]),
        rows: constrained_rows,
    });
    tables.push(Table {
        title: "Eq 4 dynamics: printed and repaired".into(),
        unit: String::new(),
        columns: strings(&["spectral radius", "DC gain", "max |change of Ad|"]),
        rows: vec![
            Row {
                label: "printed".into(),
                cells: vec![
                    Cell::new(None, m.printed_spectral_radius),
                    Cell::new(Some(0.84), m.printed_dc_gain),
                    Cell::new(None, 0.0),
                ],
            },
            Row {
                label: "repaired".into(),
                cells: vec![
                    Cell::new(None, m.repaired_spectral_radius),
                    Cell::new(Some(0.84), m.repaired_dc_gain),
                    Cell::new(None, m.repair_max_change),
                ],
            },
        ],
    });
    let mut checks = vec![
        Check {
            name: "RMSE: open loop > FF > MPC > FF+MPC+I for every signal".into(),
            passed: m.ordering_holds(),
        },
        Check {
            name: "RMSE with the constrained MPC: open loop > FF > MPC > FF+MPC+I for every signal"
                .into(),
            passed: m.constrained_ordering_holds(),
        },
    ];
    for f in &m.printed_findings {
        checks.push(Check {
            name: format!("printed model flagged: {f}"),
            passed: true,
        });
    }
    Report {
        format: FORMAT.into(),
        paper: "ming2018".into(),
        citation: "M. Ming, J. Ling, Z. Feng, X. Xiao, \"A Model Prediction Control Design for Inverse Multiplicative Structure Based Feedforward Hysteresis Compensation of a Piezo Nanopositioning Stage\", IJPEM 2018".into(),
        assumptions: strings(ming2018::ASSUMPTIONS),
        tables,
        checks,
    }
}

/// Table 1 (margins, step metrics), Table 2 (J_m, J_e) and the bandwidths of 001.
fn yang2014_report(y: &yang2014::Yang2014) -> Report {
    let columns: Vec<String> = y
        .variants
        .iter()
        .map(|v| v.variant.label().to_string())
        .collect();
    let nan_none = |m: Option<f64>| m.unwrap_or(f64::NAN);
    let row = |label: &str, f: &dyn Fn(&yang2014::VariantResult) -> (Option<f64>, f64)| Row {
        label: label.into(),
        cells: y
            .variants
            .iter()
            .map(|v| {
                let (p, s) = f(v);
                Cell::new(p, s)
            })
            .collect(),
    };
    let t1 = |v: &yang2014::VariantResult, i: usize| Some(v.variant.published_table1()[i]);
    let table1 = Table {
        title: "Table 1: margins and step response".into(),
        unit: String::new(),
        columns: columns.clone(),
        rows: vec![
            row("GM continuous (dB)", &|v| {
                (t1(v, 0), nan_none(v.margins_continuous.map(|m| m.gm_db)))
            }),
            row("PM continuous (deg)", &|v| {
                (t1(v, 1), nan_none(v.margins_continuous.map(|m| m.pm_deg)))
            }),
            row("GM discrete 20 kHz (dB)", &|v| {
                (None, nan_none(v.margins_discrete.map(|m| m.gm_db)))
            }),
            row("PM discrete 20 kHz (deg)", &|v| {
                (None, nan_none(v.margins_discrete.map(|m| m.pm_deg)))
            }),
            row("t_r (ms)", &|v| (t1(v, 2), v.step.rise_ms)),
            row("t_s (ms)", &|v| (t1(v, 3), v.step.settling_ms)),
            row("N_v", &|v| (t1(v, 4), v.step.n_v)),
            row("M_p (%)", &|v| (t1(v, 5), v.step.overshoot_pct)),
        ],
    };
    let tracking: Vec<&yang2014::VariantResult> = y
        .variants
        .iter()
        .filter(|v| yang2014::TRACKING_VARIANTS.contains(&v.variant))
        .collect();
    let tcols: Vec<String> = tracking
        .iter()
        .map(|v| v.variant.label().to_string())
        .collect();
    let mut rows2 = Vec::new();
    for (i, f) in ["10 Hz", "50 Hz", "100 Hz"].iter().enumerate() {
        for (j, name) in ["J_m", "J_e"].iter().enumerate() {
            rows2.push(Row {
                label: format!("{f} {name} (um)"),
                cells: tracking
                    .iter()
                    .map(|v| {
                        let p = v
                            .variant
                            .published_table2()
                            .map(|t| if j == 0 { t[i].0 } else { t[i].1 });
                        let s = if j == 0 { v.sine[i].0 } else { v.sine[i].1 };
                        Cell::new(p, s)
                    })
                    .collect(),
            });
        }
        rows2.push(Row {
            label: format!("{f} k* (samples)"),
            cells: tracking
                .iter()
                .map(|v| Cell::new(None, v.sine[i].2 as f64))
                .collect(),
        });
    }
    let table2 = Table {
        title: "Table 2: delay-shifted tracking errors".into(),
        unit: "um".into(),
        columns: tcols.clone(),
        rows: rows2,
    };
    let table3 = Table {
        title: "Closed-loop -3 dB bandwidth (section 4.3)".into(),
        unit: "Hz".into(),
        columns: tcols,
        rows: vec![
            Row {
                label: "from white noise (H1)".into(),
                cells: tracking
                    .iter()
                    .map(|v| Cell::new(v.variant.published_bandwidth_hz(), v.bandwidth_measured_hz))
                    .collect(),
            },
            Row {
                label: "from the linear model".into(),
                cells: tracking
                    .iter()
                    .map(|v| {
                        Cell::new(
                            v.variant.published_bandwidth_hz(),
                            nan_none(v.bandwidth_model_hz),
                        )
                    })
                    .collect(),
            },
        ],
    };
    let shaper = Table {
        title: "ZV shaper (eq 20) and hysteresis compensation (Fig. 10)".into(),
        unit: String::new(),
        columns: strings(&["value"]),
        rows: vec![
            Row {
                label: "A1".into(),
                cells: vec![Cell::new(Some(0.5334), y.shaper.0)],
            },
            Row {
                label: "A2".into(),
                cells: vec![Cell::new(Some(0.4666), y.shaper.1)],
            },
            Row {
                label: "t2 (s)".into(),
                cells: vec![Cell::new(Some(2.6641e-4), y.shaper.2)],
            },
            Row {
                label: "mode frequency (Hz)".into(),
                cells: vec![Cell::new(Some(1878.0), y.mode.0)],
            },
            Row {
                label: "mode damping".into(),
                cells: vec![Cell::new(Some(0.0426), y.mode.1)],
            },
            Row {
                label: "loop width without HC (%)".into(),
                cells: vec![Cell::new(Some(13.5), y.loop_width_pct_uncompensated)],
            },
            Row {
                label: "loop width with HC (%)".into(),
                cells: vec![Cell::new(Some(0.8), y.loop_width_pct_compensated)],
            },
            Row {
                label: "compensator fit RMSE (% of voltage range)".into(),
                cells: vec![Cell::new(None, y.hc_fit_rmse_pct)],
            },
        ],
    };
    let checks = y
        .checks()
        .into_iter()
        .map(|(name, passed)| Check { name, passed })
        .collect();
    Report {
        format: FORMAT.into(),
        paper: "yang2014".into(),
        citation: "M.-J. Yang, G.-Y. Gu, L.-M. Zhu, \"High-bandwidth tracking control of piezo-actuated nanopositioning stages using closed-loop input shaper\", Mechatronics 24 (2014) 724-733".into(),
        assumptions: strings(yang2014::ASSUMPTIONS),
        tables: vec![table1, table2, table3, shaper],
        checks,
    }
}
