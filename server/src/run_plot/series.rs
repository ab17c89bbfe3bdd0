//! Any signals against time, with shaded time windows: the diagnosis plots (the
//! residual of a model before and after its findings, measured versus simulated
//! output), drawn with the run plots' frame, decimation and legend.
//!
//! ```
//! use server::run_plot::series::{Series, TimePlot, time_plot_svg};
//! use server::run_plot::{ERROR_COLOR, POSITION_COLOR};
//!
//! let a: Vec<f64> = (0..1000).map(|i| (i as f64 * 0.01).sin()).collect();
//! let b: Vec<f64> = a.iter().map(|v| 0.1 * v).collect();
//! let plot = TimePlot {
//!     ts_s: 1e-3, t0_s: 0.0, title: "residual", y_desc: "y - model (um)".into(),
//!     series: vec![Series { label: "before".into(), values: &a, color: ERROR_COLOR },
//!                  Series { label: "after".into(), values: &b, color: POSITION_COLOR }],
//!     shaded_s: &[(0.2, 0.4)], shade_label: "where the findings act", zero_line: true,
//! };
//! let svg = time_plot_svg(&plot, 800, 400)?;
//! assert!(svg.contains("before") && svg.contains("where the findings act"));
//! # Ok::<(), server::bode_plot::PlotError>(())
//! ```

use plotters::prelude::*;

use super::{Frame, LineJoins, decimate, draw_polyline, finite_range, padded};
use crate::bode_plot::{PlotError, draw_err, render_png, render_svg};

/// Colour of the shaded windows.
pub const SHADE_COLOR: RGBColor = RGBColor(255, 187, 120);

/// One signal of a [`TimePlot`].
#[derive(Debug, Clone)]
pub struct Series<'a> {
    /// Legend label.
    pub label: String,
    /// The samples, at the plot's sample time.
    pub values: &'a [f64],
    /// Line colour.
    pub color: RGBColor,
}

/// Signals against time, equally long, at one sample time.
#[derive(Debug, Clone)]
pub struct TimePlot<'a> {
    /// Sample time, s (finite, > 0).
    pub ts_s: f64,
    /// Time of the first sample, s.
    pub t0_s: f64,
    /// Plot title (may be empty).
    pub title: &'a str,
    /// The y axis' description, with its unit.
    pub y_desc: String,
    /// The signals, drawn in order.
    pub series: Vec<Series<'a>>,
    /// Time windows `(from_s, to_s)` shaded behind the signals.
    pub shaded_s: &'a [(f64, f64)],
    /// Legend label of the shading (shown when there is some).
    pub shade_label: &'a str,
    /// Draw a line at zero.
    pub zero_line: bool,
}

/// Renders `plot` as an SVG document of `width_px` × `height_px`.
pub fn time_plot_svg(
    plot: &TimePlot<'_>,
    width_px: u32,
    height_px: u32,
) -> Result<String, PlotError> {
    let frame = check(plot, width_px, height_px)?;
    render_svg((width_px, height_px), |root| {
        draw(plot, &frame, root, LineJoins::Backend)
    })
}

/// Renders `plot` as PNG file bytes (8-bit RGB) of `width_px` × `height_px`.
pub fn time_plot_png(
    plot: &TimePlot<'_>,
    width_px: u32,
    height_px: u32,
) -> Result<Vec<u8>, PlotError> {
    let frame = check(plot, width_px, height_px)?;
    render_png((width_px, height_px), |root| {
        draw(plot, &frame, root, LineJoins::Segments)
    })
}

fn check(plot: &TimePlot<'_>, width_px: u32, height_px: u32) -> Result<Frame, PlotError> {
    let frame = Frame::new(width_px, height_px)?;
    if !(plot.ts_s.is_finite() && plot.ts_s > 0.0) {
        return Err(PlotError::Parameter {
            field: "ts_s",
            value: plot.ts_s,
            expected: "finite and > 0",
        });
    }
    if !plot.t0_s.is_finite() {
        return Err(PlotError::Parameter {
            field: "t0_s",
            value: plot.t0_s,
            expected: "finite",
        });
    }
    let n = plot.series.first().map_or(0, |s| s.values.len());
    if plot.series.iter().any(|s| s.values.len() != n) {
        let odd = plot.series.iter().find(|s| s.values.len() != n);
        return Err(PlotError::Length {
            field: "series",
            len: odd.map_or(0, |s| s.values.len()),
            other: "the first series",
            other_len: n,
        });
    }
    let finite = plot
        .series
        .iter()
        .map(|s| s.values.iter().filter(|v| v.is_finite()).count())
        .max()
        .unwrap_or(0);
    if finite < 2 {
        return Err(PlotError::TooFewSamples {
            what: "values",
            finite,
        });
    }
    Ok(frame)
}

fn draw<DB: DrawingBackend>(
    plot: &TimePlot<'_>,
    frame: &Frame,
    root: &DrawingArea<DB, plotters::coord::Shift>,
    joins: LineJoins,
) -> Result<(), PlotError> {
    let area = frame.titled(root, plot.title)?;
    let n = plot.series[0].values.len();
    let time = |i: usize| plot.t0_s + i as f64 * plot.ts_s;
    let x_range = (time(0), time(n - 1));
    let values = plot.series.iter().flat_map(|s| s.values.iter().copied());
    let (lo, hi) = finite_range(values).unwrap_or((0.0, 0.0));
    let y_range = if plot.zero_line {
        padded((lo.min(0.0), hi.max(0.0)))
    } else {
        padded((lo, hi))
    };
    let mut chart = frame.chart(&area, x_range, y_range)?;
    frame.mesh(&mut chart, "t (s)", &plot.y_desc)?;
    let swatch = frame.px(20.0) as i32;
    let shaded: Vec<(f64, f64)> = plot
        .shaded_s
        .iter()
        .map(|&(a, b)| (a.max(x_range.0), b.min(x_range.1)))
        .filter(|(a, b)| a.is_finite() && b.is_finite() && b > a)
        .collect();
    if !shaded.is_empty() {
        let fill = SHADE_COLOR.mix(0.45).filled();
        chart
            .draw_series(
                shaded
                    .iter()
                    .map(|&(a, b)| Rectangle::new([(a, y_range.0), (b, y_range.1)], fill)),
            )
            .map_err(draw_err)?
            .label(plot.shade_label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + swatch, y + 5)], fill));
    }
    if plot.zero_line {
        chart
            .draw_series(LineSeries::new(
                [(x_range.0, 0.0), (x_range.1, 0.0)],
                BLACK.mix(0.5).stroke_width(frame.px(1.0)),
            ))
            .map_err(draw_err)?;
    }
    let columns = chart.plotting_area().dim_in_pixel().0.max(1) as usize;
    let stroke = frame.px(1.5);
    for s in &plot.series {
        let kept = decimate::min_max_columns(s.values, columns);
        let points = kept.iter().map(|&i| (time(i), s.values[i])).collect();
        let color = s.color;
        draw_polyline(&mut chart, points, color, stroke, joins)?
            .label(s.label.clone())
            .legend(move |(x, y)| {
                PathElement::new([(x, y), (x + swatch, y)], color.stroke_width(stroke))
            });
    }
    frame.legend(&mut chart, SeriesLabelPosition::UpperRight)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run_plot::{ERROR_COLOR, POSITION_COLOR};

    fn plot<'a>(a: &'a [f64], b: &'a [f64], shaded: &'a [(f64, f64)]) -> TimePlot<'a> {
        TimePlot {
            ts_s: 1e-3,
            t0_s: 0.0,
            title: "t",
            y_desc: "e (um)".into(),
            series: vec![
                Series {
                    label: "first signal".into(),
                    values: a,
                    color: ERROR_COLOR,
                },
                Series {
                    label: "second signal".into(),
                    values: b,
                    color: POSITION_COLOR,
                },
            ],
            shaded_s: shaded,
            shade_label: "windows",
            zero_line: true,
        }
    }

    #[test]
    fn windows_are_shaded_and_series_are_labelled() {
        let a: Vec<f64> = (0..500).map(|i| (i as f64 * 0.05).sin()).collect();
        let svg = time_plot_svg(&plot(&a, &a, &[(0.1, 0.2), (0.3, 0.35)]), 600, 400).unwrap();
        assert!(
            svg.contains("windows")
                && svg.contains("first signal")
                && svg.contains("second signal")
        );
        // Two windows plus the legend's swatch.
        let fill = format!(
            "fill=\"#{:02X}{:02X}{:02X}\"",
            SHADE_COLOR.0, SHADE_COLOR.1, SHADE_COLOR.2
        );
        assert!(svg.matches(&fill).count() >= 3, "{}", &svg[..400]);
        let png = time_plot_png(&plot(&a, &a, &[]), 600, 400).unwrap();
        assert!(png.starts_with(b"\x89PNG"));
    }

    #[test]
    fn unequal_series_are_refused() {
        let a = [1.0, 2.0, 3.0];
        let b = [1.0, 2.0];
        let e = time_plot_svg(&plot(&a, &b, &[]), 600, 400).unwrap_err();
        assert!(matches!(e, PlotError::Length { len: 2, .. }), "{e}");
    }
}
