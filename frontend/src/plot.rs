//! The dashboard's plots as plain functions over any plotters backend: the canvas in
//! the browser, SVG in the native tests. Long records are reduced to min/max per pixel
//! column before drawing, so a million samples cost as much as the plot is wide.

use plotters::coord::Shift;
use plotters::prelude::*;

/// The reference's colour.
pub const REFERENCE_COLOR: RGBColor = RGBColor(0x1f, 0x77, 0xb4);
/// The position's colour.
pub const POSITION_COLOR: RGBColor = RGBColor(0xd6, 0x27, 0x28);
/// The error's and the command's colour.
pub const ERROR_COLOR: RGBColor = RGBColor(0x2c, 0xa0, 0x2c);

/// One curve given as a band: at time `t[i]` the signal lies in `lo[i] ..= hi[i]`
/// (a live bucket's min and max; `lo == hi` for plain samples).
#[derive(Debug, Clone, Copy)]
pub struct Band<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Colour.
    pub color: RGBColor,
    /// Times, s, increasing.
    pub t: &'a [f64],
    /// Lower ends.
    pub lo: &'a [f64],
    /// Upper ends.
    pub hi: &'a [f64],
}

/// What a time plot shows.
#[derive(Debug, Clone)]
pub struct TimeAxes {
    /// Title above the plot.
    pub title: String,
    /// Y-axis label with its unit, e.g. `e (µm)`.
    pub y_label: String,
    /// The time window shown, s; `None`: all of the data.
    pub t_range_s: Option<(f64, f64)>,
}

/// A point of the reduced curve: at column time `t`, the span `lo ..= hi`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Column {
    /// Time of the column's first sample, s.
    pub t: f64,
    /// Lowest value in the column.
    pub lo: f64,
    /// Highest value in the column.
    pub hi: f64,
}

/// Reduces a band to at most one [`Column`] per pixel of `columns` across
/// `t_lo ..= t_hi`: the min of `lo` and the max of `hi` of the points falling in each;
/// columns without a finite point are left out. Work is proportional to the points
/// inside the window (found by binary search).
pub fn reduce(band: &Band<'_>, t_lo: f64, t_hi: f64, columns: usize) -> Vec<Column> {
    let n = band.t.len().min(band.lo.len()).min(band.hi.len());
    if n == 0 || columns == 0 || t_hi.partial_cmp(&t_lo) != Some(std::cmp::Ordering::Greater) {
        return Vec::new();
    }
    let start = band.t[..n].partition_point(|&t| t < t_lo);
    let end = band.t[..n].partition_point(|&t| t <= t_hi);
    let scale = columns as f64 / (t_hi - t_lo);
    let mut out: Vec<Column> = Vec::with_capacity(columns.min(end - start));
    let mut current: Option<(usize, Column)> = None;
    for i in start..end {
        let (lo, hi) = (band.lo[i], band.hi[i]);
        if !(lo.is_finite() && hi.is_finite()) {
            continue;
        }
        let col = (((band.t[i] - t_lo) * scale) as usize).min(columns - 1);
        match &mut current {
            Some((c, acc)) if *c == col => {
                acc.lo = acc.lo.min(lo);
                acc.hi = acc.hi.max(hi);
            }
            _ => {
                if let Some((_, acc)) = current.take() {
                    out.push(acc);
                }
                current = Some((
                    col,
                    Column {
                        t: band.t[i],
                        lo,
                        hi,
                    },
                ));
            }
        }
    }
    if let Some((_, acc)) = current {
        out.push(acc);
    }
    out
}

/// The time window of the bands (or the given one) and the value range of what falls
/// inside it, with 5 % headroom; `None` when nothing finite is inside.
fn ranges(bands: &[Band<'_>], t_range_s: Option<(f64, f64)>) -> Option<((f64, f64), (f64, f64))> {
    let (t_lo, t_hi) = match t_range_s {
        Some(r) => r,
        None => {
            let lo = bands
                .iter()
                .filter_map(|b| b.t.first())
                .copied()
                .fold(f64::INFINITY, f64::min);
            let hi = bands
                .iter()
                .filter_map(|b| b.t.last())
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            (lo, hi)
        }
    };
    if !(t_lo.is_finite() && t_hi.is_finite()) {
        return None;
    }
    let t_hi = if t_hi > t_lo { t_hi } else { t_lo + 1e-3 };
    let (mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for b in bands {
        for c in reduce(b, t_lo, t_hi, 1 << 12) {
            y_lo = y_lo.min(c.lo);
            y_hi = y_hi.max(c.hi);
        }
    }
    if !(y_lo.is_finite() && y_hi.is_finite()) {
        return None;
    }
    let pad = if y_hi > y_lo {
        0.05 * (y_hi - y_lo)
    } else {
        1e-3_f64.max(y_lo.abs() * 0.05)
    };
    Some(((t_lo, t_hi), (y_lo - pad, y_hi + pad)))
}

/// Draws bands against time: axes with units, a legend, one polyline per band that
/// visits each pixel column's min and max in turn (so spikes stay visible). With no
/// finite data it draws the frame and says so.
pub fn draw_time<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    axes: &TimeAxes,
    bands: &[Band<'_>],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    area.fill(&WHITE)?;
    let (w, _) = area.dim_in_pixel();
    let Some(((t_lo, t_hi), (y_lo, y_hi))) = ranges(bands, axes.t_range_s) else {
        area.draw(&Text::new(
            format!("{}: no data yet", axes.title),
            (10, 10),
            ("sans-serif", 16).into_font(),
        ))?;
        return Ok(());
    };
    let mut chart = ChartBuilder::on(area)
        .caption(&axes.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(t_lo..t_hi, y_lo..y_hi)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(axes.y_label.as_str())
        .x_labels(8)
        .y_labels(6)
        .draw()?;
    let plot_px = (w as usize).saturating_sub(70).max(1);
    for b in bands {
        let cols = reduce(b, t_lo, t_hi, plot_px);
        let mut pts = Vec::with_capacity(2 * cols.len());
        for c in &cols {
            pts.push((c.t, c.lo));
            if c.hi != c.lo {
                pts.push((c.t, c.hi));
            }
        }
        let color = b.color;
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(1)))?
            .label(b.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

/// Draws the hysteresis loop: y against u, at most `max_points` points (an even
/// stride over the record, so the loop keeps its time order).
pub fn draw_loop<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    unit: &str,
    u_v: &[f64],
    y: &[f64],
    max_points: usize,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    area.fill(&WHITE)?;
    let n = u_v.len().min(y.len());
    let stride = n.div_ceil(max_points.max(1)).max(1);
    let pts: Vec<(f64, f64)> = (0..n)
        .step_by(stride)
        .map(|i| (u_v[i], y[i]))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    let fold = |f: fn(&(f64, f64)) -> f64| {
        pts.iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            })
    };
    let (u_lo, u_hi) = fold(|p| p.0);
    let (y_lo, y_hi) = fold(|p| p.1);
    if pts.len() < 2 {
        area.draw(&Text::new(
            format!("{title}: no data yet"),
            (10, 10),
            ("sans-serif", 16).into_font(),
        ))?;
        return Ok(());
    }
    let widen = |lo: f64, hi: f64| {
        let pad = if hi > lo { 0.05 * (hi - lo) } else { 1e-3 };
        (lo - pad)..(hi + pad)
    };
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(widen(u_lo, u_hi), widen(y_lo, y_hi))?;
    chart
        .configure_mesh()
        .x_desc("u (V)")
        .y_desc(format!("y ({unit})"))
        .draw()?;
    chart.draw_series(LineSeries::new(pts, POSITION_COLOR.stroke_width(1)))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn svg(w: u32, h: u32, f: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>)) -> String {
        static FONT: std::sync::Once = std::sync::Once::new();
        FONT.call_once(|| {
            let bytes: &'static [u8] = include_bytes!("../../server/assets/DejaVuSans.ttf");
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| "the font")
                .unwrap();
        });
        let mut out = String::new();
        {
            let area = SVGBackend::with_string(&mut out, (w, h)).into_drawing_area();
            f(&area);
            area.present().unwrap();
        }
        out
    }

    #[test]
    fn reduce_keeps_each_columns_extremes_like_a_brute_force_scan() {
        let n = 10_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-4).collect();
        let mut y: Vec<f64> = t.iter().map(|t| (7.0 * t).sin()).collect();
        y[4321] = 50.0; // a spike
        y[17] = f64::NAN;
        let band = Band {
            label: "y",
            color: POSITION_COLOR,
            t: &t,
            lo: &y,
            hi: &y,
        };
        let cols = reduce(&band, 0.0, 1.0, 100);
        assert_eq!(cols.len(), 100);
        for (c, col) in cols.iter().enumerate() {
            let inside: Vec<f64> = (0..n)
                .filter(|&i| ((t[i] * 100.0) as usize).min(99) == c && y[i].is_finite())
                .map(|i| y[i])
                .collect();
            let lo = inside.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = inside.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert_eq!((col.lo, col.hi), (lo, hi), "column {c}");
        }
        assert!(cols.iter().any(|c| c.hi == 50.0), "the spike survives");
        // A window: only its points count.
        let part = reduce(&band, 0.25, 0.5, 10);
        assert_eq!(part.len(), 10);
        assert!(part[0].t >= 0.25 && part[9].t <= 0.5);
    }

    #[test]
    fn a_time_plot_has_its_title_axes_units_legend_and_one_path_per_band() {
        let t: Vec<f64> = (0..1_000_000).map(|i| i as f64 / 20_000.0).collect();
        let r: Vec<f64> = t.iter().map(|t| (6.0 * t).sin()).collect();
        let y: Vec<f64> = r.iter().map(|r| 0.98 * r).collect();
        let axes = TimeAxes {
            title: "tracking".into(),
            y_label: "y (µm)".into(),
            t_range_s: None,
        };
        let out = svg(800, 400, |a| {
            draw_time(
                a,
                &axes,
                &[
                    Band {
                        label: "reference",
                        color: REFERENCE_COLOR,
                        t: &t,
                        lo: &r,
                        hi: &r,
                    },
                    Band {
                        label: "position",
                        color: POSITION_COLOR,
                        t: &t,
                        lo: &y,
                        hi: &y,
                    },
                ],
            )
            .unwrap()
        });
        for text in ["tracking", "t (s)", "y (µm)", "reference", "position"] {
            assert!(out.contains(text), "{text} missing");
        }
        let lines = out.matches("<polyline").count();
        assert!(lines >= 2, "{lines} polylines");
        // A million samples become at most two points per pixel column per band.
        let points: usize = out
            .split("points=\"")
            .skip(1)
            .map(|s| s.split('"').next().unwrap().split_whitespace().count())
            .max()
            .unwrap();
        assert!(points <= 2 * 800, "{points} points in one polyline");
    }

    #[test]
    fn empty_data_is_said_not_drawn_as_a_blank_chart() {
        let axes = TimeAxes {
            title: "error".into(),
            y_label: "e (µm)".into(),
            t_range_s: None,
        };
        let out = svg(300, 200, |a| draw_time(a, &axes, &[]).unwrap());
        assert!(out.contains("error: no data yet"));
        let out = svg(300, 200, |a| {
            draw_loop(a, "loop", "um", &[], &[], 100).unwrap()
        });
        assert!(out.contains("loop: no data yet"));
    }

    #[test]
    fn the_hysteresis_loop_is_labelled_in_volts_and_the_output_unit() {
        let u: Vec<f64> = (0..50_000)
            .map(|i| 5.0 + 5.0 * (i as f64 * 1e-3).sin())
            .collect();
        let y: Vec<f64> = u.iter().map(|u| 0.8 * u).collect();
        let out = svg(500, 400, |a| {
            draw_loop(a, "hysteresis", "um", &u, &y, 2000).unwrap()
        });
        assert!(out.contains("u (V)") && out.contains("y (um)") && out.contains("hysteresis"));
        assert!(out.contains("<polyline"));
    }
}
