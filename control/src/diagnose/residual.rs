//! The residual's tests: is what the model leaves out white noise, or structure, and
//! where is it?
//!
//! - whiteness and cross-correlation with the input at lags up to 25 samples, against
//!   the 99 % band `±2.576/√N` of white noise (as MATLAB's `resid` draws it);
//! - the residual's spectrum (Welch, Hann, 50 % overlap) in octave bands against the
//!   input's and against the white floor of the estimated sensor noise;
//! - the residual's RMS on parts of the motion: direction reversals, holds, fast moves;
//! - its straight-line trend and the time windows where its moving RMS is high.

use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;

/// Largest lag of the correlation tests, samples.
pub const MAX_LAG: usize = 25;

/// The 99 % two-sided quantile of the standard normal distribution.
const Z99: f64 = 2.576;

/// Bands whose residual PSD stands this many times over the noise floor are "excess".
pub const EXCESS_RATIO: f64 = 4.0;

/// A correlation test against the 99 % band of white noise.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrelationTest {
    /// Largest lag tested, samples.
    pub max_lag: usize,
    /// The 99 % bound on a normalised correlation, `2.576/√N`.
    pub bound: f64,
    /// Largest absolute normalised correlation over the lags.
    pub max_abs: f64,
    /// The lag where it is, samples.
    pub at_lag: i64,
    /// Fraction of the lags outside the bound.
    pub outside_fraction: f64,
    /// At most 1 % of the lags, plus one, outside the bound (what chance allows), and
    /// none beyond 1.5 times it.
    pub passed: bool,
}

/// One octave band of the residual's spectrum.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// The band, Hz.
    pub band_hz: (f64, f64),
    /// Mean one-sided PSD of the residual, output unit²/Hz.
    pub residual_psd: f64,
    /// Mean one-sided PSD of the input, input unit²/Hz.
    pub input_psd: f64,
    /// `residual_psd` over the white floor `2σ²/f_s` of the sensor noise σ.
    pub ratio_to_noise: f64,
}

/// The residual's RMS on one part of the motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// `reversal`, `hold`, `fast` or `other`.
    pub phase: &'static str,
    /// Fraction of the samples in it.
    pub fraction: f64,
    /// RMS of the residual on them (0 when there are none).
    pub rmse: f64,
}

/// Every test of one residual.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualTests {
    /// RMS of the residual over the whole recording.
    pub rmse: f64,
    /// Autocorrelation at lags 1..=25.
    pub whiteness: CorrelationTest,
    /// Cross-correlation with the input at lags −25..=25.
    pub input_correlation: CorrelationTest,
    /// Octave bands from the lowest resolved frequency to Nyquist.
    pub bands: Vec<Band>,
    /// Runs of adjacent bands over [`EXCESS_RATIO`] times the noise floor, Hz.
    pub excess_bands_hz: Vec<(f64, f64)>,
    /// RMS by part of the motion.
    pub motion: Vec<Motion>,
    /// Least-squares slope of the residual against time, output unit per second.
    pub trend_per_s: f64,
    /// Where the RMS over chunks exceeds twice the median chunk's, s.
    pub hot_windows_s: Vec<(f64, f64)>,
}

/// Runs every test on the residual `e` of the input `u`, sampled every `ts_s`, with
/// the sensor noise `noise_rms`; the hot windows are found in chunks of `chunk` samples.
pub fn residual_tests(
    e: &[f64],
    u: &[f64],
    ts_s: f64,
    noise_rms: f64,
    chunk: usize,
) -> ResidualTests {
    let n = e.len();
    let bands = bands(e, u, ts_s, noise_rms);
    ResidualTests {
        rmse: rms(e),
        whiteness: whiteness(e),
        input_correlation: cross_correlation(e, u),
        excess_bands_hz: excess(&bands),
        bands,
        motion: motion(e, u, ts_s),
        trend_per_s: slope(e, ts_s),
        hot_windows_s: if n > 0 {
            hot_windows(e, ts_s, chunk)
        } else {
            Vec::new()
        },
    }
}

fn rms(e: &[f64]) -> f64 {
    if e.is_empty() {
        0.0
    } else {
        (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt()
    }
}

fn centred(x: &[f64]) -> Vec<f64> {
    let m = x.iter().sum::<f64>() / x.len().max(1) as f64;
    x.iter().map(|v| v - m).collect()
}

/// The test's verdict from normalised correlations at the given lags.
fn verdict(values: impl Iterator<Item = (i64, f64)>, n: usize) -> CorrelationTest {
    let bound = Z99 / (n.max(1) as f64).sqrt();
    let (mut max_abs, mut at_lag, mut outside, mut count) = (0.0, 0, 0usize, 0usize);
    for (lag, r) in values {
        count += 1;
        if r.abs() > max_abs {
            max_abs = r.abs();
            at_lag = lag;
        }
        if r.abs() > bound {
            outside += 1;
        }
    }
    let allowed = 1 + count / 100;
    // A single lag far outside (z > 3.86: p ≈ 1e-4 per lag) fails on its own.
    let passed = outside <= allowed && max_abs <= 1.5 * bound;
    CorrelationTest {
        max_lag: MAX_LAG,
        bound,
        max_abs,
        at_lag,
        outside_fraction: outside as f64 / count.max(1) as f64,
        passed,
    }
}

fn whiteness(e: &[f64]) -> CorrelationTest {
    let x = centred(e);
    let r0: f64 = x.iter().map(|v| v * v).sum();
    let values = (1..=MAX_LAG.min(x.len().saturating_sub(1))).map(|lag| {
        let r: f64 = x[lag..].iter().zip(&x).map(|(a, b)| a * b).sum();
        (lag as i64, if r0 > 0.0 { r / r0 } else { 0.0 })
    });
    verdict(values, x.len())
}

fn cross_correlation(e: &[f64], u: &[f64]) -> CorrelationTest {
    let (x, v) = (centred(e), centred(u));
    let norm = (x.iter().map(|a| a * a).sum::<f64>() * v.iter().map(|a| a * a).sum::<f64>()).sqrt();
    let n = x.len().min(v.len());
    let max = MAX_LAG.min(n.saturating_sub(1)) as i64;
    let values = (-max..=max).map(|lag| {
        // r(τ) = Σ e(k + τ) u(k): the residual after the input for τ > 0.
        let r: f64 = if lag >= 0 {
            x[lag as usize..n]
                .iter()
                .zip(&v[..n])
                .map(|(a, b)| a * b)
                .sum()
        } else {
            v[(-lag) as usize..n]
                .iter()
                .zip(&x[..n])
                .map(|(a, b)| a * b)
                .sum()
        };
        (lag, if norm > 0.0 { r / norm } else { 0.0 })
    });
    verdict(values, n)
}

/// One-sided Welch PSD of `x` (segments of `l` samples, Hann, 50 % overlap, means
/// removed), bins `k·f_s/l` for `k = 1..l/2 − 1`.
fn welch(x: &[f64], fs_hz: f64, l: usize) -> Vec<f64> {
    let hop = l / 2;
    let segments = if x.len() >= l {
        (x.len() - l) / hop + 1
    } else {
        0
    };
    let window: Vec<f64> = (0..l)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / l as f64).cos())
        .collect();
    let w2: f64 = window.iter().map(|w| w * w).sum();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(l);
    // Bins 1..l/2 − 1: DC is removed and Nyquist would need another scale.
    let mut psd = vec![0.0; l / 2 - 1];
    let mut buf = vec![Complex64::new(0.0, 0.0); l];
    for s in 0..segments {
        let seg = &x[s * hop..s * hop + l];
        let mean = seg.iter().sum::<f64>() / l as f64;
        for (b, (v, w)) in buf.iter_mut().zip(seg.iter().zip(&window)) {
            *b = Complex64::new((v - mean) * w, 0.0);
        }
        fft.process(&mut buf);
        for (k, p) in psd.iter_mut().enumerate() {
            *p += buf[k + 1].norm_sqr();
        }
    }
    let scale = 2.0 / (fs_hz * w2 * segments.max(1) as f64);
    psd.iter_mut().for_each(|p| *p *= scale);
    psd
}

fn bands(e: &[f64], u: &[f64], ts_s: f64, noise_rms: f64) -> Vec<Band> {
    let fs = 1.0 / ts_s;
    // Segments of a power of two, at most 8192 and at most a quarter of the record.
    let mut l = 8192usize;
    while l > 64 && l * 4 > e.len() {
        l /= 2;
    }
    if e.len() < 2 * l || l < 64 {
        return Vec::new();
    }
    let (pe, pu) = (welch(e, fs, l), welch(u, fs, l));
    let floor = 2.0 * noise_rms * noise_rms / fs;
    let df = fs / l as f64;
    let mut out = Vec::new();
    // Octaves of bins [2^j, 2^(j+1)), bin k at k·df (k = 1 is the first).
    let mut lo = 1usize;
    while lo <= pe.len() {
        let hi = (2 * lo).min(pe.len() + 1);
        let mean = |p: &[f64]| p[lo - 1..hi - 1].iter().sum::<f64>() / (hi - lo) as f64;
        let (re, ru) = (mean(&pe), mean(&pu));
        out.push(Band {
            // Edges half a bin either side of the band's first and last bins.
            band_hz: ((lo as f64 - 0.5) * df, (hi as f64 - 0.5) * df),
            residual_psd: re,
            input_psd: ru,
            ratio_to_noise: if floor > 0.0 {
                re / floor
            } else {
                f64::INFINITY
            },
        });
        lo = hi;
    }
    out
}

fn excess(bands: &[Band]) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    let mut prev_in = false;
    for b in bands {
        let hot = b.ratio_to_noise > EXCESS_RATIO;
        if hot {
            match out.last_mut() {
                Some(last) if prev_in => last.1 = b.band_hz.1,
                _ => out.push(b.band_hz),
            }
        }
        prev_in = hot;
    }
    out
}

/// The phases of the motion of `u`, from its rate smoothed over 5 ms: reversals
/// (within 10 ms of a change of direction), holds (rate under 2 % of its 99th
/// percentile), fast moves (over half of it), the rest.
pub(crate) fn motion_phases(u: &[f64], ts_s: f64) -> Vec<&'static str> {
    let n = u.len();
    if n < 3 {
        return vec!["other"; n];
    }
    let half = ((0.0025 / ts_s).round() as usize).max(1);
    // Rate from a centred difference across the smoothing span.
    let rate: Vec<f64> = (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(half), (k + half).min(n - 1));
            if b > a {
                (u[b] - u[a]) / ((b - a) as f64 * ts_s)
            } else {
                0.0
            }
        })
        .collect();
    let mut mags: Vec<f64> = rate.iter().map(|r| r.abs()).collect();
    let idx = ((mags.len() as f64 * 0.99) as usize).min(mags.len() - 1);
    let (_, p99, _) = mags.select_nth_unstable_by(idx, f64::total_cmp);
    let p99 = *p99;
    let near = ((0.010 / ts_s).round() as usize).max(1);
    let hold = 0.02 * p99;
    let mut phase: Vec<&'static str> = rate
        .iter()
        .map(|r| {
            if p99 <= 0.0 || r.abs() < hold {
                "hold"
            } else if r.abs() > 0.5 * p99 {
                "fast"
            } else {
                "other"
            }
        })
        .collect();
    // A reversal: the sign of the rate changes between moving samples.
    let mut last_sign = 0.0;
    for k in 0..n {
        if rate[k].abs() < hold {
            continue;
        }
        let s = rate[k].signum();
        if last_sign != 0.0 && s != last_sign {
            let (a, b) = (k.saturating_sub(near), (k + near).min(n - 1));
            for p in &mut phase[a..=b] {
                *p = "reversal";
            }
        }
        last_sign = s;
    }
    phase
}

fn motion(e: &[f64], u: &[f64], ts_s: f64) -> Vec<Motion> {
    let phase = motion_phases(u, ts_s);
    ["reversal", "hold", "fast", "other"]
        .iter()
        .map(|&name| {
            let (mut s, mut c) = (0.0, 0usize);
            for (x, p) in e.iter().zip(&phase) {
                if *p == name {
                    s += x * x;
                    c += 1;
                }
            }
            Motion {
                phase: name,
                fraction: c as f64 / e.len().max(1) as f64,
                rmse: if c > 0 { (s / c as f64).sqrt() } else { 0.0 },
            }
        })
        .collect()
}

fn slope(e: &[f64], ts_s: f64) -> f64 {
    let n = e.len() as f64;
    if e.len() < 2 {
        return 0.0;
    }
    let tm = (n - 1.0) / 2.0 * ts_s;
    let em = e.iter().sum::<f64>() / n;
    let (mut num, mut den) = (0.0, 0.0);
    for (k, x) in e.iter().enumerate() {
        let dt = k as f64 * ts_s - tm;
        num += dt * (x - em);
        den += dt * dt;
    }
    if den > 0.0 { num / den } else { 0.0 }
}

/// Windows (s) where the RMS of `e` over chunks of `chunk` samples exceeds twice the
/// chunks' median (adjacent chunks merged): where a residual stands out.
pub(crate) fn hot_windows(e: &[f64], ts_s: f64, chunk: usize) -> Vec<(f64, f64)> {
    let rms: Vec<f64> = e.chunks(chunk.max(1)).map(rms).collect();
    let mut sorted = rms.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
    windows_over(&rms, chunk, e.len(), ts_s, 2.0 * median)
}

/// Windows (s) where the RMS of `e` over chunks of `chunk` samples is at least half
/// its largest chunk's (adjacent chunks merged): where an effect acts most. Never
/// empty for a non-zero `e`, even when the effect acts everywhere alike.
pub(crate) fn largest_windows(e: &[f64], ts_s: f64, chunk: usize) -> Vec<(f64, f64)> {
    let rms: Vec<f64> = e.chunks(chunk.max(1)).map(rms).collect();
    let top = rms.iter().copied().fold(0.0, f64::max);
    if top <= 0.0 {
        return Vec::new();
    }
    // Just under half, so that chunks of exactly half the largest count.
    windows_over(&rms, chunk, e.len(), ts_s, 0.5 * top * (1.0 - 1e-12))
}

/// The merged windows (s) of the chunks whose RMS exceeds `level`.
fn windows_over(rms: &[f64], chunk: usize, n: usize, ts_s: f64, level: f64) -> Vec<(f64, f64)> {
    let chunk = chunk.max(1);
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (i, r) in rms.iter().enumerate() {
        if *r > level {
            let (a, b) = (i * chunk, ((i + 1) * chunk).min(n));
            let (t0, t1) = (a as f64 * ts_s, b as f64 * ts_s);
            match out.last_mut() {
                Some(last) if (last.1 - t0).abs() < 1e-12 => last.1 = t1,
                _ => out.push((t0, t1)),
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn white(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed | 1;
        (0..n)
            .map(|_| {
                // Sum of 4 uniforms: near-Gaussian, unit variance.
                (0..4)
                    .map(|_| {
                        s ^= s << 13;
                        s ^= s >> 7;
                        s ^= s << 17;
                        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
                    })
                    .sum::<f64>()
                    * 3f64.sqrt()
            })
            .collect()
    }

    #[test]
    fn white_noise_passes_and_a_filtered_one_fails_whiteness() {
        let e = white(40_000, 7);
        assert!(whiteness(&e).passed, "{:?}", whiteness(&e));
        // A first-order low-pass: strongly correlated at lag 1 (0.9).
        let mut s = 0.0;
        let f: Vec<f64> = e
            .iter()
            .map(|x| {
                s = 0.9 * s + x;
                s
            })
            .collect();
        let w = whiteness(&f);
        assert!(!w.passed && (w.max_abs - 0.9).abs() < 0.02, "{w:?}");
        assert_eq!(w.at_lag, 1);
    }

    #[test]
    fn a_residual_that_echoes_the_input_is_caught_at_its_lag() {
        let u = white(20_000, 3);
        let e: Vec<f64> = (0..u.len())
            .map(|k| if k >= 4 { 0.5 * u[k - 4] } else { 0.0 })
            .collect();
        let c = cross_correlation(&e, &u);
        assert!(!c.passed);
        assert_eq!(c.at_lag, 4);
    }

    #[test]
    fn the_psd_of_white_noise_is_its_floor_and_a_tone_marks_its_band() {
        // σ = 0.01 at 5 kHz: floor 2σ²/fs = 4e-8 per Hz, to within the estimate's scatter.
        let fs = 5000.0;
        let e: Vec<f64> = white(80_000, 11).iter().map(|x| 0.01 * x).collect();
        let b = bands(&e, &e, 1.0 / fs, 0.01);
        for band in &b[3..] {
            assert!((band.ratio_to_noise - 1.0).abs() < 0.15, "{band:?}");
        }
        assert!(excess(&b).is_empty());
        let tone: Vec<f64> = e
            .iter()
            .enumerate()
            .map(|(k, x)| x + 0.01 * (2.0 * std::f64::consts::PI * 300.0 * k as f64 / fs).sin())
            .collect();
        let hot = excess(&bands(&tone, &tone, 1.0 / fs, 0.01));
        assert_eq!(hot.len(), 1, "{hot:?}");
        assert!(hot[0].0 <= 300.0 && 300.0 <= hot[0].1, "{hot:?}");
    }

    #[test]
    fn a_triangle_has_reversals_at_its_corners_and_fast_ramps_between() {
        // 1 Hz triangle at 5 kHz, 2 s: corners every 0.5 s.
        let ts = 2e-4;
        let u: Vec<f64> = (0..10_000)
            .map(|k| {
                let p = (k as f64 * ts) % 1.0;
                if p < 0.5 { p } else { 1.0 - p }
            })
            .collect();
        let phase = motion_phases(&u, ts);
        // Corners at 0.5, 1.0 and 1.5 s (samples 2500, 5000, 7500), ramps between.
        assert_eq!(phase[1250], "fast");
        assert_eq!(phase[2500], "reversal");
        assert_eq!(phase[3750], "fast");
        assert_eq!(phase[5000], "reversal");
        let reversals = phase.iter().filter(|p| **p == "reversal").count();
        // Three corners, ± 10 ms (50 samples) each.
        assert!((250..=400).contains(&reversals), "{reversals}");
    }

    #[test]
    fn windows_find_a_burst_and_an_effect_that_acts_everywhere() {
        // 4 s at 1 kHz: a burst in 2.0-2.5 s over a small white floor.
        let mut e: Vec<f64> = white(4000, 5).iter().map(|x| 0.01 * x).collect();
        for v in &mut e[2000..2500] {
            *v += 1.0;
        }
        assert_eq!(hot_windows(&e, 1e-3, 250), vec![(2.0, 2.5)]);
        assert_eq!(largest_windows(&e, 1e-3, 250), vec![(2.0, 2.5)]);
        // The same level everywhere: nothing stands out, but it acts over the whole record.
        let flat = vec![0.3; 4000];
        assert!(hot_windows(&flat, 1e-3, 250).is_empty());
        assert_eq!(largest_windows(&flat, 1e-3, 250), vec![(0.0, 4.0)]);
        assert!(largest_windows(&[0.0; 100], 1e-3, 25).is_empty());
    }

    #[test]
    fn the_trend_of_a_ramp_is_its_slope() {
        let e: Vec<f64> = (0..5000).map(|k| 0.3 + 0.002 * k as f64 * 1e-3).collect();
        assert!((slope(&e, 1e-3) - 0.002).abs() < 1e-12);
    }
}
