//! Tests: tracking errors, delay-shifted J_m/J_e, step metrics against the
//! closed-form second-order response, H1 against a discrete filter's exact
//! frequency response, and −3 dB bandwidths against closed forms.

use control::metrics::{
    BandwidthError, DelayError, FrfError, StepError, TrackingError, bandwidth_3db,
    bandwidth_3db_model, delay_shifted_errors, h1_estimate, h1_estimate_inputs, maxe, range, rmse,
    step_metrics, tracking_summary,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rustfft::num_complex::Complex64;
use std::f64::consts::PI;

#[test]
fn rmse_and_maxe_of_a_sine() {
    // 40 samples per period over 5 periods: RMS = A/√2 exactly, the peak is sampled.
    let e: Vec<f64> = (0..200)
        .map(|k| 3.0 * (2.0 * PI * k as f64 / 40.0).sin())
        .collect();
    assert!((rmse(&e) - 3.0 / 2f64.sqrt()).abs() < 1e-12);
    assert!((maxe(&e) - 3.0).abs() < 1e-12);
    assert!(rmse(&[]).is_nan() && maxe(&[]).is_nan());
    assert!(maxe(&[1.0, f64::NAN, 2.0]).is_nan());
    assert_eq!(maxe(&[-4.0, 2.0]), 4.0);
}

#[test]
fn tracking_summary_percentages() {
    let r: Vec<f64> = (0..100)
        .map(|k| 25.0 + 25.0 * (k as f64 * 0.1).sin())
        .collect();
    let y: Vec<f64> = r
        .iter()
        .enumerate()
        .map(|(k, v)| v + if k % 2 == 0 { 0.5 } else { -0.5 })
        .collect();
    let s = tracking_summary(&r, &y, 50.0).unwrap();
    assert!((s.rmse_um - 0.5).abs() < 1e-12);
    assert!((s.maxe_um - 0.5).abs() < 1e-12);
    assert!((s.rmse_pct_of_stroke - 1.0).abs() < 1e-10);
    assert!((s.maxe_pct_of_stroke - 1.0).abs() < 1e-10);
    assert!(
        (range(&r)
            - (r.iter().cloned().fold(f64::MIN, f64::max)
                - r.iter().cloned().fold(f64::MAX, f64::min)))
        .abs()
            < 1e-15
    );
    assert_eq!(
        tracking_summary(&r, &y[1..], 50.0).unwrap_err(),
        TrackingError::LengthMismatch {
            got: 99,
            expected: 100
        }
    );
    assert_eq!(
        tracking_summary(&r, &y, 0.0).unwrap_err(),
        TrackingError::Stroke(0.0)
    );
    assert_eq!(
        tracking_summary(&[], &[], 1.0).unwrap_err(),
        TrackingError::Empty
    );
}

fn sine(amp: f64, freq_hz: f64, ts_s: f64, n: usize, delay_samples: f64) -> Vec<f64> {
    (0..n)
        .map(|k| amp * (2.0 * PI * freq_hz * (k as f64 - delay_samples) * ts_s).sin())
        .collect()
}

#[test]
fn delay_shift_of_a_pure_delay_is_exact() {
    // 001's setting: Ts = 50 µs, a 50 Hz sine (400 samples per period), delayed by 37 samples.
    let ts = 50e-6;
    let n = 4000;
    let yd = sine(7.5, 50.0, ts, n, 0.0);
    let y = sine(7.5, 50.0, ts, n, 37.0);
    let d = delay_shifted_errors(&y, &yd, ts, 0.02, 0.04).unwrap();
    assert_eq!(d.k_star, 37);
    assert!((d.delay_s - 37.0 * ts).abs() < 1e-15);
    assert!(d.j_m < 1e-12 && d.j_e < 1e-12, "{d:?}");
}

/// `y = g·sin(ω(t − d))` against `y_d = sin(ωt)`: the error of a shift τ has amplitude
/// `√(g² + 1 − 2g cos ω(d − τ))`, smallest at τ = d where it is `|1 − g|`; so
/// `J_m = |1 − g|` (up to sampling the peak, at most a factor cos(ωTs/2)) and
/// `J_e = |1 − g|/√2` exactly over two whole periods.
#[test]
fn delay_shift_of_an_attenuated_delayed_sine() {
    let ts = 50e-6;
    let f = 100.0;
    let g = 0.8;
    let yd = sine(1.0, f, ts, 3000, 0.0);
    for (delay, k_expected) in [(12.0, 12), (12.4, 12), (12.6, 13)] {
        let y: Vec<f64> = sine(1.0, f, ts, 3000, delay)
            .iter()
            .map(|v| g * v)
            .collect();
        let d = delay_shifted_errors(&y, &yd, ts, 1.0 / f, 0.02).unwrap();
        assert_eq!(d.k_star, k_expected, "delay {delay}");
        if delay == 12.0 {
            let amp = 1.0 - g;
            let w_ts = 2.0 * PI * f * ts;
            assert!(d.j_m <= amp + 1e-12 && d.j_m >= amp * (w_ts / 2.0).cos() - 1e-12);
            assert!((d.j_e - amp / 2f64.sqrt()).abs() < 1e-12, "{}", d.j_e);
        }
    }
}

#[test]
fn delay_shift_validation() {
    let y = vec![0.0; 100];
    assert!(matches!(
        delay_shifted_errors(&y, &y, 0.01, 0.1, 0.05),
        Err(DelayError::SteadyStateTime { .. })
    ));
    assert_eq!(
        delay_shifted_errors(&y, &y, 0.01, 0.3, 0.5),
        Err(DelayError::TooShort {
            got: 100,
            needed: 110
        })
    );
    assert!(matches!(
        delay_shifted_errors(&y, &y, 0.01, 0.001, 0.5),
        Err(DelayError::Period { .. })
    ));
    assert!(matches!(
        delay_shifted_errors(&y, &y[1..], 0.01, 0.1, 0.1),
        Err(DelayError::LengthMismatch { .. })
    ));
    let mut bad = y.clone();
    bad[50] = f64::NAN;
    assert_eq!(
        delay_shifted_errors(&bad, &y, 0.01, 0.1, 0.1),
        Err(DelayError::NotFinite {
            field: "y",
            index: 50
        })
    );
}

/// The unit step response of `ωn² / (s² + 2ζωn s + ωn²)`.
fn second_order(zeta: f64, wn: f64, t: f64) -> f64 {
    if t <= 0.0 {
        return 0.0;
    }
    if zeta < 1.0 {
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        1.0 - (-zeta * wn * t).exp() / (1.0 - zeta * zeta).sqrt() * (wd * t + zeta.acos()).sin()
    } else {
        let r = (zeta * zeta - 1.0).sqrt();
        let (s1, s2) = (-wn * (zeta - r), -wn * (zeta + r));
        1.0 - (s2 * (s1 * t).exp() - s1 * (s2 * t).exp()) / (s2 - s1)
    }
}

/// Bisection for `f(t) = 0` on `[a, b]` with a sign change.
fn bisect(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let fa = f(a);
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if (f(m) > 0.0) == (fa > 0.0) {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// Overshoot `exp(−ζπ/√(1−ζ²))`, peak time `π/ω_d`, rise and settling times from the
/// closed form by bisection, and `N_v` from the extrema `|y − 1| = M^k` at `t = kπ/ω_d`,
/// which alternate sides: the band is crossed once per extremum with `M^k > 2 %`.
#[test]
fn step_metrics_of_second_order_responses() {
    let wn = 2.0 * PI * 100.0;
    let ts = 1e-5;
    let t0 = 0.002;
    let (initial, fin) = (2.0, -3.0);
    for zeta in [0.2, 0.6, 1.5] {
        let s = |t: f64| second_order(zeta, wn, t);
        let n = 20_000;
        let y: Vec<f64> = (0..n)
            .map(|k| initial + (fin - initial) * s(k as f64 * ts - t0))
            .collect();
        let m = step_metrics(ts, &y, t0, initial, Some(fin)).unwrap();

        let t10 = bisect(|t| s(t) - 0.1, 0.0, 0.2 * 2.0 * PI / wn * 10.0);
        let t90 = bisect(
            |t| s(t) - 0.9,
            t10,
            if zeta < 1.0 {
                PI / (wn * (1.0 - zeta * zeta).sqrt())
            } else {
                0.1
            },
        );
        let tr = m.rise_time_s.unwrap();
        assert!(
            (tr - (t90 - t10)).abs() < 1e-7,
            "zeta {zeta}: t_r {tr} vs {}",
            t90 - t10
        );

        if zeta < 1.0 {
            let q = (1.0 - zeta * zeta).sqrt();
            let wd = wn * q;
            let mp = (-zeta * PI / q).exp();
            assert!(
                (m.overshoot_pct - 100.0 * mp).abs() < 1e-4,
                "zeta {zeta}: {} vs {}",
                m.overshoot_pct,
                100.0 * mp
            );
            assert!((m.peak_time_s.unwrap() - PI / wd).abs() < ts / 20.0);
            // Last extremum outside the band, then the band edge on its way to the next zero.
            let k_last = (1..).take_while(|&k| mp.powi(k) > 0.02).last().unwrap();
            let tk = k_last as f64 * PI / wd;
            let zero = ((k_last + 1) as f64 * PI - zeta.acos()) / wd;
            let ts_exact = bisect(|t| (s(t) - 1.0).abs() - 0.02, tk, zero);
            let ts_meas = m.settling_time_s.unwrap();
            assert!(
                (ts_meas - ts_exact).abs() < ts / 20.0,
                "zeta {zeta}: t_s {ts_meas} vs {ts_exact}"
            );
            assert_eq!(m.n_v, k_last as f64 / 2.0, "zeta {zeta}");
            assert_eq!(m.n_v, if zeta == 0.2 { 3.0 } else { 0.5 });
        } else {
            assert_eq!(m.overshoot_pct, 0.0);
            assert_eq!(m.peak_time_s, None);
            assert_eq!(m.n_v, 0.0);
            let ts_exact = bisect(|t| s(t) - 0.98, 0.0, 0.19);
            assert!((m.settling_time_s.unwrap() - ts_exact).abs() < ts / 20.0);
        }
        // The final value from the record's tail agrees once the response has settled.
        let auto = step_metrics(ts, &y, t0, initial, None).unwrap();
        assert!((auto.final_value - fin).abs() < 1e-8);
        assert!((auto.overshoot_pct - m.overshoot_pct).abs() < 1e-5);
    }
}

#[test]
fn step_metrics_unsettled_and_errors() {
    // A sustained oscillation never settles.
    let y: Vec<f64> = (0..1000)
        .map(|k| 1.0 + 0.5 * (k as f64 * 0.1).sin())
        .collect();
    let m = step_metrics(1e-3, &y, 0.0, 0.0, Some(1.0)).unwrap();
    assert_eq!(m.settling_time_s, None);
    assert_eq!(
        step_metrics(1e-3, &y, 0.0, 1.0, Some(1.0)).unwrap_err(),
        StepError::ZeroStep(1.0)
    );
    assert!(matches!(
        step_metrics(1e-3, &y, 5.0, 0.0, None),
        Err(StepError::StepTime { .. })
    ));
    assert!(matches!(
        step_metrics(0.0, &y, 0.0, 0.0, None),
        Err(StepError::SampleTime(_))
    ));
    let mut bad = y.clone();
    bad[3] = f64::INFINITY;
    assert_eq!(
        step_metrics(1e-3, &bad, 0.0, 0.0, None).unwrap_err(),
        StepError::NotFinite {
            field: "y",
            index: 3
        }
    );
}

/// `y(k) = b0 u(k) + b1 u(k−1) − a1 y(k−1) − a2 y(k−2)`: poles at 0.95·e^{±0.3j}.
struct Resonator {
    b: [f64; 2],
    a: [f64; 2],
}

impl Resonator {
    fn new() -> Self {
        Self {
            b: [0.1, 0.05],
            a: [-2.0 * 0.95 * 0.3f64.cos(), 0.95 * 0.95],
        }
    }
    fn simulate(&self, u: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; u.len()];
        for k in 0..u.len() {
            let u1 = if k >= 1 { u[k - 1] } else { 0.0 };
            let y1 = if k >= 1 { y[k - 1] } else { 0.0 };
            let y2 = if k >= 2 { y[k - 2] } else { 0.0 };
            y[k] = self.b[0] * u[k] + self.b[1] * u1 - self.a[0] * y1 - self.a[1] * y2;
        }
        y
    }
    fn frf(&self, f_hz: f64, fs_hz: f64) -> Complex64 {
        let z1 = Complex64::from_polar(1.0, -2.0 * PI * f_hz / fs_hz);
        (self.b[0] + self.b[1] * z1) / (1.0 + self.a[0] * z1 + self.a[1] * z1 * z1)
    }
}

fn white(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
}

/// Noise-free data: the only errors come from each segment's edges (the output
/// near a segment start depends on inputs before it), largest near the resonance
/// (47.7 Hz; time constant 1/(1 − 0.95) = 20 samples against 2048-sample
/// segments). Observed with this seed: worst relative error 0.28 % (at 44.9 Hz),
/// minimum coherence 0.9986; the bounds are 1 % and 0.99.
#[test]
fn h1_matches_a_known_filter() {
    let fs = 1000.0;
    let r = Resonator::new();
    let u = white(1 << 18, 3);
    let y = r.simulate(&u);
    let est = h1_estimate(&u, &y, fs, 2048).unwrap();
    assert_eq!(est.segments, 255);
    assert_eq!(est.freqs_hz.len(), 1024);
    assert!((est.freqs_hz[0] - fs / 2048.0).abs() < 1e-12);
    assert!((est.freqs_hz[1023] - fs / 2.0).abs() < 1e-9);
    let mut worst = 0.0f64;
    for (k, &f) in est.freqs_hz.iter().enumerate() {
        let truth = r.frf(f, fs);
        worst = worst.max((est.h[k] - truth).norm() / truth.norm());
        assert!(
            est.coherence[k] > 0.99,
            "coherence {} at {f} Hz",
            est.coherence[k]
        );
    }
    assert!(worst < 0.01, "worst relative error {worst}");
    // White output noise of σ_n = 0.05 against a unit white input: the coherence
    // becomes |H|² / (|H|² + σ_n²) bin by bin, while H1 stays unbiased where the
    // output is well above the noise (|H| > 4 σ_n, i.e. near the resonance).
    let noise = white(1 << 18, 4);
    let y_noisy: Vec<f64> = y.iter().zip(&noise).map(|(a, b)| a + 0.05 * b).collect();
    let est_n = h1_estimate(&u, &y_noisy, fs, 2048).unwrap();
    // Per bin both estimates scatter (255 half-overlapped averages); their means
    // over the bins do not. Observed: mean coherence deviation 0.014, mean relative
    // error 0.02 %, worst bin 2.6 % (bounds 0.03, 0.5 %, 5 %).
    let mut coh_dev = 0.0;
    let mut ratio_sum = Complex64::new(0.0, 0.0);
    let mut ratio_worst = 0.0f64;
    let mut used = 0;
    for (k, &f) in est_n.freqs_hz.iter().enumerate() {
        let truth = r.frf(f, fs);
        let h2 = truth.norm_sqr();
        coh_dev += (est_n.coherence[k] - h2 / (h2 + 0.0025)).abs() / 1024.0;
        if h2 > 16.0 * 0.0025 {
            let rel = est_n.h[k] / truth - 1.0;
            ratio_sum += rel;
            ratio_worst = ratio_worst.max(rel.norm());
            used += 1;
        }
    }
    let bias = (ratio_sum / used as f64).norm();
    assert!(coh_dev < 0.03, "mean coherence deviation {coh_dev}");
    assert!(bias < 0.005, "mean relative error {bias}");
    assert!(ratio_worst < 0.05, "worst relative error {ratio_worst}");
}

/// Three paths driven at once, the inputs correlated (the second input holds a third
/// of the first): a resonator, the same resonator with its poles moved
/// (0.9·e^{±0.8j}), and a one-sample delay of gain −0.5. The multiple-input H1 tells
/// them apart where the single-input one cannot (for path 1 it reads the sum of
/// path 1 and a third of path 2). Noise-free: the errors are the segments' edges, as
/// in `h1_matches_a_known_filter`; near the first resonance (47.7 Hz) its edge
/// transients are noise to the two smaller paths. Observed: mean relative error over
/// paths and bins 0.22 %, worst 8.6 % (path 2 at 43.5 Hz); multiple coherence above
/// 0.99 everywhere. Bounds: 1 %, 15 %, 0.99.
#[test]
fn multiple_input_h1_separates_paths_driven_at_once() {
    let fs = 1000.0;
    let (p1, mut p2) = (Resonator::new(), Resonator::new());
    p2.a = [-2.0 * 0.9 * 0.8f64.cos(), 0.81];
    let n = 1 << 17;
    let u1 = white(n, 11);
    let u2: Vec<f64> = white(n, 12)
        .iter()
        .zip(&u1)
        .map(|(a, b)| a + b / 3.0)
        .collect();
    let u3 = white(n, 13);
    let (y1, y2) = (p1.simulate(&u1), p2.simulate(&u2));
    let y: Vec<f64> = (0..n)
        .map(|k| y1[k] + y2[k] - 0.5 * if k > 0 { u3[k - 1] } else { 0.0 })
        .collect();
    let est = h1_estimate_inputs(&[&u1, &u2, &u3], &y, fs, 2048).unwrap();
    assert_eq!(est.len(), 3);
    let delay = |f: f64| -0.5 * Complex64::from_polar(1.0, -2.0 * PI * f / fs);
    let (mut worst, mut mean) = (0.0f64, 0.0);
    for (k, &f) in est[0].freqs_hz.iter().enumerate() {
        for (path, truth) in [p1.frf(f, fs), p2.frf(f, fs), delay(f)].iter().enumerate() {
            let r = (est[path].h[k] - truth).norm() / truth.norm();
            worst = worst.max(r);
            mean += r / (3.0 * est[0].freqs_hz.len() as f64);
        }
        assert!(
            est[0].coherence[k] > 0.99,
            "coherence {} at {f} Hz",
            est[0].coherence[k]
        );
    }
    assert!(mean < 0.01, "mean relative error {mean}");
    assert!(worst < 0.15, "worst relative error {worst}");
    // One input: the single-input estimate, bin for bin.
    let one = h1_estimate_inputs(&[&u1], &y, fs, 2048).unwrap();
    let siso = h1_estimate(&u1, &y, fs, 2048).unwrap();
    assert_eq!(one[0], siso);
    // Path 1 alone reads path 2's share through the correlation, most at path 2's
    // resonance (0.8 rad per sample, 127 Hz).
    let k = (0.8 / (2.0 * PI) * 2048.0).round() as usize - 1;
    let f = siso.freqs_hz[k];
    let biased = (siso.h[k] - p1.frf(f, fs)).norm() / p1.frf(f, fs).norm();
    assert!(biased > 0.1, "{biased}");
    // A bad sample names its input.
    let mut bad = u3.clone();
    bad[7] = f64::NAN;
    assert_eq!(
        h1_estimate_inputs(&[&u1, &u2, &bad], &y, fs, 2048).unwrap_err(),
        FrfError::InputNotFinite { input: 2, index: 7 }
    );
}

#[test]
fn h1_validation() {
    let u = vec![0.0; 64];
    assert_eq!(
        h1_estimate(&u, &u, 1000.0, 2).unwrap_err(),
        FrfError::SegmentLength { value: 2, len: 64 }
    );
    assert!(matches!(
        h1_estimate(&u, &u[1..], 1000.0, 16),
        Err(FrfError::LengthMismatch { .. })
    ));
    assert!(matches!(
        h1_estimate(&u, &u, -1.0, 16),
        Err(FrfError::SampleRate(_))
    ));
}

/// A first-order low-pass `1/(1 + j f/f_c)` falls 3 dB at `f_c √(10^0.3 − 1)` (−3.0103 dB is at f_c).
#[test]
fn bandwidth_of_a_first_order_low_pass() {
    let fc = 100.0;
    let expected = fc * (10f64.powf(0.3) - 1.0).sqrt();
    let g = |f: f64| Complex64::new(1.0, 0.0) / Complex64::new(1.0, f / fc);
    let bw = bandwidth_3db_model(g, 1e-3, 1e4, 100).unwrap().unwrap();
    assert!((bw / expected - 1.0).abs() < 1e-8, "{bw} vs {expected}");

    // Sampled curve on 400 log-spaced points: the dB-linear interpolation across one
    // 2.3 % step errs far less than the step itself.
    let freqs: Vec<f64> = (0..400)
        .map(|i| 10f64.powf(4.0 * i as f64 / 399.0))
        .collect();
    let mag: Vec<f64> = freqs.iter().map(|&f| g(f).norm()).collect();
    let bw = bandwidth_3db(&freqs, &mag).unwrap().unwrap();
    assert!((bw / expected - 1.0).abs() < 1e-3, "{bw} vs {expected}");

    assert_eq!(bandwidth_3db(&[1.0, 2.0], &[1.0, 0.9]).unwrap(), None);
    assert_eq!(bandwidth_3db_model(g, 1.0, 10.0, 10).unwrap(), None);
}

/// `H(z) = (1 − p)/(1 − p z⁻¹)`: `|H|² = 10^−0.3` at `cos ω = (1 + p² − (1 − p)² 10^0.3)/(2p)`.
/// The H1 estimate from white noise, passed to `bandwidth_3db`, lands within 1 %: its
/// error is mostly the segment-edge bias, which shrinks with the segment length
/// (observed +3.6 % at 512 samples, +0.5 % at 2048, −0.34 % at the 4096 used here).
#[test]
fn bandwidth_of_a_discrete_low_pass_from_model_and_data() {
    let fs = 1000.0;
    let p = 0.9;
    let w = ((1.0 + p * p - (1.0 - p) * (1.0 - p) * 10f64.powf(0.3)) / (2.0 * p)).acos();
    let expected = w * fs / (2.0 * PI);
    let model = |f: f64| {
        let z1 = Complex64::from_polar(1.0, -2.0 * PI * f / fs);
        Complex64::new(1.0 - p, 0.0) / (1.0 - p * z1)
    };
    let bw = bandwidth_3db_model(model, 1e-3, 500.0, 200)
        .unwrap()
        .unwrap();
    assert!((bw / expected - 1.0).abs() < 1e-8, "{bw} vs {expected}");

    let u = white(1 << 18, 11);
    let mut y = vec![0.0; u.len()];
    for k in 0..u.len() {
        y[k] = (1.0 - p) * u[k] + if k > 0 { p * y[k - 1] } else { 0.0 };
    }
    let est = h1_estimate(&u, &y, fs, 4096).unwrap();
    let bw_data = bandwidth_3db(&est.freqs_hz, &est.magnitude())
        .unwrap()
        .unwrap();
    assert!(
        (bw_data / expected - 1.0).abs() < 0.01,
        "{bw_data} vs {expected}"
    );
}

#[test]
fn bandwidth_validation() {
    assert!(matches!(
        bandwidth_3db(&[1.0, 1.0], &[1.0, 0.5]),
        Err(BandwidthError::Frequencies { index: 1, .. })
    ));
    assert!(matches!(
        bandwidth_3db(&[1.0], &[1.0]),
        Err(BandwidthError::TooFewPoints { .. })
    ));
    assert!(matches!(
        bandwidth_3db(&[1.0, 2.0], &[0.0, 0.5]),
        Err(BandwidthError::LowFrequencyGain(_))
    ));
    assert!(matches!(
        bandwidth_3db(&[1.0, 2.0], &[1.0, f64::NAN]),
        Err(BandwidthError::NotFinite {
            field: "mag",
            index: 1
        })
    ));
    let g = |_: f64| Complex64::new(1.0, 0.0);
    assert!(matches!(
        bandwidth_3db_model(g, 0.0, 1.0, 10),
        Err(BandwidthError::Range {
            field: "f_low_hz",
            ..
        })
    ));
    assert!(matches!(
        bandwidth_3db_model(g, 2.0, 1.0, 10),
        Err(BandwidthError::Range {
            field: "f_high_hz",
            ..
        })
    ));
}
