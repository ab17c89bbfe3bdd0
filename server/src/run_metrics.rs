//! The papers' metrics of a closed-loop run and its loop telemetry, as the run
//! report (`piezolab.run-report/1`) carries them: computed once from the recorded
//! samples, shared by `piezolab run` and the server.

use api::run::{DelayShifted, LoopTelemetry, Quantiles, Step, Tracking};
use control::reference::Reference;
use realtime::{DurationSummary, Sample};

/// 000 eqs 30-31 over the tracked samples; `None` when there are none.
pub fn tracking(s: &[&Sample]) -> Option<Tracking> {
    if s.is_empty() {
        return None;
    }
    let e: Vec<f64> = s.iter().map(|s| s.r - s.y).collect();
    let r: Vec<f64> = s.iter().map(|s| s.r).collect();
    let rmse = control::metrics::rmse(&e);
    let maxe = control::metrics::maxe(&e);
    let range = control::metrics::range(&r);
    let pct = |v: f64| {
        if range > 0.0 {
            100.0 * v / range
        } else {
            f64::NAN
        }
    };
    Some(Tracking {
        rmse,
        maxe,
        reference_range: range,
        rmse_pct: pct(rmse),
        maxe_pct: pct(maxe),
    })
}

/// 001 eqs 21-23 over two periods after the first, for a sine or triangle reference.
pub fn delay_shifted(reference: &Reference, s: &[&Sample], ts_s: f64) -> Option<DelayShifted> {
    let freq_hz = match reference {
        Reference::Sine(x) => x.freq_hz(),
        Reference::Triangle(x) => x.freq_hz(),
        _ => return None,
    };
    let period_s = 1.0 / freq_hz;
    if (s.len() as f64) * ts_s < 3.0 * period_s {
        return None;
    }
    let y: Vec<f64> = s.iter().map(|s| s.y).collect();
    let r: Vec<f64> = s.iter().map(|s| s.r).collect();
    control::metrics::delay_shifted_errors(&y, &r, ts_s, period_s, period_s)
        .ok()
        .map(|d| DelayShifted {
            k_star: d.k_star,
            j_m: d.j_m,
            j_e: d.j_e,
        })
}

/// 001's step metrics, for a step reference.
pub fn step(reference: &Reference, s: &[&Sample], ts_s: f64) -> Option<Step> {
    let Reference::Step(st) = reference else {
        return None;
    };
    let y: Vec<f64> = s.iter().map(|s| s.y).collect();
    control::metrics::step_metrics(ts_s, &y, st.time_s(), st.initial_um(), Some(st.final_um()))
        .ok()
        .map(|m| Step {
            rise_time_s: m.rise_time_s,
            settling_time_s: m.settling_time_s,
            overshoot_pct: m.overshoot_pct,
            n_v: m.n_v,
        })
}

/// Nanosecond quantiles in µs.
pub fn quantiles(d: DurationSummary) -> Quantiles {
    let us = |ns: u64| ns as f64 / 1000.0;
    Quantiles {
        p50_us: us(d.p50_ns),
        p99_us: us(d.p99_ns),
        p999_us: us(d.p999_ns),
        max_us: us(d.max_ns),
    }
}

/// The loop's counters and histograms, with the device link's.
pub fn telemetry(t: &realtime::Telemetry, link: realtime::LinkCounters) -> LoopTelemetry {
    let c = t.counters();
    LoopTelemetry {
        lateness: quantiles(t.lateness.summary()),
        compute: quantiles(t.compute.summary()),
        missed_deadlines: c.missed_deadlines,
        clamped: c.clamped,
        slew_limited: c.slew_limited,
        missing_readings: c.missing_readings,
        qp_fallbacks: c.qp_fallbacks,
        samples_dropped: c.samples_dropped,
        link_lost: link.lost,
        link_stale: link.stale,
        link_malformed: link.malformed,
        spin_us: c.spin_ns as f64 / 1000.0,
    }
}

/// The −3 dB closed-loop bandwidth from r to y (001 §4.3: H1 estimate with Hann
/// segments of up to 8192 samples, 50 % overlap), for a sweep or noise reference.
pub fn bandwidth(reference: &Reference, s: &[&Sample], ts_s: f64) -> Option<f64> {
    if !matches!(reference, Reference::Sweep(_) | Reference::Noise(_)) {
        return None;
    }
    // The first 0.1 s holds the loop's start from rest (001 lets the stage settle at
    // the offset first); a transient is not a stationary response, so it is left out.
    let skip = ((0.1 / ts_s).round() as usize).min(s.len());
    let r: Vec<f64> = s[skip..].iter().map(|s| s.r).collect();
    let y: Vec<f64> = s[skip..].iter().map(|s| s.y).collect();
    // At least four or five segments, as many samples each as that allows.
    let seg = crate::identify_dynamics::default_segment(r.len(), 8192);
    if seg < 64 {
        return None;
    }
    let frf = control::metrics::h1_estimate(&r, &y, 1.0 / ts_s, seg).ok()?;
    control::metrics::bandwidth_3db(&frf.freqs_hz, &frf.magnitude())
        .ok()
        .flatten()
}
