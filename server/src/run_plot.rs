//! Plots of one closed-loop run, as SVG or PNG: what `GET /api/runs/{id}/plot/{kind}.svg`
//! (or `.png`) serves.
//!
//! Three kinds ([`RunPlotKind`]): the reference and the position against time, the
//! tracking error against time, and the position against the control voltage (the
//! stage's hysteresis loop). Long runs are decimated for the pixel size first (see
//! [`decimate`]), so a million samples draw as fast as a few thousand and look the same.
//!
//! ```
//! use server::run_plot::{RunPlotKind, RunTrace, run_plot_svg};
//!
//! let t: Vec<f64> = (0..1000).map(|i| i as f64 * 1e-3).collect();
//! let r: Vec<f64> = t.iter().map(|t| (6.0 * t).sin()).collect();
//! let y: Vec<f64> = t.iter().map(|t| 0.9 * (6.0 * t - 0.2).sin()).collect();
//! let u: Vec<f64> = y.iter().map(|y| 10.0 * y + 1.0).collect();
//! let trace = RunTrace { ts_s: 1e-3, t0_s: 0.0, r: &r, y: &y, u_v: &u, unit: "um", title: "run 7", model_y: None, ticks: None };
//! let kind: RunPlotKind = "hysteresis".parse()?;
//! let svg = run_plot_svg(kind, &trace, 800, 600)?;
//! assert!(svg.contains("u (V)") && svg.contains("y (um)"));
//! # Ok::<(), server::bode_plot::PlotError>(())
//! ```

pub mod decimate;
pub mod series;

use std::fmt;
use std::str::FromStr;

use plotters::chart::SeriesAnno;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::bode_plot::{PlotError, draw_err, render_png, render_svg};

/// Smallest width or height of a run plot, px.
pub const MIN_SIZE_PX: u32 = 200;
/// Largest width or height of a run plot, px.
pub const MAX_SIZE_PX: u32 = 4000;
/// At most this many points are drawn of a hysteresis loop.
pub const MAX_LOOP_POINTS: usize = 20_000;

/// Colour of the reference r.
pub const REFERENCE_COLOR: RGBColor = RGBColor(255, 127, 14);
/// Colour of the position y, in the trace and the hysteresis plots.
pub const POSITION_COLOR: RGBColor = RGBColor(31, 119, 180);
/// Colour of the tracking error e.
pub const ERROR_COLOR: RGBColor = RGBColor(214, 39, 40);

/// The samples of one run to plot: three equally long columns at a fixed sample time.
#[derive(Debug, Clone, Copy)]
pub struct RunTrace<'a> {
    /// Sample time, s (finite, > 0).
    pub ts_s: f64,
    /// Time of the first sample, s.
    pub t0_s: f64,
    /// Reference, in `unit`.
    pub r: &'a [f64],
    /// Measured position, in `unit`.
    pub y: &'a [f64],
    /// Control voltage, V.
    pub u_v: &'a [f64],
    /// Unit of `r` and `y`, e.g. `um`.
    pub unit: &'a str,
    /// Plot title (may be empty).
    pub title: &'a str,
    /// A model's output for the same input, drawn beside `y` in the hysteresis loop
    /// (measured versus model); as long as `y`.
    pub model_y: Option<&'a [f64]>,
    /// For a reduced trace (a long run read in bounded memory): the sample number of
    /// each value, counted from the first, and the number of samples of the whole run.
    /// `None`: the values are every sample.
    pub ticks: Option<(&'a [u64], u64)>,
}

/// Which plot of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RunPlotKind {
    /// Reference r and position y against time.
    Trace,
    /// Tracking error e = r − y against time, with a zero line.
    Error,
    /// Position y against control voltage u: the hysteresis loop.
    Hysteresis,
}

impl RunPlotKind {
    /// Every kind, in the order of their names in [`RunPlotKind::ALLOWED`].
    pub const ALL: [RunPlotKind; 3] = [Self::Trace, Self::Error, Self::Hysteresis];
    /// The names [`FromStr`] accepts, as an error message lists them.
    pub const ALLOWED: &'static str = "trace, error, hysteresis";

    /// The kind's name in the URL: `trace`, `error` or `hysteresis`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Trace => "trace",
            Self::Error => "error",
            Self::Hysteresis => "hysteresis",
        }
    }
}

impl fmt::Display for RunPlotKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for RunPlotKind {
    type Err = PlotError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| PlotError::UnknownKind {
                given: s.to_owned(),
                allowed: Self::ALLOWED,
            })
    }
}

/// Renders the plot `kind` of `trace` as an SVG document of `width_px` × `height_px`.
pub fn run_plot_svg(
    kind: RunPlotKind,
    trace: &RunTrace<'_>,
    width_px: u32,
    height_px: u32,
) -> Result<String, PlotError> {
    let plot = Prepared::new(kind, trace, width_px, height_px)?;
    render_svg((width_px, height_px), |root| {
        plot.draw(root, LineJoins::Backend)
    })
}

/// Renders the plot `kind` of `trace` as PNG file bytes (8-bit RGB) of `width_px` ×
/// `height_px`.
pub fn run_plot_png(
    kind: RunPlotKind,
    trace: &RunTrace<'_>,
    width_px: u32,
    height_px: u32,
) -> Result<Vec<u8>, PlotError> {
    let plot = Prepared::new(kind, trace, width_px, height_px)?;
    render_png((width_px, height_px), |root| {
        plot.draw(root, LineJoins::Segments)
    })
}

fn check_size(field: &'static str, value: u32) -> Result<(), PlotError> {
    if (MIN_SIZE_PX..=MAX_SIZE_PX).contains(&value) {
        Ok(())
    } else {
        Err(PlotError::Size {
            field,
            value,
            min: MIN_SIZE_PX,
            max: MAX_SIZE_PX,
        })
    }
}

/// Smallest and largest finite value, if any.
fn finite_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// An axis range around `lo..hi` with 5 % room either side; a flat signal gets a span
/// of its own.
fn padded((lo, hi): (f64, f64)) -> (f64, f64) {
    let scale = lo.abs().max(hi.abs());
    let span = hi - lo;
    if span > 1e-9 * scale && span > f64::MIN_POSITIVE {
        (lo - 0.05 * span, hi + 0.05 * span)
    } else {
        let half = if scale > 0.0 { 0.1 * scale } else { 1.0 };
        (lo - half, hi + half)
    }
}

/// A short decimal for a legend: four significant digits.
fn sig4(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (3 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    format!("{v:.decimals$}")
}

/// How a line wider than a pixel is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LineJoins {
    /// As one polyline, joined by the backend (SVG: the viewer's renderer).
    Backend,
    /// As separate segments with round caps. plotters' own rasterizer turns a wide
    /// polyline into one polygon whose inner corners shoot far out where the line
    /// reverses, which a min/max decimated signal does in every pixel column.
    Segments,
}

/// A polyline through `points` in `color`, `width` px wide, drawn as `joins` says.
fn draw_polyline<'c, 'b, DB: DrawingBackend + 'b>(
    chart: &'c mut ChartContext<'b, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    points: Vec<(f64, f64)>,
    color: RGBColor,
    width: u32,
    joins: LineJoins,
) -> Result<&'c mut SeriesAnno<'b, DB>, PlotError> {
    let style = color.stroke_width(width);
    if joins == LineJoins::Backend || width <= 1 {
        return chart
            .draw_series(LineSeries::new(points, style))
            .map_err(draw_err);
    }
    let radius = width / 2;
    let caps = points
        .iter()
        .map(move |&p| Circle::new(p, radius, color.filled()));
    chart.draw_series(caps).map_err(draw_err)?;
    let segments = points
        .windows(2)
        .map(move |w| PathElement::new(vec![w[0], w[1]], style));
    chart.draw_series(segments).map_err(draw_err)
}

/// An image size and what follows from it: the scale of text, line widths and
/// margins, the chart, its axes and its legend. Shared by every time and loop plot.
#[derive(Debug, Clone, Copy)]
struct Frame {
    /// Image size, px.
    size: (u32, u32),
    /// Scale of text, line widths and margins relative to a 600 px plot.
    scale: f64,
}

impl Frame {
    /// The frame of a `width_px` × `height_px` image, each within the allowed sizes.
    fn new(width_px: u32, height_px: u32) -> Result<Self, PlotError> {
        check_size("width_px", width_px)?;
        check_size("height_px", height_px)?;
        let scale = (f64::from(width_px.min(height_px)) / 600.0).clamp(0.5, 4.0);
        Ok(Self {
            size: (width_px, height_px),
            scale,
        })
    }

    /// `base` px at the plot's scale, at least 1.
    fn px(&self, base: f64) -> u32 {
        (base * self.scale).round().max(1.0) as u32
    }

    fn font(&self, base: f64) -> (&'static str, u32) {
        ("sans-serif", self.px(base))
    }

    /// The white background and the title (none if empty); the area below it.
    fn titled<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        title: &str,
    ) -> Result<DrawingArea<DB, Shift>, PlotError> {
        root.fill(&WHITE).map_err(draw_err)?;
        if title.is_empty() {
            Ok(root.clone())
        } else {
            root.margin(self.px(6.0), 0, 0, 0)
                .titled(title, self.font(20.0))
                .map_err(draw_err)
        }
    }

    fn chart<'b, DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        x: (f64, f64),
        y: (f64, f64),
    ) -> Result<ChartContext<'b, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>, PlotError> {
        ChartBuilder::on(area)
            .margin(self.px(14.0))
            .x_label_area_size(self.px(48.0))
            .y_label_area_size(self.px(76.0))
            .build_cartesian_2d(x.0..x.1, y.0..y.1)
            .map_err(draw_err)
    }

    /// The series labels, boxed, at `position`.
    fn legend<'b, DB: DrawingBackend + 'b>(
        &self,
        chart: &mut ChartContext<'b, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
        position: SeriesLabelPosition,
    ) -> Result<(), PlotError> {
        chart
            .configure_series_labels()
            .position(position)
            .label_font(self.font(13.0))
            .legend_area_size(self.px(30.0))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(draw_err)
    }

    fn mesh<DB: DrawingBackend>(
        &self,
        chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
        x_desc: &str,
        y_desc: &str,
    ) -> Result<(), PlotError> {
        // About one tick label per 90 px across and per 50 px up (at scale 1).
        let ticks =
            |px: u32, per: f64| ((f64::from(px) / (per * self.scale)) as usize).clamp(3, 12);
        chart
            .configure_mesh()
            .x_labels(ticks(self.size.0, 90.0))
            .y_labels(ticks(self.size.1, 50.0))
            .x_desc(x_desc)
            .y_desc(y_desc)
            .label_style(self.font(13.0))
            .axis_desc_style(self.font(15.0))
            .draw()
            .map_err(draw_err)
    }
}

/// Validated input and the sizes that follow from the image size.
struct Prepared<'a> {
    kind: RunPlotKind,
    trace: &'a RunTrace<'a>,
    /// Tracking error r − y, for the error plot only.
    error: Vec<f64>,
    frame: Frame,
}

impl<'a> Prepared<'a> {
    fn new(
        kind: RunPlotKind,
        trace: &'a RunTrace<'a>,
        width_px: u32,
        height_px: u32,
    ) -> Result<Self, PlotError> {
        let frame = Frame::new(width_px, height_px)?;
        if !(trace.ts_s.is_finite() && trace.ts_s > 0.0) {
            return Err(PlotError::Parameter {
                field: "ts_s",
                value: trace.ts_s,
                expected: "finite and > 0",
            });
        }
        if !trace.t0_s.is_finite() {
            return Err(PlotError::Parameter {
                field: "t0_s",
                value: trace.t0_s,
                expected: "finite",
            });
        }
        let n = trace.y.len();
        for (field, len) in [("r", trace.r.len()), ("u_v", trace.u_v.len())] {
            if len != n {
                return Err(PlotError::Length {
                    field,
                    len,
                    other: "y",
                    other_len: n,
                });
            }
        }
        let (xs, what) = match kind {
            RunPlotKind::Trace | RunPlotKind::Error => (trace.r, "r and y"),
            RunPlotKind::Hysteresis => (trace.u_v, "u_v and y"),
        };
        let finite = xs
            .iter()
            .zip(trace.y)
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .count();
        if finite < 2 {
            return Err(PlotError::TooFewSamples { what, finite });
        }
        let error = match kind {
            RunPlotKind::Error => trace.r.iter().zip(trace.y).map(|(r, y)| r - y).collect(),
            _ => Vec::new(),
        };
        Ok(Self {
            kind,
            trace,
            error,
            frame,
        })
    }

    fn px(&self, base: f64) -> u32 {
        self.frame.px(base)
    }

    /// The time of value `i`.
    fn time(&self, i: usize) -> f64 {
        let k = match self.trace.ticks {
            Some((ticks, _)) => ticks[i] as f64,
            None => i as f64,
        };
        self.trace.t0_s + k * self.trace.ts_s
    }

    /// The time span of the whole run.
    fn time_span(&self) -> (f64, f64) {
        let last = match self.trace.ticks {
            Some((_, total)) => total.saturating_sub(1) as f64,
            None => self.trace.y.len().saturating_sub(1) as f64,
        };
        (self.trace.t0_s, self.trace.t0_s + last * self.trace.ts_s)
    }

    /// Which values to draw of `values` on `columns` pixel columns.
    fn kept(&self, values: &[f64], columns: usize) -> Vec<usize> {
        match self.trace.ticks {
            Some((ticks, total)) => decimate::min_max_columns_at(ticks, total, values, columns),
            None => decimate::min_max_columns(values, columns),
        }
    }

    /// Draws the plot on any plotters backend.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        joins: LineJoins,
    ) -> Result<(), PlotError> {
        let area = self.frame.titled(root, self.trace.title)?;
        match self.kind {
            RunPlotKind::Trace | RunPlotKind::Error => self.draw_time(&area, joins),
            RunPlotKind::Hysteresis => self.draw_loop(&area, joins),
        }
    }

    /// The trace (r and y) or error (e) plot: one or two signals against time.
    fn draw_time<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        joins: LineJoins,
    ) -> Result<(), PlotError> {
        let t = self.trace;
        let unit = t.unit;
        let n = t.y.len();
        let _ = n;
        let x_range = self.time_span();
        let (series, y_range, y_desc): (Vec<(&[f64], RGBColor, String)>, _, _) = match self.kind {
            RunPlotKind::Error => {
                let e = &self.error;
                let (lo, hi) = finite_range(e.iter().copied()).unwrap_or((0.0, 0.0));
                let (sum_sq, count) = e
                    .iter()
                    .filter(|v| v.is_finite())
                    .fold((0.0, 0usize), |(s, c), v| (s + v * v, c + 1));
                let rms = (sum_sq / count.max(1) as f64).sqrt();
                let label = format!("e = r - y, RMS {} {unit}", sig4(rms));
                (
                    vec![(e.as_slice(), ERROR_COLOR, label)],
                    padded((lo.min(0.0), hi.max(0.0))),
                    format!("e = r - y ({unit})"),
                )
            }
            _ => {
                let both = t.r.iter().chain(t.y).copied();
                let range = finite_range(both).unwrap_or((0.0, 0.0));
                (
                    vec![
                        (t.r, REFERENCE_COLOR, "r (reference)".to_owned()),
                        (t.y, POSITION_COLOR, "y (position)".to_owned()),
                    ],
                    padded(range),
                    format!("r, y ({unit})"),
                )
            }
        };
        let mut chart = self.frame.chart(area, x_range, y_range)?;
        self.frame.mesh(&mut chart, "t (s)", &y_desc)?;
        if self.kind == RunPlotKind::Error {
            chart
                .draw_series(LineSeries::new(
                    [(x_range.0, 0.0), (x_range.1, 0.0)],
                    BLACK.mix(0.5).stroke_width(self.px(1.0)),
                ))
                .map_err(draw_err)?;
        }
        let columns = chart.plotting_area().dim_in_pixel().0.max(1) as usize;
        let stroke = self.px(1.5);
        let swatch = self.px(20.0) as i32;
        for (values, color, label) in series {
            let kept = self.kept(values, columns);
            let points = kept.iter().map(|&i| (self.time(i), values[i])).collect();
            draw_polyline(&mut chart, points, color, stroke, joins)?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + swatch, y)], color.stroke_width(stroke))
                });
        }
        self.frame
            .legend(&mut chart, SeriesLabelPosition::UpperRight)
    }

    /// The hysteresis plot: y against u, in time order.
    fn draw_loop<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        joins: LineJoins,
    ) -> Result<(), PlotError> {
        let t = self.trace;
        let pairs = || {
            t.u_v
                .iter()
                .zip(t.y)
                .filter(|(u, y)| u.is_finite() && y.is_finite())
        };
        let u_range = padded(finite_range(pairs().map(|(u, _)| *u)).unwrap_or((0.0, 0.0)));
        let model_values = t.model_y.into_iter().flatten().copied();
        let y_range = padded(
            finite_range(pairs().map(|(_, y)| *y).chain(model_values)).unwrap_or((0.0, 0.0)),
        );
        let mut chart = self.frame.chart(area, u_range, y_range)?;
        self.frame
            .mesh(&mut chart, "u (V)", &format!("y ({})", t.unit))?;
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let kept = decimate::path(
            t.u_v,
            t.y,
            f64::from(w) / (u_range.1 - u_range.0),
            f64::from(h) / (y_range.1 - y_range.0),
            MAX_LOOP_POINTS,
        );
        let points = kept.iter().map(|&i| (t.u_v[i], t.y[i])).collect();
        let stroke = self.px(1.5);
        let swatch = self.px(20.0) as i32;
        let Some(model) = t.model_y.filter(|m| m.len() == t.y.len()) else {
            draw_polyline(&mut chart, points, POSITION_COLOR, stroke, joins)?;
            return Ok(());
        };
        draw_polyline(&mut chart, points, POSITION_COLOR, stroke, joins)?
            .label("measured")
            .legend(move |(x, y)| {
                PathElement::new(
                    [(x, y), (x + swatch, y)],
                    POSITION_COLOR.stroke_width(stroke),
                )
            });
        let kept = decimate::path(
            t.u_v,
            model,
            f64::from(w) / (u_range.1 - u_range.0),
            f64::from(h) / (y_range.1 - y_range.0),
            MAX_LOOP_POINTS,
        );
        let points = kept.iter().map(|&i| (t.u_v[i], model[i])).collect();
        draw_polyline(&mut chart, points, REFERENCE_COLOR, stroke, joins)?
            .label("model")
            .legend(move |(x, y)| {
                PathElement::new(
                    [(x, y), (x + swatch, y)],
                    REFERENCE_COLOR.stroke_width(stroke),
                )
            });
        self.frame
            .legend(&mut chart, SeriesLabelPosition::UpperLeft)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse_and_print_their_names() {
        for k in RunPlotKind::ALL {
            assert_eq!(k.name().parse::<RunPlotKind>().unwrap(), k);
            assert_eq!(k.to_string(), k.name());
        }
        let e = "bode".parse::<RunPlotKind>().unwrap_err().to_string();
        assert!(
            e.contains("\"bode\"") && e.contains("trace, error, hysteresis"),
            "{e}"
        );
    }

    #[test]
    fn ranges_are_padded_and_never_empty() {
        assert_eq!(padded((0.0, 10.0)), (-0.5, 10.5));
        let (lo, hi) = padded((0.0, 0.0));
        assert!(lo < 0.0 && hi > 0.0);
        let (lo, hi) = padded((5.0, 5.0));
        assert!(lo < 5.0 && hi > 5.0);
        assert_eq!(
            finite_range([f64::NAN, 2.0, -1.0, f64::INFINITY]),
            Some((-1.0, 2.0))
        );
        assert_eq!(finite_range([f64::NAN]), None);
    }

    #[test]
    fn legend_numbers_have_four_significant_digits() {
        assert_eq!(sig4(0.0123456), "0.01235");
        assert_eq!(sig4(123.456), "123.5");
        assert_eq!(sig4(12345.6), "12346");
        assert_eq!(sig4(0.0), "0");
    }
}
