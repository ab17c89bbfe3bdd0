//! Run plots (`server::run_plot`) and Bode PNGs: the images decode to the size asked
//! for, draw the data where it belongs, stay small for long runs, and bad input is an
//! error that names what is wrong.

use std::f64::consts::TAU;
use std::io::Cursor;
use std::time::Instant;

use server::bode_plot::{Curve, PlotError, bode_png};
use server::run_plot::{
    ERROR_COLOR, POSITION_COLOR, REFERENCE_COLOR, RunPlotKind, RunTrace, run_plot_png, run_plot_svg,
};

/// Three columns of a run: r = a sine of period `period_s`, y lagging it, u driving y.
struct Columns {
    r: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
}

impl Columns {
    fn sine(n: usize, ts_s: f64, period_s: f64) -> Self {
        let mut r = Vec::with_capacity(n);
        let mut y = Vec::with_capacity(n);
        let mut u = Vec::with_capacity(n);
        for i in 0..n {
            let w = TAU * i as f64 * ts_s / period_s;
            r.push(10.0 * w.sin() + 10.0);
            y.push(9.0 * (w - 0.2).sin() + 10.0);
            u.push(40.0 * w.sin() + 50.0);
        }
        Self { r, y, u }
    }

    fn trace<'a>(&'a self, ts_s: f64, title: &'a str) -> RunTrace<'a> {
        RunTrace {
            model_y: None,
            ticks: None,
            ts_s,
            t0_s: 0.0,
            r: &self.r,
            y: &self.y,
            u_v: &self.u,
            unit: "um",
            title,
        }
    }
}

/// An 8-bit RGB image.
struct Image {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl Image {
    fn decode(png_bytes: &[u8]) -> Self {
        let mut reader = png::Decoder::new(Cursor::new(png_bytes))
            .read_info()
            .expect("a PNG header");
        let mut rgb = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut rgb).expect("PNG image data");
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        rgb.truncate(info.buffer_size());
        Self {
            width: info.width as usize,
            height: info.height as usize,
            rgb,
        }
    }

    fn pixel(&self, x: usize, y: usize) -> (u8, u8, u8) {
        let k = 3 * (y * self.width + x);
        (self.rgb[k], self.rgb[k + 1], self.rgb[k + 2])
    }

    fn is(&self, x: usize, y: usize, c: plotters::style::RGBColor) -> bool {
        self.pixel(x, y) == (c.0, c.1, c.2)
    }

    fn count(&self, c: plotters::style::RGBColor) -> usize {
        self.rgb
            .chunks_exact(3)
            .filter(|p| (p[0], p[1], p[2]) == (c.0, c.1, c.2))
            .count()
    }

    /// Rows of column `x` in colour `c`.
    fn rows_in_column(&self, x: usize, c: plotters::style::RGBColor) -> Vec<usize> {
        (0..self.height).filter(|&y| self.is(x, y, c)).collect()
    }

    /// Dark (text or axis) pixels in rows `rows`.
    fn dark_in_rows(&self, rows: std::ops::Range<usize>) -> usize {
        rows.flat_map(|y| (0..self.width).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let (r, g, b) = self.pixel(x, y);
                r < 100 && g < 100 && b < 100
            })
            .count()
    }
}

fn mean(v: &[usize]) -> f64 {
    v.iter().sum::<usize>() as f64 / v.len() as f64
}

/// Every `x,y` pair in the `points` attributes of the SVG's polylines.
fn polyline_points(svg: &str) -> usize {
    svg.split("<polyline")
        .skip(1)
        .map(|el| {
            let start = el.find("points=\"").expect("a points attribute") + 8;
            let end = start + el[start..].find('"').unwrap();
            el[start..end].split_whitespace().count()
        })
        .sum()
}

#[test]
fn pngs_decode_to_the_requested_size_and_draw_their_series_and_text() {
    let cols = Columns::sine(5000, 1e-3, 1.0);
    let trace = cols.trace(1e-3, "run 12");
    for (kind, colors) in [
        (RunPlotKind::Trace, &[REFERENCE_COLOR, POSITION_COLOR][..]),
        (RunPlotKind::Error, &[ERROR_COLOR][..]),
        (RunPlotKind::Hysteresis, &[POSITION_COLOR][..]),
    ] {
        for (w, h) in [(800, 600), (200, 200), (1234, 345)] {
            let img = Image::decode(&run_plot_png(kind, &trace, w, h).unwrap());
            assert_eq!((img.width, img.height), (w as usize, h as usize), "{kind}");
            for &c in colors {
                // A curve across the plot, at least a pixel wide, more than a fraction
                // of the image's width.
                let n = img.count(c);
                assert!(n > w as usize / 3, "{kind} {w}x{h}: {n} pixels of {c:?}");
            }
            // The title and the tick labels are drawn: dark pixels in the top rows
            // (the title) and the bottom rows (tick labels and the x axis label).
            let band = (img.height / 12).max(10);
            assert!(img.dark_in_rows(0..band) > 20, "{kind} {w}x{h}: no title");
            let bottom = img.height - 3 * band..img.height;
            assert!(img.dark_in_rows(bottom) > 40, "{kind} {w}x{h}: no x labels");
        }
    }
}

#[test]
fn the_position_curve_passes_through_the_rows_of_the_sine() {
    // y = 9 sin(2π t - 0.2) + 10 over 4 periods; the legend sits at the upper right,
    // so the checks stay in the first period and a bit.
    let ts = 1e-3;
    let n = 4001;
    let cols = Columns::sine(n, ts, 1.0);
    let trace = cols.trace(ts, "");
    let img = Image::decode(&run_plot_png(RunPlotKind::Trace, &trace, 800, 600).unwrap());
    let c = POSITION_COLOR;

    // The mapping from time to column, read off the image: the curve spans the whole
    // plot width, its first sample on the left edge, its last on the right.
    let columns: Vec<usize> = (0..img.width)
        .filter(|&x| !img.rows_in_column(x, c).is_empty())
        .collect();
    let (x0, x1) = (columns[0] as f64, *columns.last().unwrap() as f64);
    let t_last = (n - 1) as f64 * ts;
    let column_of = |t: f64| (x0 + t / t_last * (x1 - x0)).round() as usize;
    let row_at = |t: f64| {
        let rows = img.rows_in_column(column_of(t), c);
        assert!(!rows.is_empty(), "no y pixel at t = {t}");
        mean(&rows)
    };
    // y has its maxima at t = 0.25 + 0.2/2π (+1), its minima half a period later.
    let lag = 0.2 / TAU;
    let top = row_at(0.25 + lag);
    let bottom = row_at(0.75 + lag);
    assert!(
        top + 300.0 < bottom,
        "max row {top} is not well above min row {bottom}"
    );
    assert!((row_at(1.25 + lag) - top).abs() <= 2.0);
    // In between, the sine's rows scaled to those two: the midline at the zero
    // crossings, 9 sin(π/4) above it an eighth of a period after the crossing, ...
    // Where the curve is steep (7 rows per column at the crossings) a column of
    // rounding moves it a lot, so: some y pixel within one column and two rows of the
    // expected place.
    let mid = (top + bottom) / 2.0;
    let half = (bottom - top) / 2.0;
    let seconds_per_column = t_last / (x1 - x0);
    for phase in [0.0, 0.125, 0.5, 0.625, 1.0, 1.4] {
        let t = phase + lag;
        let expected = mid - half * (TAU * phase).sin();
        let x = column_of(t);
        let near = (x - 1..=x + 1)
            .flat_map(|x| img.rows_in_column(x, c))
            .any(|row| (row as f64 - expected).abs() <= 2.0);
        assert!(
            near,
            "t = {t}: no y pixel near row {expected} at column {x}"
        );
        // Nor anywhere far from it in that column; a steep line, 2 px wide, covers a
        // few rows per column of slope.
        let rows_per_column = (half * TAU * (TAU * phase).cos() * seconds_per_column).abs();
        let reach = 4.0 + 2.0 * rows_per_column;
        let rows = img.rows_in_column(x, c);
        assert!(
            rows.iter()
                .all(|&row| (row as f64 - expected).abs() <= reach),
            "t = {t}: rows {rows:?}, expected {expected} ± {reach}"
        );
    }
    // The reference is drawn too, and its peak (10 + 10 = 20 against 19 of y) is higher.
    let r_rows = img.rows_in_column(column_of(0.25), REFERENCE_COLOR);
    assert!(!r_rows.is_empty() && mean(&r_rows) < top);
}

#[test]
fn svgs_have_the_title_axis_labels_and_a_polyline() {
    let cols = Columns::sine(3000, 1e-3, 1.0);
    let trace = cols.trace(1e-3, "run 3 <sine & step>");
    for (kind, labels) in [
        (
            RunPlotKind::Trace,
            &["t (s)", "r, y (um)", "r (reference)", "y (position)"][..],
        ),
        (RunPlotKind::Error, &["t (s)", "e = r - y (um)", "RMS"][..]),
        (RunPlotKind::Hysteresis, &["u (V)", "y (um)"][..]),
    ] {
        let svg = run_plot_svg(kind, &trace, 800, 600).unwrap();
        assert!(svg.starts_with("<svg"));
        assert!(svg.contains(r#"width="800" height="600""#));
        assert!(
            svg.contains("run 3 &lt;sine &amp; step&gt;"),
            "{kind}: title"
        );
        for label in labels {
            assert!(svg.contains(label), "{kind}: no {label:?}");
        }
        assert!(svg.contains("<polyline"), "{kind}");
        assert!(polyline_points(&svg) > 100, "{kind}");
    }
}

#[test]
fn a_million_samples_draw_at_most_two_points_per_column_and_series() {
    // 50 s at 20 kHz, with sensor noise and a spike.
    let ts = 1.0 / 20_000.0;
    let n = 1_000_000;
    let mut cols = Columns::sine(n, ts, 5.0);
    for (i, y) in cols.y.iter_mut().enumerate() {
        *y += 0.02 * ((i * 7919 % 101) as f64 / 101.0 - 0.5);
    }
    cols.y[612_345] += 30.0;
    let trace = cols.trace(ts, "1 M samples");
    let width = 800;
    for (kind, series, limit) in [
        (RunPlotKind::Trace, 2, 2 * width * 2),
        (RunPlotKind::Error, 1, 2 * width),
        (RunPlotKind::Hysteresis, 1, 20_000),
    ] {
        let start = Instant::now();
        let svg = run_plot_svg(kind, &trace, width as u32, 600).unwrap();
        let svg_time = start.elapsed();
        let start = Instant::now();
        let png = run_plot_png(kind, &trace, width as u32, 600).unwrap();
        let png_time = start.elapsed();
        // Legend swatches (2 points each) and the error plot's zero line on top.
        let points = polyline_points(&svg);
        eprintln!(
            "{kind}, 1 M samples: SVG {svg_time:?} ({} kB, {points} points), PNG {png_time:?} ({} kB)",
            svg.len() / 1000,
            png.len() / 1000
        );
        assert!(
            points <= limit + 2 * series + 2,
            "{kind}: {points} points for {series} series"
        );
        assert!(points > width / 2, "{kind}: {points} points");
        let img = Image::decode(&png);
        let color = if kind == RunPlotKind::Error {
            ERROR_COLOR
        } else {
            POSITION_COLOR
        };
        assert!(img.count(color) > width);
    }
}

#[test]
fn the_spike_of_a_long_run_is_drawn() {
    let ts = 1.0 / 20_000.0;
    let n = 1_000_000;
    let mut cols = Columns::sine(n, ts, 10.0);
    let spike = 612_345;
    // y within 1..19 elsewhere; the spike goes down to -39, the bottom of the y range
    // (down, so that the legend at the upper right is out of the way).
    cols.y[spike] -= 40.0;
    let trace = cols.trace(ts, "");
    let img = Image::decode(&run_plot_png(RunPlotKind::Trace, &trace, 800, 600).unwrap());
    let c = POSITION_COLOR;
    let hits: Vec<(usize, usize)> = (0..img.height)
        .flat_map(|y| (0..img.width).map(move |x| (x, y)))
        .filter(|&(x, y)| img.is(x, y, c))
        .collect();
    let bottom_row = hits.iter().map(|&(_, y)| y).max().unwrap();
    // The lowest y pixels are the spike's, in the column of t = 30.6 s of 50 s.
    let (x_lo, x_hi) = (
        hits.iter().map(|&(x, _)| x).min().unwrap() as f64,
        hits.iter().map(|&(x, _)| x).max().unwrap() as f64,
    );
    let expected_x = x_lo + spike as f64 / (n - 1) as f64 * (x_hi - x_lo);
    let spike_x: Vec<usize> = hits
        .iter()
        .filter(|&&(_, y)| y + 1 >= bottom_row)
        .map(|&(x, _)| x)
        .collect();
    assert!(
        spike_x
            .iter()
            .all(|&x| (x as f64 - expected_x).abs() <= 4.0),
        "spike at columns {spike_x:?}, expected about {expected_x}"
    );
    // And it reaches far below the troughs of the sine.
    let trough = img.rows_in_column(x_lo as usize + 20, c);
    assert!(
        trough.iter().all(|&y| y + 200 < bottom_row),
        "{trough:?} {bottom_row}"
    );
}

#[test]
fn non_finite_samples_are_skipped() {
    let mut cols = Columns::sine(2000, 1e-3, 1.0);
    for i in (0..2000).step_by(7) {
        cols.y[i] = f64::NAN;
    }
    cols.u[5] = f64::INFINITY;
    cols.r[9] = f64::NEG_INFINITY;
    let trace = cols.trace(1e-3, "gaps");
    for kind in RunPlotKind::ALL {
        let svg = run_plot_svg(kind, &trace, 600, 400).unwrap();
        assert!(!svg.contains("NaN") && !svg.contains("inf"), "{kind}");
        Image::decode(&run_plot_png(kind, &trace, 600, 400).unwrap());
    }
}

fn message(r: Result<impl std::fmt::Debug, PlotError>) -> String {
    r.expect_err("an error").to_string()
}

#[test]
fn sizes_outside_the_allowed_range_are_errors_naming_the_field() {
    let cols = Columns::sine(100, 1e-3, 1.0);
    let trace = cols.trace(1e-3, "");
    let k = RunPlotKind::Trace;
    for (w, h, field) in [
        (199, 600, "width_px"),
        (4001, 600, "width_px"),
        (0, 600, "width_px"),
        (800, 199, "height_px"),
        (800, 100_000, "height_px"),
    ] {
        for e in [
            message(run_plot_svg(k, &trace, w, h)),
            message(run_plot_png(k, &trace, w, h)),
        ] {
            assert!(
                e.contains(field) && e.contains("200..=4000"),
                "{w}x{h}: {e}"
            );
        }
    }
    for (w, h) in [(200, 200), (4000, 200), (200, 4000)] {
        assert!(run_plot_svg(k, &trace, w, h).is_ok());
    }
}

#[test]
fn bad_data_are_errors_naming_the_column() {
    let cols = Columns::sine(100, 1e-3, 1.0);
    let k = RunPlotKind::Trace;
    let mut trace = cols.trace(1e-3, "");
    trace.r = &cols.r[..99];
    let e = message(run_plot_svg(k, &trace, 800, 600));
    assert!(e.contains("r has 99 samples but y has 100"), "{e}");
    let mut trace = cols.trace(1e-3, "");
    trace.u_v = &cols.u[..10];
    let e = message(run_plot_png(RunPlotKind::Hysteresis, &trace, 800, 600));
    assert!(e.contains("u_v has 10 samples but y has 100"), "{e}");

    let mut trace = cols.trace(1e-3, "");
    trace.ts_s = 0.0;
    assert!(message(run_plot_svg(k, &trace, 800, 600)).contains("ts_s"));
    trace.ts_s = f64::NAN;
    assert!(message(run_plot_svg(k, &trace, 800, 600)).contains("ts_s"));
    let mut trace = cols.trace(1e-3, "");
    trace.t0_s = f64::INFINITY;
    assert!(message(run_plot_svg(k, &trace, 800, 600)).contains("t0_s"));

    // One finite sample is not a plot; nor is an empty run.
    let nan = vec![f64::NAN; 100];
    let mut y = nan.clone();
    y[40] = 1.0;
    let mut trace = cols.trace(1e-3, "");
    trace.y = &y;
    let e = message(run_plot_svg(k, &trace, 800, 600));
    assert!(
        e.contains("at least 2") && e.contains("r and y") && e.contains("got 1"),
        "{e}"
    );
    let mut trace = cols.trace(1e-3, "");
    trace.u_v = &nan;
    let e = message(run_plot_svg(RunPlotKind::Hysteresis, &trace, 800, 600));
    assert!(e.contains("u_v and y") && e.contains("got 0"), "{e}");
    let empty = RunTrace {
        model_y: None,
        ticks: None,
        r: &[],
        y: &[],
        u_v: &[],
        ..cols.trace(1e-3, "")
    };
    assert!(matches!(
        run_plot_png(k, &empty, 800, 600),
        Err(PlotError::TooFewSamples { finite: 0, .. })
    ));
}

#[test]
fn plot_kinds_parse_from_their_url_names() {
    assert_eq!("trace".parse::<RunPlotKind>().unwrap(), RunPlotKind::Trace);
    assert_eq!("error".parse::<RunPlotKind>().unwrap(), RunPlotKind::Error);
    assert_eq!(
        "hysteresis".parse::<RunPlotKind>().unwrap(),
        RunPlotKind::Hysteresis
    );
    let e = "Trace".parse::<RunPlotKind>().unwrap_err().to_string();
    assert!(
        e.contains("\"Trace\"") && e.contains("trace, error, hysteresis"),
        "{e}"
    );
}

#[test]
fn bode_png_decodes_and_draws_its_curves() {
    let points = (0..60)
        .map(|i| {
            let f = 10f64.powf(i as f64 / 15.0);
            control::linear::BodePoint {
                freq_hz: f,
                mag_db: -20.0 * (1.0 + (f / 300.0).powi(2)).sqrt().log10(),
                phase_deg: -(f / 300.0).atan().to_degrees(),
            }
        })
        .collect();
    let curve = Curve {
        label: "model".into(),
        points,
        measured: false,
    };
    let img = Image::decode(&bode_png("stage x", &[curve]).unwrap());
    assert_eq!((img.width, img.height), (900, 700));
    // The first curve is blue, in both panels.
    let blue = plotters::style::RGBColor(0, 0, 255);
    let (upper, lower) = (0..img.height).fold((0, 0), |(u, l), y| {
        let n = (0..img.width).filter(|&x| img.is(x, y, blue)).count();
        if y < img.height / 2 {
            (u + n, l)
        } else {
            (u, l + n)
        }
    });
    assert!(upper > 500 && lower > 500, "{upper} {lower}");
    assert!(img.dark_in_rows(0..30) > 20, "no title");
}
