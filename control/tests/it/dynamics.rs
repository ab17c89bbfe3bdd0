//! Tests: identification of the linear dynamics (000 §2.3.1, 001 §3.3) — the
//! parametric fit to a frequency response, the input-delay estimate and the fit
//! percentage — against the papers' plants, exact synthetic responses and closed
//! forms.

use std::f64::consts::PI;

use control::hysteresis::{PrandtlIshlinskii, operator_matrix, uniform_thresholds};
use control::identify::{
    DynamicsFitConfig, DynamicsFitError, FitPercentError, InitialState, compare, estimate_delay,
    fit_frequency_response, fit_percent, identify_dynamics, pi_least_squares, with_input_delay,
};
use control::metrics::{FrfEstimate, h1_estimate};
use control::plants::{ming2018_repaired, yang2014_pm_discrete};
use control::reference::{BandLimitedNoise, Reference, Sweep, SweepLaw};
use nalgebra::{Complex, DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// `n` samples of seeded Gaussian noise of standard deviation `sigma`.
fn gaussian(n: usize, sigma: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = Normal::new(0.0, sigma).unwrap();
    (0..n).map(|_| d.sample(&mut rng)).collect()
}

/// A logarithmic sweep of `amp_v` from `f0_hz` to `f1_hz` over `duration_s`, then
/// `tail` samples at rest (so the last frequencies are not lost under the taper of
/// the last Welch segment).
fn sweep(f0_hz: f64, f1_hz: f64, duration_s: f64, amp_v: f64, ts_s: f64, tail: usize) -> Vec<f64> {
    let s = Sweep::new(f0_hz, f1_hz, duration_s, amp_v, 0.0, SweepLaw::Logarithmic).unwrap();
    let n = (duration_s / ts_s).round() as usize + tail;
    Reference::Sweep(s).samples(ts_s, n)
}

/// Worst magnitude (dB) and phase (degrees) deviation of `fit` from `truth` on
/// `points` log-spaced frequencies over `[f0_hz, f1_hz]`.
fn worst_deviation(
    fit: impl Fn(f64) -> Complex<f64>,
    truth: impl Fn(f64) -> Complex<f64>,
    f0_hz: f64,
    f1_hz: f64,
    points: usize,
) -> (f64, f64) {
    let (mut db, mut deg) = (0.0f64, 0.0f64);
    for i in 0..points {
        let f = f0_hz * (f1_hz / f0_hz).powf(i as f64 / (points - 1) as f64);
        let ratio = fit(f) / truth(f);
        db = db.max((20.0 * ratio.norm().log10()).abs());
        deg = deg.max(ratio.arg().to_degrees().abs());
    }
    (db, deg)
}

/// The lowest coherence of `frf` over `[f0_hz, f1_hz]`.
fn min_coherence(frf: &FrfEstimate, f0_hz: f64, f1_hz: f64) -> f64 {
    frf.freqs_hz
        .iter()
        .zip(&frf.coherence)
        .filter(|(f, _)| (f0_hz..=f1_hz).contains(*f))
        .map(|(_, &c)| c)
        .fold(f64::INFINITY, f64::min)
}

/// An exact frequency response of `g` (times `z^{-tau}`) on the bins `k / (L ts)`,
/// with coherence 1.
fn exact_frf(g: impl Fn(f64) -> Complex<f64>, ts_s: f64, l: usize, tau: f64) -> FrfEstimate {
    let freqs_hz: Vec<f64> = (1..=l / 2).map(|k| k as f64 / (l as f64 * ts_s)).collect();
    let h = freqs_hz
        .iter()
        .map(|&f| g(f) * Complex::from_polar(1.0, -2.0 * PI * f * ts_s * tau))
        .collect();
    FrfEstimate {
        coherence: vec![1.0; freqs_hz.len()],
        freqs_hz,
        h,
        segments: 1,
    }
}

/// The acceptance test of 000 §2.3.1: a 200 mV sine sweep from 0.1 to 500 Hz into the
/// repaired 6-state plant at 5 kHz (input in V, output in sensor volts), with
/// 10 nm = 0.001 V of white sensor noise.
///
/// Sweep law: logarithmic, so that every decade gets the same time and the slow
/// low-frequency periods are covered by whole cycles; 100 s long (the output SNR
/// per frequency bin does not depend on the duration, since both the sweep's energy
/// in a bin and the noise's grow with it; 100 s gives 33 s per decade, quasi-static
/// against the plant's slowest time constant of 33 ms), followed by one segment at
/// rest. Welch segments of 16384 samples (3.3 s) put four bins below 1.5 Hz.
///
/// Observed with these seeds: minimum coherence 0.9988 over 1-500 Hz, fit within
/// 0.0021 dB and 0.015° of the true plant; the bounds are 0.99, 0.5 dB and 3°.
#[test]
fn ming2018_sweep_fit_within_half_db_and_3_deg() {
    let g = ming2018_repaired();
    let ts = g.ts_s();
    let l = 16384;
    let u = sweep(0.1, 500.0, 100.0, 0.2, ts, l);
    let noise = gaussian(u.len(), 0.001, 11);
    let y: Vec<f64> = g.dlsim(&u).iter().zip(&noise).map(|(a, b)| a + b).collect();
    let config = DynamicsFitConfig::new(ts, 6, 1, 0, 1.0, 500.0, 0.5).unwrap();
    let id = identify_dynamics(&u, &y, l, &config).unwrap();
    let coh = min_coherence(&id.frf, 1.0, 500.0);
    println!(
        "000 sweep: H1 coherence min over 1-500 Hz = {coh:.5}; fit on {} points, \
         {} SK + {} LM iterations, {} poles reflected",
        id.fit.points_used, id.fit.sk_iterations, id.fit.lm_iterations, id.fit.reflected_poles
    );
    assert!((id.min_coherence_in_band - coh).abs() < 1e-15);
    assert!(coh > 0.99, "coherence {coh}");
    let (db, deg) = worst_deviation(
        |f| id.fit.freq_response(f),
        |f| g.freq_response(f),
        1.0,
        500.0,
        400,
    );
    println!("000 sweep: fitted vs true plant over 1-500 Hz: {db:.4} dB, {deg:.3} deg");
    assert!(db < 0.5 && deg < 3.0, "{db} dB, {deg} deg");
    let model = &id.fit.model;
    assert_eq!(model.order(), 6);
    assert_eq!(model.d(), 0.0, "relative degree 1 means no feedthrough");
    assert!(model.is_stable().unwrap());
    // 000 states the DC gain 0.84.
    let dc = model.dc_gain().unwrap();
    assert!((dc / 0.84 - 1.0).abs() < 0.005, "DC gain {dc}");
}

/// 001 §3.3: P_m (eq. 19, ZOH at 20 kHz) identified from band-limited white noise.
///
/// The noise (1 µm rms, 0-8 kHz, 10 s) excites everything the model has below
/// Nyquist: both modes (915 Hz, ζ = 0.83 after ZOH; 1877 Hz, ζ = 0.043), the zero
/// pair near 2 kHz and the right-half-plane zeros' phase up to 8 kHz; the output
/// carries 10 nm of white noise. The band 10 Hz - 8 kHz is what is excited (the
/// first two bins of 4.9 Hz are left out). |P_m| falls to -32 dB at 5 kHz, where the
/// coherence drops to 0.77; below 1.5 kHz it stays above 0.9996.
///
/// Observed: within 0.013 dB and 0.062°, lightly damped pole within 3e-5; bounds
/// 0.5 dB, 3°, 1e-3.
#[test]
fn yang2014_pm_noise_fit_within_half_db_and_3_deg() {
    let g = yang2014_pm_discrete();
    let ts = g.ts_s();
    let noise = BandLimitedNoise::new(8000.0, 1.0, 1, 0.0).unwrap();
    let u = Reference::Noise(noise).samples(ts, 200_000);
    let sensor = gaussian(u.len(), 0.01, 12);
    let y: Vec<f64> = g
        .dlsim(&u)
        .iter()
        .zip(&sensor)
        .map(|(a, b)| a + b)
        .collect();
    let frf = h1_estimate(&u, &y, 1.0 / ts, 4096).unwrap();
    let low = min_coherence(&frf, 10.0, 1500.0);
    let all = min_coherence(&frf, 10.0, 8000.0);
    println!("001 noise: H1 coherence min over 10-1500 Hz = {low:.5}, over 10-8000 Hz = {all:.4}");
    assert!(low > 0.999, "coherence {low}");
    assert!(all > 0.5, "coherence {all}");
    let config = DynamicsFitConfig::new(ts, 5, 0, 0, 10.0, 8000.0, 0.5).unwrap();
    let fit = fit_frequency_response(&frf, &config).unwrap();
    let (db, deg) = worst_deviation(
        |f| fit.freq_response(f),
        |f| g.freq_response(f),
        10.0,
        8000.0,
        400,
    );
    println!("001 noise: fitted vs true P_m over 10-8000 Hz: {db:.4} dB, {deg:.3} deg");
    assert!(db < 0.5 && deg < 3.0, "{db} dB, {deg} deg");
    assert_eq!(fit.reflected_poles, 0);
    let light = |poles: Vec<Complex<f64>>| {
        poles
            .into_iter()
            .filter(|p| p.im > 0.0)
            .max_by(|a, b| a.norm().total_cmp(&b.norm()))
            .unwrap()
    };
    let (p_fit, p_true) = (light(fit.model.poles().unwrap()), light(g.poles().unwrap()));
    println!("001 noise: lightly damped pole {p_fit} (true {p_true})");
    assert!((p_fit - p_true).norm() < 1e-3, "{p_fit} vs {p_true}");
}

/// Noise-free responses of known models are reproduced to rounding, and the
/// realisation has the configured relative degree structurally.
#[test]
fn exact_responses_are_reproduced() {
    // 000's plant (6 poles, relative degree 1) and P_m (5 poles, biproper).
    for (g, r, f_max) in [
        (ming2018_repaired(), 1, 2000.0),
        (yang2014_pm_discrete(), 0, 9000.0),
    ] {
        let ts = g.ts_s();
        let frf = exact_frf(|f| g.freq_response(f), ts, 2048, 0.0);
        let config = DynamicsFitConfig::new(ts, g.order(), r, 0, 0.0, f_max, 0.5).unwrap();
        let fit = fit_frequency_response(&frf, &config).unwrap();
        let (db, deg) = worst_deviation(
            |f| fit.freq_response(f),
            |f| g.freq_response(f),
            1.0,
            f_max,
            300,
        );
        assert!(
            db < 1e-7 && deg < 1e-6,
            "order {}: {db} dB, {deg} deg",
            g.order()
        );
        let mut pf = fit.model.poles().unwrap();
        let mut pt = g.poles().unwrap();
        pf.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        pt.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        for (a, b) in pf.iter().zip(&pt) {
            assert!((a - b).norm() < 1e-6, "pole {a} vs {b}");
        }
    }
    // Order 10: five modes from 100 Hz to 3 kHz (ζ = 0.05..0.13) at 10 kHz, each
    // (z − q)/((z − p)(z − p̄)) with its own zero q = −0.8..0.4 and unit DC gain;
    // relative degree 5. (Distinct zeros: a 5-fold zero is found only to about
    // ε^(1/5), and the response then to about 1e-4.)
    let ts = 1e-4;
    let truth = |f: f64| {
        let z = Complex::from_polar(1.0, 2.0 * PI * f * ts);
        (0..5)
            .map(|i| {
                let wn = 2.0 * PI * 100.0 * 30f64.powf(i as f64 / 4.0);
                let zeta = 0.05 + 0.02 * i as f64;
                let p = (Complex::new(-zeta * wn, wn * (1.0 - zeta * zeta).sqrt()) * ts).exp();
                let q = -0.8 + 0.3 * i as f64;
                (z - q) * (1.0 - p).norm_sqr() / ((1.0 - q) * (z - p) * (z - p.conj()))
            })
            .product::<Complex<f64>>()
    };
    let frf = exact_frf(truth, ts, 4096, 0.0);
    let config = DynamicsFitConfig::new(ts, 10, 5, 0, 0.0, 4500.0, 0.5).unwrap();
    let fit = fit_frequency_response(&frf, &config).unwrap();
    let (db, deg) = worst_deviation(|f| fit.freq_response(f), truth, 10.0, 4500.0, 300);
    assert!(db < 1e-8 && deg < 1e-7, "order 10: {db} dB, {deg} deg");

    // 0.05 (z − 0.5)(z + 0.3) / ((z² − 1.6 z + 0.8)(z² − 0.9 z + 0.3)): relative degree 2.
    let ts = 1e-3;
    let truth = |f: f64| {
        let z = Complex::from_polar(1.0, 2.0 * PI * f * ts);
        (z - 0.5) * (z + 0.3) * 0.05 / ((z * z - z * 1.6 + 0.8) * (z * z - z * 0.9 + 0.3))
    };
    let frf = exact_frf(truth, ts, 512, 0.0);
    let config = DynamicsFitConfig::new(ts, 4, 2, 0, 0.0, 400.0, 0.0).unwrap();
    let fit = fit_frequency_response(&frf, &config).unwrap();
    let (db, deg) = worst_deviation(|f| fit.freq_response(f), truth, 1.0, 400.0, 200);
    assert!(db < 1e-8 && deg < 1e-7, "{db} dB, {deg} deg");
    let m = &fit.model;
    assert_eq!(m.d(), 0.0);
    assert_eq!(m.c().dot(&m.b()), 0.0, "first Markov parameter C B");
    // The second Markov parameter C A B is the leading coefficient 0.05.
    let cab = m.c().dot(&(m.a() * m.b()));
    assert!((cab - 0.05).abs() < 1e-9, "C A B = {cab}");
}

/// An unstable pole is reflected into the unit circle: `z = 1.05` becomes `1/1.05`.
#[test]
fn unstable_pole_is_reflected() {
    let ts = 1e-3;
    let truth = |f: f64| {
        let z = Complex::from_polar(1.0, 2.0 * PI * f * ts);
        Complex::new(0.2, 0.0) / ((z - 1.05) * (z - 0.5))
    };
    let frf = exact_frf(truth, ts, 512, 0.0);
    let config = DynamicsFitConfig::new(ts, 2, 1, 0, 0.0, 400.0, 0.0).unwrap();
    let fit = fit_frequency_response(&frf, &config).unwrap();
    assert_eq!(fit.reflected_poles, 1);
    let poles = fit.model.poles().unwrap();
    assert!(fit.model.is_stable().unwrap());
    assert!((poles[0].re - 1.0 / 1.05).abs() < 1e-8, "{:?}", poles);
    assert!((poles[1].re - 0.5).abs() < 1e-8, "{:?}", poles);
}

/// 000's plant behind 3 samples of input delay (the input shifted in time, not the
/// model's own delay line) gives 3, from sweep data with noise.
///
/// The sweep goes up to 2 kHz (0.8 of Nyquist): a sample of delay is 0.2 ms, 36° at
/// 500 Hz, which a 6th-order model fitted only up to 500 Hz absorbs into its
/// out-of-band poles (all delays 0..=4 then fit equally well), but 144° at 2 kHz,
/// which it cannot.
#[test]
fn delay_of_three_samples_is_found() {
    let g = ming2018_repaired();
    let ts = g.ts_s();
    let l = 4096;
    let u = sweep(0.5, 2000.0, 40.0, 0.2, ts, l);
    let mut shifted = vec![0.0; 3];
    shifted.extend_from_slice(&u[..u.len() - 3]);
    let noise = gaussian(u.len(), 0.001, 13);
    let y: Vec<f64> = g
        .dlsim(&shifted)
        .iter()
        .zip(&noise)
        .map(|(a, b)| a + b)
        .collect();
    let frf = h1_estimate(&u, &y, 1.0 / ts, l).unwrap();
    let config = DynamicsFitConfig::new(ts, 6, 1, 0, 2.0, 2000.0, 0.5).unwrap();
    let est = estimate_delay(&frf, &config, 8).unwrap();
    println!(
        "delay: {} samples ({:.4} fractional); rms relative error by delay {:?}",
        est.samples, est.fractional_samples, est.rms_relative_error_by_samples
    );
    assert_eq!(est.samples, 3);
    assert!(
        (est.fractional_samples - 3.0).abs() < 0.05,
        "{}",
        est.fractional_samples
    );
    assert_eq!(est.rms_relative_error_by_samples.len(), 9);
    // The fit with the delay found matches the delayed plant; its delay-line
    // realisation has the same response.
    let fit = fit_frequency_response(
        &frf,
        &DynamicsFitConfig::new(ts, 6, 1, 3, 2.0, 2000.0, 0.5).unwrap(),
    )
    .unwrap();
    let delayed = with_input_delay(&g, 3).unwrap();
    let (db, deg) = worst_deviation(
        |f| fit.freq_response(f),
        |f| delayed.freq_response(f),
        2.0,
        2000.0,
        200,
    );
    assert!(db < 0.5 && deg < 3.0, "{db} dB, {deg} deg");
    let realised = fit.model_with_delay().unwrap();
    assert_eq!(realised.order(), 9);
    let (db, deg) = worst_deviation(
        |f| realised.freq_response(f),
        |f| fit.freq_response(f),
        2.0,
        2000.0,
        50,
    );
    assert!(db < 1e-9 && deg < 1e-7);
}

/// A fractional delay of 3.4 samples in front of P_m (exact response) is found to
/// 1e-3 samples. No whole-sample delay fits a 5th-order model well here (every
/// candidate leaves more than 20 % relative error), so only the free delay is checked.
#[test]
fn fractional_delay_is_found() {
    let g = yang2014_pm_discrete();
    let ts = g.ts_s();
    let frf = exact_frf(|f| g.freq_response(f), ts, 256, 3.4);
    let config = DynamicsFitConfig::new(ts, 5, 0, 0, 0.0, 9000.0, 0.5).unwrap();
    let est = estimate_delay(&frf, &config, 6).unwrap();
    assert!(est.rms_relative_error_by_samples.iter().all(|&e| e > 0.2));
    assert!(
        (est.fractional_samples - 3.4).abs() < 1e-3,
        "{}",
        est.fractional_samples
    );
}

/// Fit % closed forms: a perfect model 100, the mean 0, half the signal 50, and a
/// constant offset `c` on a zero-mean record of RMS `σ` gives `100 (1 − c/σ)`.
#[test]
fn fit_percent_closed_forms() {
    let y: Vec<f64> = (0..1000)
        .map(|k| (2.0 * PI * k as f64 / 100.0).sin())
        .collect();
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    assert_eq!(fit_percent(&y, &y).unwrap(), 100.0);
    assert!(fit_percent(&y, &vec![mean; y.len()]).unwrap().abs() < 1e-12);
    let half: Vec<f64> = y.iter().map(|v| 0.5 * v).collect();
    // y − 0.5 y = 0.5 (y − mean) + 0.5 mean, and mean is ~1e-17 here.
    assert!((fit_percent(&y, &half).unwrap() - 50.0).abs() < 1e-9);
    // Ten whole periods: mean 0 and RMS 1/√2.
    let c = 0.1;
    let offset: Vec<f64> = y.iter().map(|v| v + c).collect();
    let expected = 100.0 * (1.0 - c * 2f64.sqrt());
    assert!((fit_percent(&y, &offset).unwrap() - expected).abs() < 1e-9);
}

/// A record that starts away from rest: with the zero initial state the fit falls
/// short of 100 %, with the estimated one it is 100 % and recovers `x(0)`.
#[test]
fn compare_estimates_the_initial_state() {
    let g = ming2018_repaired();
    let u = sweep(1.0, 200.0, 2.0, 0.2, g.ts_s(), 0);
    let x0 = vec![0.3, -0.2, 0.1, 0.05, -0.1, 0.2];
    let mut s = g.zero_state();
    s.x.copy_from_slice(&x0);
    let y: Vec<f64> = u.iter().map(|&uk| g.step(&mut s, uk)).collect();
    let zero = compare(&g, &u, &y, InitialState::Zero).unwrap();
    assert_eq!(zero.initial_state, InitialState::Zero);
    assert!(zero.fit_percent < 99.0, "{}", zero.fit_percent);
    let est = compare(&g, &u, &y, InitialState::Estimated).unwrap();
    assert_eq!(est.initial_state, InitialState::Estimated);
    assert!(est.fit_percent > 100.0 - 1e-6, "{}", est.fit_percent);
    for (a, b) in est.x0.iter().zip(&x0) {
        assert!((a - b).abs() < 1e-6, "{:?}", est.x0);
    }
    // From rest both policies agree and the model fits itself exactly.
    let y_rest = g.dlsim(&u);
    assert_eq!(
        compare(&g, &u, &y_rest, InitialState::Zero)
            .unwrap()
            .fit_percent,
        100.0
    );
}

/// Every refusal names its field and, for ranges, the allowed range.
#[test]
fn errors_name_their_fields() {
    let ts = 2e-4;
    let msg = |e: DynamicsFitError| e.to_string();
    let cases: [(Result<DynamicsFitConfig, DynamicsFitError>, &str, &str); 8] = [
        (
            DynamicsFitConfig::new(ts, 0, 0, 0, 1.0, 500.0, 0.5),
            "`order`",
            "1..=20",
        ),
        (
            DynamicsFitConfig::new(ts, 21, 0, 0, 1.0, 500.0, 0.5),
            "`order`",
            "1..=20",
        ),
        (
            DynamicsFitConfig::new(ts, 4, 5, 0, 1.0, 500.0, 0.5),
            "`relative_degree`",
            "0..=4",
        ),
        (
            DynamicsFitConfig::new(ts, 4, 1, 1001, 1.0, 500.0, 0.5),
            "`delay_samples`",
            "0..=1000",
        ),
        (
            DynamicsFitConfig::new(-1.0, 4, 1, 0, 1.0, 500.0, 0.5),
            "`ts_s`",
            "> 0",
        ),
        (
            DynamicsFitConfig::new(ts, 4, 1, 0, 1.0, 2500.0, 0.5),
            "`f_max_hz`",
            "2500 Hz",
        ),
        (
            DynamicsFitConfig::new(ts, 4, 1, 0, f64::NAN, 500.0, 0.5),
            "`f_min_hz`",
            ">= 0",
        ),
        (
            DynamicsFitConfig::new(ts, 4, 1, 0, 1.0, 500.0, 1.0),
            "`min_coherence`",
            "< 1",
        ),
    ];
    for (result, field, allowed) in cases {
        let text = msg(result.unwrap_err());
        assert!(text.contains(&format!("field {field}")), "{text}");
        assert!(text.contains(allowed), "{text}");
    }
    let config = DynamicsFitConfig::new(ts, 4, 1, 0, 1.0, 500.0, 0.5).unwrap();
    let g = ming2018_repaired();
    let good = exact_frf(|f| g.freq_response(f), ts, 1024, 0.0);

    let mut bad = good.clone();
    bad.h[10] = Complex::new(f64::NAN, 0.0);
    let text = msg(fit_frequency_response(&bad, &config).unwrap_err());
    assert!(
        text.contains("field `h`") && text.contains("entry 10"),
        "{text}"
    );

    let mut short = good.clone();
    short.coherence.pop();
    let text = msg(fit_frequency_response(&short, &config).unwrap_err());
    assert!(text.contains("field `coherence`"), "{text}");

    // Bins of 4.9 Hz: 1-20 Hz holds 4, against 2·4 − 1 + 1 = 8 unknowns.
    let narrow = DynamicsFitConfig::new(ts, 4, 1, 0, 1.0, 20.0, 0.5).unwrap();
    let err = fit_frequency_response(&good, &narrow).unwrap_err();
    assert_eq!(
        err,
        DynamicsFitError::TooFewPoints {
            got: 4,
            needed: 8,
            f_min_hz: 1.0,
            f_max_hz: 20.0
        }
    );
    assert!(msg(err).contains("field `freqs_hz`"));

    let mut incoherent = good.clone();
    incoherent.coherence = vec![0.2; incoherent.freqs_hz.len()];
    let text = msg(fit_frequency_response(&incoherent, &config).unwrap_err());
    assert!(
        text.contains("field `min_coherence`") && text.contains("only 0 of the"),
        "{text}"
    );

    let text = msg(with_input_delay(&g, 1001).unwrap_err());
    assert!(
        text.contains("field `delay_samples`") && text.contains("0..=1000"),
        "{text}"
    );

    let text = msg(estimate_delay(&good, &config, 1001).unwrap_err());
    assert!(
        text.contains("field `max_delay_samples`") && text.contains("0..=1000"),
        "{text}"
    );

    let y = [1.0, 2.0, 3.0];
    let text = fit_percent(&y, &[1.0, 2.0]).unwrap_err().to_string();
    assert!(text.contains("field `y_hat`"), "{text}");
    assert_eq!(
        fit_percent(&[2.0; 3], &y),
        Err(FitPercentError::ConstantOutput)
    );
    assert!(
        fit_percent(&[2.0; 3], &y)
            .unwrap_err()
            .to_string()
            .contains("field `y`")
    );
    assert_eq!(
        fit_percent(&y, &[1.0, f64::INFINITY, 3.0]),
        Err(FitPercentError::NotFinite {
            field: "y_hat",
            index: 1
        })
    );
    let text = compare(&g, &[0.0; 2], &y, InitialState::Zero)
        .unwrap_err()
        .to_string();
    assert!(text.contains("field `u`"), "{text}");
}

/// The fast normal-equation path of `pi_least_squares` agrees with a Householder QR
/// of the explicit operator matrix (nalgebra) on a noisy 200 000-sample record:
/// Table 1's ten thresholds (scaled regressor condition number about 400, solved
/// directly) and twenty uniform ones (about 1800, refined once).
#[test]
fn pi_least_squares_matches_householder_qr() {
    let n = 200_000;
    let u: Vec<f64> = (0..n)
        .map(|k| {
            let t = k as f64 / 5000.0;
            5.0 * (0.2 * PI * t).sin() * (1.0 - 0.5 * (0.05 * PI * t).cos().abs())
        })
        .collect();
    let noise = gaussian(n, 0.02, 14);
    let table1 = PrandtlIshlinskii::ming2018_table1();
    for thresholds in [
        table1.thresholds().to_vec(),
        uniform_thresholds(20, 5.0).unwrap(),
    ] {
        let y: Vec<f64> = table1
            .evaluate(&u)
            .iter()
            .zip(&noise)
            .map(|(a, b)| a + b)
            .collect();
        let fit = pi_least_squares(&u, &y, &thresholds).unwrap();
        let phi: DMatrix<f64> = operator_matrix(&thresholds, &u).unwrap();
        let qr = phi.clone().qr();
        let mut rhs = DVector::from_column_slice(&y);
        qr.q_tr_mul(&mut rhs);
        let cols = phi.ncols();
        let reference = qr
            .r()
            .solve_upper_triangular(&rhs.rows(0, cols).into_owned())
            .unwrap();
        let scale = reference.amax();
        for (q, q_ref) in fit.model.weights().iter().zip(reference.iter()) {
            assert!(
                (q - q_ref).abs() < 1e-9 * scale,
                "{} thresholds: {q} vs {q_ref}",
                cols
            );
        }
    }
}

/// A recording about an operating point: the stage held at `u₀ = 40` V (steady state)
/// with a sensor offset of 25, then a small sweep around `u₀`. The raw comparison reads
/// far below zero for the true model with either initial-state policy (the constant
/// offset dominates `‖y − ŷ‖`); about the operating point (means removed, `x(0)`
/// estimated) the true model with measurement noise of σ reads `100 (1 − σ/σ_y)` %
/// within 0.5 %, and above 90 %.
#[test]
fn fit_percent_about_the_operating_point_is_not_fooled_by_a_dc_offset() {
    use control::identify::compare_about_operating_point;
    let g = ming2018_repaired();
    let (u0, y_off, run_in) = (40.0, 25.0, 4000);
    let dev = sweep(1.0, 200.0, 2.0, 0.2, g.ts_s(), 0);
    let u: Vec<f64> = std::iter::repeat_n(u0, run_in)
        .chain(dev.iter().map(|d| u0 + d))
        .collect();
    // The run-in brings the model to its steady state at u₀; the recording starts after it.
    let clean: Vec<f64> = g.dlsim(&u)[run_in..].iter().map(|v| v + y_off).collect();
    let u = &u[run_in..];
    let noise = gaussian(clean.len(), 1e-3, 11);
    let y: Vec<f64> = clean.iter().zip(&noise).map(|(a, b)| a + b).collect();
    for policy in [InitialState::Zero, InitialState::Estimated] {
        let raw = compare(&g, u, &y, policy).unwrap().fit_percent;
        assert!(raw < 0.0, "{policy:?}: {raw}");
    }
    let (c, op) = compare_about_operating_point(&g, u, &y, InitialState::Estimated).unwrap();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!((op.u - mean(u)).abs() < 1e-12 && (op.y - mean(&y)).abs() < 1e-12);
    let spread = (y.iter().map(|v| (v - op.y).powi(2)).sum::<f64>() / y.len() as f64).sqrt();
    let expected = 100.0 * (1.0 - 1e-3 / spread);
    println!(
        "about the operating point: {:.3} % (noise floor {expected:.3} %)",
        c.fit_percent
    );
    assert!(c.fit_percent > 90.0, "{}", c.fit_percent);
    assert!((c.fit_percent - expected).abs() < 0.5, "{}", c.fit_percent);
    assert_eq!(c.y_hat.len(), y.len());
}
