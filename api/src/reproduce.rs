//! The report of `piezolab reproduce`: the papers' tables with simulated values
//! beside the published ones, and every assumption the papers leave open.

use serde::{Deserialize, Serialize};

/// Format tag of a reproduction report.
pub const FORMAT: &str = "piezolab.reproduction/1";

/// One paper reproduced: tables and the assumptions behind them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Always [`FORMAT`].
    pub format: String,
    /// Short name, e.g. `ming2018`.
    pub paper: String,
    /// Full citation.
    pub citation: String,
    /// Every choice the paper leaves open, in plain words.
    pub assumptions: Vec<String>,
    /// The reproduced tables.
    pub tables: Vec<Table>,
    /// Checks the reproduction makes about itself (orderings, tolerances), with their outcome.
    pub checks: Vec<Check>,
}

/// One table: rows of cells, each simulated beside published.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// Title, e.g. "Table 2: RMSE".
    pub title: String,
    /// Unit of the values (`um`, `dB`, `deg`, `ms`, `%`, `Hz`, or empty).
    pub unit: String,
    /// Column headers (one per cell of a row).
    pub columns: Vec<String>,
    /// The rows.
    pub rows: Vec<Row>,
}

/// One row of a table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Row label, e.g. "Sine 1 Hz".
    pub label: String,
    /// One cell per column.
    pub cells: Vec<Cell>,
}

/// A simulated value beside the published one (if the paper gives it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// The paper's value, if printed.
    pub published: Option<f64>,
    /// The value piezolab computes; `None` where it does not apply (e.g. the linear
    /// margins of a loop that holds a hysteresis) or is not a finite number.
    pub simulated: Option<f64>,
}

impl Cell {
    /// A cell from a published and a simulated value; a NaN or infinite simulated
    /// value becomes `None` (JSON has no such numbers).
    pub fn new(published: Option<f64>, simulated: f64) -> Self {
        Self {
            published,
            simulated: simulated.is_finite().then_some(simulated),
        }
    }
}

/// A named check and whether it holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// What is checked, in words.
    pub name: String,
    /// Whether it holds.
    pub passed: bool,
}

impl Report {
    /// Renders the report as Markdown: one table per table, cells as `simulated (published)`
    /// (plain `simulated` in a table where the paper publishes nothing).
    pub fn to_markdown(&self) -> String {
        let mut s = format!("# Reproduction: {}\n\n{}\n\n", self.paper, self.citation);
        for t in &self.tables {
            s.push_str(&format!("## {}", t.title));
            if !t.unit.is_empty() {
                s.push_str(&format!(" [{}]", t.unit));
            }
            let any_published = t
                .rows
                .iter()
                .flat_map(|r| &r.cells)
                .any(|c| c.published.is_some());
            if any_published {
                s.push_str("\n\nEach cell: simulated (published; – where the paper gives none).");
            }
            s.push_str("\n\n| |");
            for c in &t.columns {
                s.push_str(&format!(" {c} |"));
            }
            s.push_str("\n|---|");
            for _ in &t.columns {
                s.push_str("---|");
            }
            s.push('\n');
            for r in &t.rows {
                s.push_str(&format!("| {} |", r.label));
                for c in &r.cells {
                    let text = if any_published {
                        format_cell(c)
                    } else {
                        sig4_opt(c.simulated)
                    };
                    s.push_str(&format!(" {text} |"));
                }
                s.push('\n');
            }
            s.push('\n');
        }
        if !self.checks.is_empty() {
            s.push_str("## Checks\n\n");
            for c in &self.checks {
                s.push_str(&format!(
                    "- [{}] {}\n",
                    if c.passed { "x" } else { " " },
                    c.name
                ));
            }
            s.push('\n');
        }
        s.push_str("## Assumptions\n\n");
        for a in &self.assumptions {
            s.push_str(&format!("- {a}\n"));
        }
        s
    }
}

/// `simulated (published)` with four significant digits, or `simulated (–)`; a
/// missing simulated value reads `n/a`.
pub fn format_cell(c: &Cell) -> String {
    match c.published {
        Some(p) => format!("{} ({})", sig4_opt(c.simulated), sig4(p)),
        None => format!("{} (–)", sig4_opt(c.simulated)),
    }
}

fn sig4_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), sig4)
}

fn sig4(v: f64) -> String {
    if !v.is_finite() {
        return if v.is_nan() {
            "n/a".into()
        } else if v > 0.0 {
            "∞".into()
        } else {
            "−∞".into()
        };
    }
    if v.fract() == 0.0 && v.abs() < 1e6 {
        return format!("{v:.0}");
    }
    let mag = v.abs().log10().floor() as i32;
    let decimals = (3 - mag).clamp(0, 8) as usize;
    format!("{v:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_has_every_cell_and_assumption() {
        let r = Report {
            format: FORMAT.into(),
            paper: "p".into(),
            citation: "c".into(),
            assumptions: vec!["offset 0".into()],
            tables: vec![Table {
                title: "T".into(),
                unit: "um".into(),
                columns: vec!["A".into(), "B".into(), "C".into()],
                rows: vec![Row {
                    label: "x".into(),
                    cells: vec![
                        Cell::new(Some(1.0), 1.23456),
                        Cell::new(None, 123456.0),
                        Cell::new(Some(2.0), f64::NAN),
                    ],
                }],
            }],
            checks: vec![Check {
                name: "ordering".into(),
                passed: true,
            }],
        };
        let md = r.to_markdown();
        assert!(
            md.contains("| x | 1.235 (1) | 123456 (–) | n/a (2) |"),
            "{md}"
        );
        assert!(md.contains("- offset 0"));
        assert!(md.contains("- [x] ordering"));
        assert!(md.contains("Each cell: simulated (published"));
        let mut plain = r.clone();
        for c in &mut plain.tables[0].rows[0].cells {
            c.published = None;
        }
        let md = plain.to_markdown();
        assert!(md.contains("| x | 1.235 | 123456 | n/a |"), "{md}");
        assert!(!md.contains("Each cell"), "{md}");
        let back: Report = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn four_significant_digits() {
        assert_eq!(sig4(0.04321), "0.04321");
        assert_eq!(sig4(7.7198), "7.720");
        assert_eq!(sig4(110.58), "110.6");
        assert_eq!(sig4(f64::INFINITY), "∞");
        assert_eq!(sig4(65.0), "65");
        assert_eq!(sig4(0.0), "0");
    }
}
