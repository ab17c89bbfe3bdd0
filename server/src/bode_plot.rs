//! Bode plots as SVG or PNG (plotters): a model's frequency response, optionally beside
//! a measured one (H1 estimate with its coherence).
//!
//! Also the plumbing every plot of the server shares: [`PlotError`], the embedded font
//! that bitmap text is drawn with, and rendering one drawing function into an SVG
//! string or PNG file bytes.

use std::sync::OnceLock;

use control::linear::BodePoint;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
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
    /// A requested image size is outside the allowed range.
    #[error("{field} = {value} px is outside the allowed range {min}..={max} px")]
    Size {
        /// The parameter, e.g. `width_px`.
        field: &'static str,
        /// The value asked for.
        value: u32,
        /// Smallest allowed value.
        min: u32,
        /// Largest allowed value.
        max: u32,
    },
    /// Two data columns that must be equally long are not.
    #[error(
        "{field} has {len} samples but {other} has {other_len}: the columns must be equally long"
    )]
    Length {
        /// The column that differs, e.g. `u_v`.
        field: &'static str,
        /// Its length.
        len: usize,
        /// The column it is compared with.
        other: &'static str,
        /// That column's length.
        other_len: usize,
    },
    /// Fewer than two samples have finite values to plot.
    #[error("need at least 2 samples with finite {what}, got {finite}")]
    TooFewSamples {
        /// The values that must be finite together, e.g. `r and y`.
        what: &'static str,
        /// How many samples have them finite.
        finite: usize,
    },
    /// A numeric parameter is outside its domain.
    #[error("{field} = {value} is invalid: it must be {expected}")]
    Parameter {
        /// The parameter, e.g. `ts_s`.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// A plot kind name that is not one of the known kinds.
    #[error("unknown plot kind {given:?}: expected one of {allowed}")]
    UnknownKind {
        /// The name given.
        given: String,
        /// The names allowed, comma-separated.
        allowed: &'static str,
    },
    /// The embedded font could not be loaded.
    #[error("the embedded plot font could not be loaded")]
    Font,
    /// The PNG encoder failed.
    #[error("encoding the PNG: {0}")]
    Png(#[from] png::EncodingError),
}

/// DejaVu Sans (see `server/assets/PROVENANCE.md`): plotters' `ab_glyph` text loads no
/// system font, so bitmap text and the text metrics of SVG layout use this one.
static FONT_TTF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded font as the `sans-serif` family, once per process. Every
/// plot entry point calls this before drawing.
pub(crate) fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| register_font("sans-serif", FontStyle::Normal, FONT_TTF).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// Runs `draw` on an SVG backend of `width` × `height` px and returns the document.
pub(crate) fn render_svg(
    (width, height): (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    ensure_font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

/// Runs `draw` on an RGB bitmap of `width` × `height` px and returns it as PNG file
/// bytes.
pub(crate) fn render_png(
    (width, height): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<Vec<u8>, PlotError> {
    ensure_font()?;
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(draw_err)?;
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(&rgb)?;
    writer.finish()?;
    Ok(out)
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

/// A plotters error as [`PlotError::Draw`].
pub(crate) fn draw_err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

/// Size of a Bode plot image, px.
const BODE_SIZE_PX: (u32, u32) = (900, 700);

/// Renders magnitude (dB) above phase (deg) against a log frequency axis, 900 × 700 px,
/// as an SVG document.
pub fn bode_svg(title: &str, curves: &[Curve]) -> Result<String, PlotError> {
    bode_bands_svg(title, curves, &[])
}

/// Renders the same plot as [`bode_svg`] as PNG file bytes (RGB, 900 × 700 px).
pub fn bode_png(title: &str, curves: &[Curve]) -> Result<Vec<u8>, PlotError> {
    bode_bands_png(title, curves, &[])
}

/// A frequency band shaded behind the curves of a Bode plot, with its legend label.
#[derive(Debug, Clone)]
pub struct Band {
    /// Legend label, e.g. `unmodeled_resonance band`.
    pub label: String,
    /// `(from_hz, to_hz)`.
    pub band_hz: (f64, f64),
}

/// [`bode_svg`] with `bands` shaded in both panels.
pub fn bode_bands_svg(title: &str, curves: &[Curve], bands: &[Band]) -> Result<String, PlotError> {
    let ranges = BodeRanges::of(curves)?;
    render_svg(BODE_SIZE_PX, |root| {
        draw_bode(root, title, curves, bands, &ranges)
    })
}

/// [`bode_png`] with `bands` shaded in both panels.
pub fn bode_bands_png(title: &str, curves: &[Curve], bands: &[Band]) -> Result<Vec<u8>, PlotError> {
    let ranges = BodeRanges::of(curves)?;
    render_png(BODE_SIZE_PX, |root| {
        draw_bode(root, title, curves, bands, &ranges)
    })
}

/// The axis ranges of a Bode plot: frequency, magnitude and phase.
struct BodeRanges {
    f: (f64, f64),
    mag: (f64, f64),
    phase: (f64, f64),
}

impl BodeRanges {
    fn of(curves: &[Curve]) -> Result<Self, PlotError> {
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
        Ok(Self {
            f: (f_lo, f_hi),
            mag: pad(m_lo, m_hi, 6.0),
            phase: pad(p_lo, p_hi, 30.0),
        })
    }
}

/// Draws the Bode plot on any plotters backend.
fn draw_bode<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    curves: &[Curve],
    bands: &[Band],
    ranges: &BodeRanges,
) -> Result<(), PlotError> {
    let (f_lo, f_hi) = ranges.f;
    root.fill(&WHITE).map_err(draw_err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
    let (top, bottom) = root.split_vertically(330);
    let palette = [BLUE, RED, GREEN, MAGENTA, BLACK];
    for (area, is_mag) in [(&top, true), (&bottom, false)] {
        let ((lo, hi), desc) = if is_mag {
            (ranges.mag, "magnitude (dB)")
        } else {
            (ranges.phase, "phase (deg)")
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
        let shades = [
            crate::run_plot::series::SHADE_COLOR,
            RGBColor(174, 199, 232),
            RGBColor(152, 223, 138),
        ];
        for (i, b) in bands.iter().enumerate() {
            let (a, z) = (b.band_hz.0.max(f_lo), b.band_hz.1.min(f_hi));
            if !(a.is_finite() && z.is_finite() && z > a) {
                continue;
            }
            let fill = shades[i % shades.len()].mix(0.45).filled();
            let anno = chart
                .draw_series([Rectangle::new([(a, lo), (z, hi)], fill)])
                .map_err(draw_err)?;
            if is_mag {
                anno.label(b.label.clone())
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], fill));
            }
        }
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
    Ok(())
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
    fn bands_are_shaded_and_labelled() {
        let band = Band {
            label: "unmodeled_resonance band".into(),
            band_hz: (80.0, 120.0),
        };
        let svg = bode_bands_svg("t", &[curve("model", false)], &[band]).unwrap();
        assert!(svg.contains("unmodeled_resonance band"));
        assert!(
            svg.matches("<rect").count() >= 3,
            "two panels and the legend swatch"
        );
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

/// Magnitude (dB) and phase (deg, unwrapped: no jump of 360° between neighbours) of
/// a complex response at increasing frequencies.
pub fn unwrap_deg(h: impl Iterator<Item = (f64, nalgebra::Complex<f64>)>) -> Vec<BodePoint> {
    let mut prev: Option<f64> = None;
    h.map(|(f, g)| {
        let raw = g.arg().to_degrees();
        let phase = match prev {
            Some(p) => raw + 360.0 * ((p - raw) / 360.0).round(),
            None => raw,
        };
        prev = Some(phase);
        BodePoint {
            freq_hz: f,
            mag_db: 20.0 * g.norm().log10(),
            phase_deg: phase,
        }
    })
    .collect()
}

/// Why a model's curve could not be computed.
#[derive(Debug, Error)]
pub enum ModelCurveError {
    /// The band is not `0 < f_lo < f_hi <= Nyquist`.
    #[error(
        "the band {f_lo_hz} .. {f_hi_hz} Hz is not allowed (allowed: 0 < fmin < fmax <= {nyquist_hz} Hz)"
    )]
    Band {
        /// Low end, Hz.
        f_lo_hz: f64,
        /// High end, Hz.
        f_hi_hz: f64,
        /// The model's Nyquist frequency, Hz.
        nyquist_hz: f64,
    },
}

/// The model's linear chain on 400 log-spaced frequencies of `f_lo_hz .. f_hi_hz`,
/// the high end capped just below Nyquist, labelled "model (linear part)": the whole
/// chain from the hysteresis output to the sensor as the simulated stage realises it
/// (`control::stage::linear_chain_response`: the dynamics with every extra mode and
/// creep term, the structural modes in series, times the gain error, after the input
/// delay).
pub fn model_curve(
    model: &control::model::Model,
    f_lo_hz: f64,
    f_hi_hz: f64,
) -> Result<Curve, ModelCurveError> {
    linear_chain_curve(model, f_lo_hz, f_hi_hz, "model (linear part)")
}

/// [`model_curve`] with its own label.
pub fn linear_chain_curve(
    model: &control::model::Model,
    f_lo_hz: f64,
    f_hi_hz: f64,
    label: &str,
) -> Result<Curve, ModelCurveError> {
    let nyquist = model.sample_rate_hz() / 2.0;
    let f_hi = f_hi_hz.min(nyquist * 0.999);
    let band = ModelCurveError::Band {
        f_lo_hz,
        f_hi_hz,
        nyquist_hz: nyquist,
    };
    if !(f_lo_hz > 0.0 && f_hi > f_lo_hz) {
        return Err(band);
    }
    let freqs = control::linear::log_space(f_lo_hz, f_hi, 400).map_err(|_| band)?;
    let pts = freqs
        .iter()
        .map(|&f| (f, control::stage::linear_chain_response(model, f)));
    Ok(Curve {
        label: label.to_owned(),
        points: unwrap_deg(pts),
        measured: false,
    })
}

/// The measured points of a Bode plot: the H1 estimate's bins above 0 Hz whose
/// coherence reaches `min_coherence`.
pub fn measured_points(frf: &control::metrics::FrfEstimate, min_coherence: f64) -> Vec<BodePoint> {
    let pts = frf
        .freqs_hz
        .iter()
        .zip(&frf.h)
        .zip(&frf.coherence)
        .filter(|((f, _), c)| **f > 0.0 && **c >= min_coherence)
        .map(|((f, h), _)| (*f, *h));
    unwrap_deg(pts)
}
