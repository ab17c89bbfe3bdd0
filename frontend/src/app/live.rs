//! The live record of a run as its frames arrive (bucket min/max/mean of r, y, u, e
//! and the loop's status), and its drawing on canvases with pause, zoom and pan.

use api::live::{LiveFrame, LiveStatus};
use plotters::prelude::*;
use plotters_canvas::CanvasBackend;

use crate::plot::{
    Band, ERROR_COLOR, POSITION_COLOR, REFERENCE_COLOR, TimeAxes, draw_loop, draw_time,
};

/// Buckets kept (2^16 buckets of 50 samples: 164 s at 20 kHz).
const MAX_BUCKETS: usize = 1 << 16;

/// Everything received of one run.
#[derive(Debug, Default, Clone)]
pub struct LiveRecord {
    /// Bucket start times, s.
    pub t: Vec<f64>,
    /// Reference min / max.
    pub r: (Vec<f64>, Vec<f64>),
    /// Position min / max.
    pub y: (Vec<f64>, Vec<f64>),
    /// Command min / max.
    pub u: (Vec<f64>, Vec<f64>),
    /// Error min / max.
    pub e: (Vec<f64>, Vec<f64>),
    /// Position mean (for the hysteresis loop).
    pub y_mean: Vec<f64>,
    /// Command mean.
    pub u_mean: Vec<f64>,
    /// The latest status of the loop.
    pub status: Option<LiveStatus>,
    /// How the run ended, once it has.
    pub end: Option<String>,
    /// Frames lost on the way (gaps in the frame numbers).
    pub dropped_frames: u32,
    last_seq: Option<u32>,
}

impl LiveRecord {
    /// Takes in one frame.
    pub fn push(&mut self, frame: LiveFrame) {
        if let Some(prev) = self.last_seq {
            self.dropped_frames += api::live::dropped_between(prev, frame.seq());
        }
        self.last_seq = Some(frame.seq());
        match frame {
            LiveFrame::Buckets {
                sample_rate_hz,
                buckets,
                ..
            } => {
                for b in buckets {
                    self.t.push(b.k0 as f64 / sample_rate_hz);
                    for (dst, src) in [
                        (&mut self.r, b.r),
                        (&mut self.y, b.y),
                        (&mut self.u, b.u_v),
                        (&mut self.e, b.e),
                    ] {
                        dst.0.push(src.min);
                        dst.1.push(src.max);
                    }
                    self.y_mean.push(b.y.mean);
                    self.u_mean.push(b.u_v.mean);
                }
                if self.t.len() > MAX_BUCKETS {
                    let cut = self.t.len() - MAX_BUCKETS;
                    for v in [
                        &mut self.t,
                        &mut self.r.0,
                        &mut self.r.1,
                        &mut self.y.0,
                        &mut self.y.1,
                        &mut self.u.0,
                        &mut self.u.1,
                        &mut self.e.0,
                        &mut self.e.1,
                        &mut self.y_mean,
                        &mut self.u_mean,
                    ] {
                        v.drain(..cut);
                    }
                }
            }
            LiveFrame::Status { status, .. } => self.status = Some(status),
            LiveFrame::End { status, .. } => self.end = Some(status),
        }
    }

    /// The latest time received, s.
    pub fn latest_s(&self) -> Option<f64> {
        self.t.last().copied()
    }
}

/// The time window shown: following the newest `span_s` seconds, or fixed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum View {
    /// The newest `span_s` seconds, moving with the data.
    Follow {
        /// Width, s.
        span_s: f64,
    },
    /// A fixed window (paused, zoomed or panned).
    Fixed {
        /// Start, s.
        t0_s: f64,
        /// End, s.
        t1_s: f64,
    },
}

impl View {
    /// The window for a record ending at `latest_s`.
    pub fn window(&self, latest_s: f64) -> (f64, f64) {
        match *self {
            View::Follow { span_s } => ((latest_s - span_s).max(0.0), latest_s.max(span_s)),
            View::Fixed { t0_s, t1_s } => (t0_s, t1_s),
        }
    }

    /// Zoomed by `factor` (> 1 zooms out) around the fraction `at` (0..1) of the window.
    pub fn zoom(&self, latest_s: f64, factor: f64, at: f64) -> View {
        let (a, b) = self.window(latest_s);
        let pivot = a + at.clamp(0.0, 1.0) * (b - a);
        let (a, b) = (pivot - (pivot - a) * factor, pivot + (b - pivot) * factor);
        View::Fixed {
            t0_s: a.max(0.0),
            t1_s: b.max(a.max(0.0) + 1e-4),
        }
    }

    /// Moved by `fraction` of its width (positive: later).
    pub fn pan(&self, latest_s: f64, fraction: f64) -> View {
        let (a, b) = self.window(latest_s);
        let d = fraction * (b - a);
        View::Fixed {
            t0_s: a + d,
            t1_s: b + d,
        }
    }
}

/// Draws the record on the three canvases (trace, error, command) and the loop.
pub fn draw(
    rec: &LiveRecord,
    view: View,
    unit: &str,
    canvases: [Option<web_sys::HtmlCanvasElement>; 4],
) {
    let latest = rec.latest_s().unwrap_or(0.0);
    let window = Some(view.window(latest));
    let [trace, error, command, hysteresis] = canvases;
    let axes = |title: &str, y: String| TimeAxes {
        title: title.to_owned(),
        y_label: y,
        t_range_s: window,
    };
    if let Some(c) = trace.and_then(CanvasBackend::with_canvas_object) {
        let area = c.into_drawing_area();
        let _ = draw_time(
            &area,
            &axes("reference and position", format!("y ({unit})")),
            &[
                Band {
                    label: "r",
                    color: REFERENCE_COLOR,
                    t: &rec.t,
                    lo: &rec.r.0,
                    hi: &rec.r.1,
                },
                Band {
                    label: "y",
                    color: POSITION_COLOR,
                    t: &rec.t,
                    lo: &rec.y.0,
                    hi: &rec.y.1,
                },
            ],
        );
    }
    if let Some(c) = error.and_then(CanvasBackend::with_canvas_object) {
        let area = c.into_drawing_area();
        let _ = draw_time(
            &area,
            &axes("tracking error", format!("e ({unit})")),
            &[Band {
                label: "e = r - y",
                color: ERROR_COLOR,
                t: &rec.t,
                lo: &rec.e.0,
                hi: &rec.e.1,
            }],
        );
    }
    if let Some(c) = command.and_then(CanvasBackend::with_canvas_object) {
        let area = c.into_drawing_area();
        let _ = draw_time(
            &area,
            &axes("control voltage", "u (V)".to_owned()),
            &[Band {
                label: "u",
                color: RGBColor(0x94, 0x67, 0xbd),
                t: &rec.t,
                lo: &rec.u.0,
                hi: &rec.u.1,
            }],
        );
    }
    if let Some(c) = hysteresis.and_then(CanvasBackend::with_canvas_object) {
        let area = c.into_drawing_area();
        let _ = draw_loop(
            &area,
            "hysteresis loop (live)",
            unit,
            &rec.u_mean,
            &rec.y_mean,
            4000,
        );
    }
}
