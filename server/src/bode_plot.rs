//! Bode plots as SVG (plotters): a model's frequency response, optionally beside a
//! measured one (H1 estimate with its coherence).

use control::linear::BodePoint;
use plotters::prelude::*;
use thiserror::Error;

/// Why a plot could not be drawn.
#[derive(Debug, Error)]
pub enum PlotError {
    /// No curve has a finite point to draw.
    #[error("nothing to plot: no curve has a finite point with f > 0")]
    Empty,
    /// plotters refused (a drawing error, not a data error).
    #[error("drawing the plot: {0}")]
    Draw(String),
}

/// One curve of a Bode plot.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// The points, in increasing frequency.
    pub points: Vec<BodePoint>,
    /// Drawn as dots (a measurement) rather than a line (a model).
    pub measured: bool,
}

fn finite(p: &BodePoint) -> bool {
    p.freq_hz > 0.0 && p.freq_hz.is_finite() && p.mag_db.is_finite() && p.phase_deg.is_finite()
}

fn draw_err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

/// Renders magnitude (dB) above phase (deg) against a log frequency axis, 900 × 700 px.
pub fn bode_svg(title: &str, curves: &[Curve]) -> Result<String, PlotError> {
    let pts = || {
        curves
            .iter()
            .flat_map(|c| c.points.iter().filter(|p| finite(p)))
    };
    let (mut f_lo, mut f_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut m_lo, mut m_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut p_lo, mut p_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in pts() {
        f_lo = f_lo.min(p.freq_hz);
        f_hi = f_hi.max(p.freq_hz);
        m_lo = m_lo.min(p.mag_db);
        m_hi = m_hi.max(p.mag_db);
        p_lo = p_lo.min(p.phase_deg);
        p_hi = p_hi.max(p.phase_deg);
    }
    if !f_lo.is_finite() {
        return Err(PlotError::Empty);
    }
    if f_hi <= f_lo {
        f_hi = f_lo * 10.0;
    }
    let pad = |lo: f64, hi: f64, min_span: f64| {
        let span = (hi - lo).max(min_span);
        (lo - 0.05 * span, lo + 1.05 * span)
    };
    let (m_lo, m_hi) = pad(m_lo, m_hi, 6.0);
    let (p_lo, p_hi) = pad(p_lo, p_hi, 30.0);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
        let (top, bottom) = root.split_vertically(330);
        let palette = [BLUE, RED, GREEN, MAGENTA, BLACK];
        for (area, is_mag) in [(&top, true), (&bottom, false)] {
            let (lo, hi, desc) = if is_mag {
                (m_lo, m_hi, "magnitude (dB)")
            } else {
                (p_lo, p_hi, "phase (deg)")
            };
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(60)
                .build_cartesian_2d((f_lo..f_hi).log_scale(), lo..hi)
                .map_err(draw_err)?;
            chart
                .configure_mesh()
                .x_desc("frequency (Hz)")
                .y_desc(desc)
                .draw()
                .map_err(draw_err)?;
            for (i, c) in curves.iter().enumerate() {
                let color = palette[i % palette.len()];
                let data = c
                    .points
                    .iter()
                    .filter(|p| finite(p))
                    .map(|p| (p.freq_hz, if is_mag { p.mag_db } else { p.phase_deg }));
                let series = if c.measured {
                    chart
                        .draw_series(data.map(|xy| Circle::new(xy, 2, color.filled())))
                        .map_err(draw_err)?
                } else {
                    chart
                        .draw_series(LineSeries::new(data, color.stroke_width(2)))
                        .map_err(draw_err)?
                };
                if is_mag {
                    series
                        .label(c.label.clone())
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
                }
            }
            if is_mag {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(draw_err)?;
            }
        }
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(label: &str, measured: bool) -> Curve {
        Curve {
            label: label.into(),
            points: (0..50)
                .map(|i| {
                    let f = 10f64.powf(i as f64 / 10.0);
                    BodePoint {
                        freq_hz: f,
                        mag_db: -20.0 * (1.0 + (f / 100.0).powi(2)).sqrt().log10(),
                        phase_deg: -(f / 100.0).atan().to_degrees(),
                    }
                })
                .collect(),
            measured,
        }
    }

    #[test]
    fn draws_a_line_per_model_and_dots_per_measurement() {
        let svg = bode_svg("test", &[curve("model", false), curve("measured", true)]).unwrap();
        assert!(svg.starts_with("<svg"));
        // One polyline per panel for the model, one circle per point and panel for the measurement.
        assert!(svg.matches("<polyline").count() >= 2, "{}", &svg[..200]);
        assert!(svg.matches("<circle").count() >= 100);
        assert!(svg.contains("model") && svg.contains("measured"));
        assert!(svg.contains("magnitude (dB)") && svg.contains("phase (deg)"));
    }

    #[test]
    fn nothing_finite_is_an_error() {
        let mut c = curve("x", false);
        for p in &mut c.points {
            p.mag_db = f64::NAN;
        }
        assert!(matches!(bode_svg("t", &[c]), Err(PlotError::Empty)));
    }
}
