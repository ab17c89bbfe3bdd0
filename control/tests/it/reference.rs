//! Tests: reference signals against their closed forms, the noise generator's
//! band limit and RMS (checked with an independent FFT), and the text form.

use control::reference::{
    BandLimitedNoise, ComplexSignal, MultiTriangle, ParseReferenceError, Reference, ReferenceError,
    SamplesError, Sine, Step, Sweep, SweepLaw,
};
use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;
use std::f64::consts::PI;

#[test]
fn sine_and_samples() {
    let s = Sine::new(25.0, 1.0, 25.0, 0.0).unwrap();
    assert!((s.value_at(0.25) - 50.0).abs() < 1e-12);
    assert!((s.value_at(0.75) - 0.0).abs() < 1e-12);
    let r = Reference::Sine(Sine::new(2.0, 3.0, -1.0, 0.5).unwrap());
    let x = r.samples(1e-3, 500);
    assert_eq!(x.len(), 500);
    for (k, v) in x.iter().enumerate() {
        let t = k as f64 * 1e-3;
        assert!((v - (-1.0 + 2.0 * (6.0 * PI * t + 0.5).sin())).abs() < 1e-12);
    }
}

/// Eq. (32) of 000: zero at t = 0, period 9/f_max, peak 0.77·2 + 0.69·2 + 1.05·2 = 5.02 at
/// half a period (all three cosines equal −1 there: arguments π, 5π, 9π).
#[test]
fn complex_signal_eq32() {
    let f = 0.9;
    let cs = ComplexSignal::new(f, 10.0).unwrap();
    assert!(cs.value_at(0.0).abs() < 1e-12);
    let half = 4.5 / f;
    assert!((cs.value_at(half) - 50.2).abs() < 1e-9);
    for k in 0..200 {
        let t = k as f64 * 0.037;
        assert!((cs.value_at(t) - cs.value_at(t + 9.0 / f)).abs() < 1e-9);
        // Never above the peak, never negative.
        assert!(cs.value_at(t) <= 50.2 + 1e-9 && cs.value_at(t) >= -1e-12);
    }
}

#[test]
fn step_switches_at_its_time() {
    let s = Step::new(0.01, 1.0, 3.0).unwrap();
    let r = Reference::Step(s.clone());
    let x = r.samples(1e-3, 20);
    assert_eq!(x[9], 1.0);
    assert_eq!(x[10], 3.0);
    assert_eq!(s.value_at(-5.0), 1.0);
}

#[test]
fn triangle_peaks_and_repeats() {
    let t = MultiTriangle::new(vec![10.0, 20.0, 30.0], 2.0, 5.0).unwrap();
    // Period 0.5 s: peaks at 0.25, 0.75, 1.25 s; then the sequence repeats.
    assert!((t.value_at(0.25) - 15.0).abs() < 1e-12);
    assert!((t.value_at(0.75) - 25.0).abs() < 1e-12);
    assert!((t.value_at(1.25) - 35.0).abs() < 1e-12);
    assert!((t.value_at(1.75) - 15.0).abs() < 1e-12);
    assert!((t.value_at(0.5) - 5.0).abs() < 1e-12);
    // Linear in between: a quarter of the way up the second triangle.
    assert!((t.value_at(0.5 + 0.0625) - 10.0).abs() < 1e-12);
    assert!((t.value_at(0.5 + 0.4375) - 10.0).abs() < 1e-12);
}

/// The sweep phase is checked against a trapezoidal integral of `2π f(t)`.
#[test]
fn sweep_phase_integrates_its_frequency() {
    for law in [SweepLaw::Linear, SweepLaw::Logarithmic] {
        let s = Sweep::new(0.5, 40.0, 2.0, 1.5, 0.2, law).unwrap();
        assert!((s.freq_at(0.0) - 0.5).abs() < 1e-12);
        assert!((s.freq_at(2.0) - 40.0).abs() < 1e-9);
        if law == SweepLaw::Logarithmic {
            // Geometric mean at mid-time.
            assert!((s.freq_at(1.0) - 20.0f64.sqrt()).abs() < 1e-9);
        } else {
            assert!((s.freq_at(1.0) - 20.25).abs() < 1e-12);
        }
        let dt = 1e-5;
        let mut phase = 0.0f64;
        let mut t = 0.0;
        for k in 0..200_000 {
            if k % 1000 == 0 {
                let expected = 0.2 + 1.5 * phase.sin();
                assert!(
                    (s.value_at(t) - expected).abs() < 1e-6,
                    "{law:?} t = {t}: {} vs {expected}",
                    s.value_at(t)
                );
            }
            phase += PI * dt * (s.freq_at(t) + s.freq_at(t + dt));
            t = (k + 1) as f64 * dt;
        }
        assert_eq!(s.value_at(2.5), 0.2);
        assert_eq!(s.value_at(-0.1), 0.2);
    }
}

fn spectrum(x: &[f64]) -> Vec<Complex64> {
    let mut buf: Vec<Complex64> = x.iter().map(|&v| Complex64::new(v, 0.0)).collect();
    FftPlanner::new()
        .plan_fft_forward(x.len())
        .process(&mut buf);
    buf
}

#[test]
fn noise_is_band_limited_reproducible_and_scaled() {
    let fs = 20_000.0;
    let n = 8000;
    let noise = BandLimitedNoise::new(1000.0, 2.5, 42, 10.0).unwrap();
    let r = Reference::Noise(noise.clone());
    assert_eq!(r.value_at(0.0), None);
    let x = r.samples(1.0 / fs, n);
    assert_eq!(x, r.samples(1.0 / fs, n), "same seed, same record");
    let other = Reference::Noise(BandLimitedNoise::new(1000.0, 2.5, 43, 10.0).unwrap());
    assert_ne!(x, other.samples(1.0 / fs, n));

    let mean = x.iter().sum::<f64>() / n as f64;
    assert!((mean - 10.0).abs() < 1e-9);
    let rms = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    assert!((rms - 2.5).abs() < 1e-9);

    let spec = spectrum(&x);
    let df = fs / n as f64;
    let mut in_band = 0.0;
    let mut low_half = 0.0;
    for k in 1..n / 2 {
        let f = k as f64 * df;
        let p = spec[k].norm_sqr();
        if f > 1000.0 {
            assert!(
                spec[k].norm() < 1e-8,
                "bin {k} ({f} Hz) = {}",
                spec[k].norm()
            );
        } else {
            in_band += p;
            if f <= 500.0 {
                low_half += p;
            }
        }
    }
    // White within the band: half the energy below half the band edge. With 400
    // bins of exponential power the fraction's spread is about 0.025 (1σ).
    let frac = low_half / in_band;
    assert!((frac - 0.5).abs() < 0.1, "{frac}");
}

#[test]
fn bad_sample_time() {
    let r: Reference = "step:final_um=1".parse().unwrap();
    assert_eq!(r.try_samples(0.0, 3), Err(SamplesError::SampleTime(0.0)));
    assert!(r.samples(f64::NAN, 3).iter().all(|v| v.is_nan()));
    assert!(r.samples(1e-3, 0).is_empty());
}

#[test]
fn text_form_parses_with_defaults() {
    let r: Reference = " sine: amp_um=25, freq_hz=1 ,offset_um=25".parse().unwrap();
    assert_eq!(r, Reference::Sine(Sine::new(25.0, 1.0, 25.0, 0.0).unwrap()));
    let r: Reference = "cs:f_max_hz=9".parse().unwrap();
    assert_eq!(
        r,
        Reference::ComplexSignal(ComplexSignal::new(9.0, 1.0).unwrap())
    );
    let r: Reference = "triangle:amps_um=10/20/30,freq_hz=2".parse().unwrap();
    assert_eq!(
        r,
        Reference::Triangle(MultiTriangle::new(vec![10.0, 20.0, 30.0], 2.0, 0.0).unwrap())
    );
    let r: Reference = "sweep:f0_hz=0.1,f1_hz=500,duration_s=10,amp_um=2,law=log"
        .parse()
        .unwrap();
    assert_eq!(
        r,
        Reference::Sweep(Sweep::new(0.1, 500.0, 10.0, 2.0, 0.0, SweepLaw::Logarithmic).unwrap())
    );
    let r: Reference = "noise:band_hz=2000,rms_um=1,seed=7".parse().unwrap();
    assert_eq!(
        r,
        Reference::Noise(BandLimitedNoise::new(2000.0, 1.0, 7, 0.0).unwrap())
    );
}

#[test]
fn text_form_round_trips() {
    let all = [
        "sine:amp_um=7.5,freq_hz=100,offset_um=-0.125,phase_rad=0.3",
        "cs:f_max_hz=0.9,scale=10.3",
        "step:time_s=0.001,initial_um=0,final_um=5",
        "triangle:amps_um=5/10/15.25,freq_hz=0.5,offset_um=1",
        "sweep:f0_hz=0,f1_hz=500,duration_s=10,amp_um=0.2,offset_um=0,law=lin",
        "noise:band_hz=5000,rms_um=0.5,seed=18446744073709551615,offset_um=25",
    ];
    for text in all {
        let r: Reference = text.parse().unwrap();
        assert_eq!(r.to_string(), text);
        assert_eq!(r.to_string().parse::<Reference>().unwrap(), r);
    }
    // Values that have no short decimal survive too.
    let r = Reference::Sine(Sine::new(1.0 / 3.0, PI, 0.1 + 0.2, 1e-300).unwrap());
    assert_eq!(r.to_string().parse::<Reference>().unwrap(), r);
}

#[test]
fn text_form_errors_name_the_key() {
    let e = |s: &str| s.parse::<Reference>().unwrap_err();
    assert!(matches!(e("sine"), ParseReferenceError::NoKind(_)));
    assert_eq!(
        e("square:amp_um=1"),
        ParseReferenceError::UnknownKind("square".into())
    );
    let unknown = e("sine:amp_um=1,freq_hz=2,ampl=3");
    assert!(matches!(&unknown, ParseReferenceError::UnknownKey { key, .. } if key == "ampl"));
    assert!(
        unknown
            .to_string()
            .contains("amp_um, freq_hz, offset_um, phase_rad")
    );
    assert_eq!(
        e("sine:amp_um=1"),
        ParseReferenceError::MissingKey {
            kind: "sine",
            key: "freq_hz"
        }
    );
    assert_eq!(
        e("sine:amp_um=1,amp_um=2,freq_hz=1"),
        ParseReferenceError::DuplicateKey("amp_um".into())
    );
    assert!(matches!(
        e("sine:amp_um=abc,freq_hz=1"),
        ParseReferenceError::BadValue { key: "amp_um", .. }
    ));
    assert!(matches!(
        e("sine:amp_um,freq_hz=1"),
        ParseReferenceError::NotAPair(_)
    ));
    assert!(matches!(
        e("sweep:f0_hz=1,f1_hz=2,duration_s=1,amp_um=1,law=cubic"),
        ParseReferenceError::BadValue { key: "law", .. }
    ));
    assert!(matches!(
        e("noise:band_hz=1,rms_um=1,seed=-1"),
        ParseReferenceError::BadValue { key: "seed", .. }
    ));
    let range = e("sine:amp_um=1,freq_hz=-2");
    assert_eq!(
        range,
        ParseReferenceError::Invalid(ReferenceError::OutOfRange {
            field: "freq_hz",
            value: -2.0,
            allowed: "finite and > 0"
        })
    );
    assert_eq!(
        range.to_string(),
        "field `freq_hz`: -2 is not allowed (allowed: finite and > 0)"
    );
    assert!(matches!(
        e("sweep:f0_hz=0,f1_hz=2,duration_s=1,amp_um=1,law=log"),
        ParseReferenceError::Invalid(ReferenceError::OutOfRange { field: "f0_hz", .. })
    ));
    assert!(matches!(
        e("sine:amp_um=inf,freq_hz=1"),
        ParseReferenceError::Invalid(ReferenceError::OutOfRange {
            field: "amp_um",
            ..
        })
    ));
}

#[test]
fn constructors_reject_out_of_range() {
    assert!(MultiTriangle::new(vec![], 1.0, 0.0).is_err());
    assert!(MultiTriangle::new(vec![1.0, f64::NAN], 1.0, 0.0).is_err());
    assert!(Step::new(-1.0, 0.0, 1.0).is_err());
    assert!(ComplexSignal::new(0.0, 1.0).is_err());
    assert!(BandLimitedNoise::new(100.0, -1.0, 0, 0.0).is_err());
    assert!(Sweep::new(1.0, 2.0, 0.0, 1.0, 0.0, SweepLaw::Linear).is_err());
}
