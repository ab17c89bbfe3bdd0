//! An independent stage generator for concealed-effect tests, and its own tests
//! against closed forms.
//!
//! The mismatch finder's candidates are `control`'s model extensions; a recording
//! made by `Model::simulate` with one of them tests the finder on the very formulas it
//! fits. This generator shares no code with `control`'s simulation and its forms differ
//! on purpose:
//!
//! - hysteresis: a **symmetric** Prandtl-Ishlinskii, `w = Σ q_i z_i`, each play
//!   operator `z_i(k) = max(v(k) − r_i, min(v(k) + r_i, z_i(k−1)))` from a chosen
//!   state `z_i(−1)` (the model's operators are one-sided and start at rest), then an
//!   output envelope `w_e = w + a2 w² + a3 w³`;
//! - dynamics: **continuous time**, a main mode `k ω²/(s² + 2ζω s + ω²)` in series
//!   with pole-zero pairs `(ω_p²/ω_z²)(s² + 2ζ_z ω_z s + ω_z²)/(s² + 2ζ_p ω_p s + ω_p²)`
//!   (unit DC gain each), integrated by classical RK4 at [`SUBSTEPS`] (16) sub-steps
//!   per sample with the stage input held between samples (the model: ZOH-exact discrete
//!   state space, extra modes in parallel);
//! - a dead time in seconds (not whole samples), applied to the held stage input;
//! - **logarithmic creep** `a·Σ_j Δw_e(j)·log10(1 + (t − t_j − τ)/τ0)` superposed over
//!   every change of the stage input (the model: first-order lags);
//! - sensor drift `d1 t + d2 t²`, white Gaussian noise from ChaCha20
//!   (`rand_distr::Normal`), and a cross-coupling path: another channel's command
//!   through its own continuous second-order path.
//!
//! Before the recording the stage rests at its first sample: the dynamics, the delay
//! line and the coupling path start in equilibrium with sample 0's input, and creep
//! counts the changes from sample 0 on. `y(k)` is read at `t = k T_s`, before sample
//! k's input acts (as the model's `y(k) = C x(k)` for `D = 0`).

use std::f64::consts::PI;

use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, Normal};
use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;

/// RK4 sub-steps per sample, unless [`IndependentStage::substeps`] says otherwise.
pub const SUBSTEPS: usize = 16;

/// `gain · ω² / (s² + 2ζω s + ω²)`, `ω = 2π·freq_hz`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondOrder {
    /// Natural frequency, Hz.
    pub freq_hz: f64,
    /// Damping ratio, 0 < ζ < 1.
    pub zeta: f64,
    /// DC gain.
    pub gain: f64,
}

impl SecondOrder {
    fn omega(&self) -> f64 {
        2.0 * PI * self.freq_hz
    }

    /// Realised as `x0' = x1`, `x1' = ω²(gain·v − x0) − 2ζω x1`, output `x0`.
    fn deriv(&self, x: &[f64], v: f64, dx: &mut [f64]) {
        let w = self.omega();
        dx[0] = x[1];
        dx[1] = w * w * (self.gain * v - x[0]) - 2.0 * self.zeta * w * x[1];
    }

    fn rest(&self, v: f64, x: &mut [f64]) {
        x[0] = self.gain * v;
        x[1] = 0.0;
    }
}

/// A pair of complex zeros and a pair of complex poles in series with the main mode,
/// `(ω_p²/ω_z²)(s² + 2ζ_z ω_z s + ω_z²)/(s² + 2ζ_p ω_p s + ω_p²)`: unit gain at DC,
/// a resonance at the pole and an anti-resonance at the zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoleZero {
    /// Zero pair's natural frequency, Hz.
    pub zero_hz: f64,
    /// Zero pair's damping.
    pub zero_zeta: f64,
    /// Pole pair's natural frequency, Hz.
    pub pole_hz: f64,
    /// Pole pair's damping.
    pub pole_zeta: f64,
}

impl PoleZero {
    /// `(g, n1, n0, a1, a0)` of `g (s² + n1 s + n0)/(s² + a1 s + a0)`.
    fn coefficients(&self) -> (f64, f64, f64, f64, f64) {
        let (wz, wp) = (2.0 * PI * self.zero_hz, 2.0 * PI * self.pole_hz);
        (
            wp * wp / (wz * wz),
            2.0 * self.zero_zeta * wz,
            wz * wz,
            2.0 * self.pole_zeta * wp,
            wp * wp,
        )
    }

    /// Controllable canonical form `z0' = z1`, `z1' = −a0 z0 − a1 z1 + v`, output
    /// `g v + g (n0 − a0) z0 + g (n1 − a1) z1`; returns the output.
    fn deriv(&self, z: &[f64], v: f64, dz: &mut [f64]) -> f64 {
        let (_, _, _, a1, a0) = self.coefficients();
        dz[0] = z[1];
        dz[1] = -a0 * z[0] - a1 * z[1] + v;
        self.output(z, v)
    }

    fn output(&self, z: &[f64], v: f64) -> f64 {
        let (g, n1, n0, a1, a0) = self.coefficients();
        g * v + g * (n0 - a0) * z[0] + g * (n1 - a1) * z[1]
    }

    fn rest(&self, v: f64, z: &mut [f64]) -> f64 {
        let (_, _, _, _, a0) = self.coefficients();
        z[0] = v / a0;
        z[1] = 0.0;
        v
    }
}

/// The main mode and its pole-zero pairs in series: two states each.
#[derive(Debug, Clone, PartialEq)]
struct Chain {
    main: SecondOrder,
    sections: Vec<PoleZero>,
}

impl Chain {
    fn states(&self) -> usize {
        2 + 2 * self.sections.len()
    }

    /// `dx` for input `w`; returns the chain's output.
    fn deriv(&self, x: &[f64], w: f64, dx: &mut [f64]) -> f64 {
        self.main.deriv(&x[..2], w, &mut dx[..2]);
        let mut v = x[0];
        for (i, s) in self.sections.iter().enumerate() {
            let r = 2 + 2 * i..4 + 2 * i;
            v = s.deriv(&x[r.clone()], v, &mut dx[r]);
        }
        v
    }

    fn output(&self, x: &[f64]) -> f64 {
        let mut v = x[0];
        for (i, s) in self.sections.iter().enumerate() {
            v = s.output(&x[2 + 2 * i..4 + 2 * i], v);
        }
        v
    }

    fn rest(&self, w: f64) -> Vec<f64> {
        let mut x = vec![0.0; self.states()];
        self.main.rest(w, &mut x[..2]);
        let mut v = x[0];
        for (i, s) in self.sections.iter().enumerate() {
            v = s.rest(v, &mut x[2 + 2 * i..4 + 2 * i]);
        }
        x
    }
}

/// One classical RK4 step of `x' = f(x)` over `h` (the input held).
fn rk4(x: &mut [f64], h: f64, f: impl Fn(&[f64], &mut [f64])) {
    let n = x.len();
    let (mut k1, mut k2, mut k3, mut k4) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut tmp = vec![0.0; n];
    f(x, &mut k1);
    for i in 0..n {
        tmp[i] = x[i] + 0.5 * h * k1[i];
    }
    f(&tmp, &mut k2);
    for i in 0..n {
        tmp[i] = x[i] + 0.5 * h * k2[i];
    }
    f(&tmp, &mut k3);
    for i in 0..n {
        tmp[i] = x[i] + h * k3[i];
    }
    f(&tmp, &mut k4);
    for i in 0..n {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

/// `signal` (held between samples, `signal[0]` before the start) through `chain`,
/// read at every sample instant, the stage input switching `delay_substeps`
/// sub-steps after each sample instant.
fn integrate(
    chain: &Chain,
    signal: &[f64],
    ts_s: f64,
    substeps: usize,
    delay_substeps: usize,
) -> Vec<f64> {
    let h = ts_s / substeps as f64;
    let Some(&first) = signal.first() else {
        return Vec::new();
    };
    let mut x = chain.rest(first);
    let mut out = Vec::with_capacity(signal.len());
    for k in 0..signal.len() {
        out.push(chain.output(&x));
        for m in 0..substeps {
            // The sample whose value is at the stage during this sub-step.
            let w = match (k * substeps + m).checked_sub(delay_substeps) {
                Some(g) => signal[g / substeps],
                None => first,
            };
            rk4(&mut x, h, |x, dx| {
                chain.deriv(x, w, dx);
            });
        }
    }
    out
}

/// `Σ_j Δ_j kernel[k − j]` for `k < n`, by FFT (zero-padded: linear, not circular).
fn causal_convolution(delta: &[f64], kernel: &[f64]) -> Vec<f64> {
    let n = delta.len();
    let len = (2 * n).next_power_of_two();
    let mut planner = FftPlanner::new();
    let (fwd, inv) = (planner.plan_fft_forward(len), planner.plan_fft_inverse(len));
    let pad = |v: &[f64]| {
        let mut c: Vec<Complex64> = v.iter().map(|&x| Complex64::new(x, 0.0)).collect();
        c.resize(len, Complex64::new(0.0, 0.0));
        c
    };
    let (mut a, mut b) = (pad(delta), pad(kernel));
    fwd.process(&mut a);
    fwd.process(&mut b);
    for (x, y) in a.iter_mut().zip(&b) {
        *x *= y;
    }
    inv.process(&mut a);
    a[..n].iter().map(|c| c.re / len as f64).collect()
}

/// The generator: a builder of the stage's parts, then [`IndependentStage::generate`].
#[derive(Debug, Clone, PartialEq)]
pub struct IndependentStage {
    fs_hz: f64,
    substeps: usize,
    thresholds: Vec<f64>,
    weights: Vec<f64>,
    z0: Option<Vec<f64>>,
    chain: Chain,
    envelope: (f64, f64),
    log_creep: Option<(f64, f64)>,
    delay_s: f64,
    drift: (f64, f64),
    noise: Option<(f64, u64)>,
    coupling: Option<SecondOrder>,
}

impl IndependentStage {
    /// A stage sampled at `fs_hz` with no hysteresis (`w = u`) and a unit main mode
    /// at 1 kHz, ζ = 0.5; nothing else.
    pub fn new(fs_hz: f64) -> Self {
        Self {
            fs_hz,
            substeps: SUBSTEPS,
            thresholds: Vec::new(),
            weights: Vec::new(),
            z0: None,
            chain: Chain {
                main: SecondOrder {
                    freq_hz: 1000.0,
                    zeta: 0.5,
                    gain: 1.0,
                },
                sections: Vec::new(),
            },
            envelope: (0.0, 0.0),
            log_creep: None,
            delay_s: 0.0,
            drift: (0.0, 0.0),
            noise: None,
            coupling: None,
        }
    }

    /// RK4 sub-steps per sample (at least 1).
    pub fn substeps(mut self, n: usize) -> Self {
        self.substeps = n.max(1);
        self
    }

    /// A symmetric P-I of play operators with `thresholds` (≥ 0) and `weights`.
    pub fn pi(mut self, thresholds: &[f64], weights: &[f64]) -> Self {
        assert_eq!(thresholds.len(), weights.len());
        self.thresholds = thresholds.to_vec();
        self.weights = weights.to_vec();
        self
    }

    /// The operators' states before the first sample (default: all 0, the virgin state).
    pub fn initial_state(mut self, z0: &[f64]) -> Self {
        self.z0 = Some(z0.to_vec());
        self
    }

    /// The main mode `gain · ω²/(s² + 2ζω s + ω²)`.
    pub fn mode(mut self, freq_hz: f64, zeta: f64, gain: f64) -> Self {
        self.chain.main = SecondOrder {
            freq_hz,
            zeta,
            gain,
        };
        self
    }

    /// One more pole-zero pair in series with the main mode.
    pub fn pole_zero(mut self, pz: PoleZero) -> Self {
        self.chain.sections.push(pz);
        self
    }

    /// The envelope `w + a2 w² + a3 w³` on the P-I output.
    pub fn envelope(mut self, a2: f64, a3: f64) -> Self {
        self.envelope = (a2, a3);
        self
    }

    /// Logarithmic creep: `a` output units per unit of stage input per decade of
    /// time since each change, `τ0` s.
    pub fn log_creep(mut self, a: f64, tau0_s: f64) -> Self {
        self.log_creep = Some((a, tau0_s));
        self
    }

    /// A dead time between the command and the stage, s (rounded to a sub-step).
    pub fn delay(mut self, seconds: f64) -> Self {
        self.delay_s = seconds;
        self
    }

    /// Sensor drift `d1 t + d2 t²`.
    pub fn drift(mut self, d1_per_s: f64, d2_per_s2: f64) -> Self {
        self.drift = (d1_per_s, d2_per_s2);
        self
    }

    /// White Gaussian sensor noise of `rms`, from ChaCha20 seeded with `seed`.
    pub fn noise(mut self, rms: f64, seed: u64) -> Self {
        self.noise = Some((rms, seed));
        self
    }

    /// Another channel's command through `path` into this output.
    pub fn coupling(mut self, path: SecondOrder) -> Self {
        self.coupling = Some(path);
        self
    }

    /// The sampling period, s.
    pub fn ts_s(&self) -> f64 {
        1.0 / self.fs_hz
    }

    /// The P-I output for the command `u` (no envelope); `u` itself without a P-I.
    pub fn pi_output(&self, u: &[f64]) -> Vec<f64> {
        if self.thresholds.is_empty() {
            return u.to_vec();
        }
        let mut z = self
            .z0
            .clone()
            .unwrap_or_else(|| vec![0.0; self.thresholds.len()]);
        u.iter()
            .map(|&v| {
                z.iter_mut()
                    .zip(&self.thresholds)
                    .zip(&self.weights)
                    .map(|((z, r), q)| {
                        *z = (v - r).max((v + r).min(*z));
                        q * *z
                    })
                    .sum()
            })
            .collect()
    }

    /// The stage input: the P-I output through the envelope.
    pub fn stage_input(&self, u: &[f64]) -> Vec<f64> {
        let (a2, a3) = self.envelope;
        self.pi_output(u)
            .into_iter()
            .map(|w| w + a2 * w * w + a3 * w * w * w)
            .collect()
    }

    /// The recording of the command `u`, with `other` the coupled channel's command.
    pub fn generate(&self, u: &[f64], other: Option<&[f64]>) -> Vec<f64> {
        let ts = self.ts_s();
        let n = u.len();
        let w = self.stage_input(u);
        let s = self.substeps;
        let delay_substeps = (self.delay_s / ts * s as f64).round() as usize;
        let mut y = integrate(&self.chain, &w, ts, s, delay_substeps);
        if let Some((a, tau0)) = self.log_creep {
            let delay = delay_substeps as f64 * ts / s as f64;
            let mut delta = vec![0.0; n];
            for j in 1..n {
                delta[j] = w[j] - w[j - 1];
            }
            let kernel: Vec<f64> = (0..n)
                .map(|m| a * (1.0 + (m as f64 * ts - delay).max(0.0) / tau0).log10())
                .collect();
            for (y, c) in y.iter_mut().zip(causal_convolution(&delta, &kernel)) {
                *y += c;
            }
        }
        if let (Some(path), Some(other)) = (self.coupling, other) {
            assert_eq!(other.len(), n, "the coupled command's length");
            let chain = Chain {
                main: path,
                sections: Vec::new(),
            };
            for (y, c) in y.iter_mut().zip(integrate(&chain, other, ts, s, 0)) {
                *y += c;
            }
        }
        let (d1, d2) = self.drift;
        for (k, y) in y.iter_mut().enumerate() {
            let t = k as f64 * ts;
            *y += d1 * t + d2 * t * t;
        }
        if let Some((rms, seed)) = self.noise {
            let mut rng = ChaCha20Rng::seed_from_u64(seed);
            let normal = Normal::new(0.0, rms).expect("a finite, non-negative rms");
            for y in &mut y {
                *y += normal.sample(&mut rng);
            }
        }
        y
    }
}

/// Each of `levels` held for `hold_s`.
pub fn staircase(fs_hz: f64, levels: &[f64], hold_s: f64) -> Vec<f64> {
    let hold = (hold_s * fs_hz).round() as usize;
    levels
        .iter()
        .flat_map(|&l| std::iter::repeat_n(l, hold))
        .collect()
}

/// One triangle per amplitude, from `base` up to `base + amp` and back, `period_s`
/// each: nested loops from a common turning point, as P-I identification wants.
pub fn growing_triangles(fs_hz: f64, base: f64, amps: &[f64], period_s: f64) -> Vec<f64> {
    let n = (period_s * fs_hz).round() as usize;
    amps.iter()
        .flat_map(|&a| {
            (0..n).map(move |k| {
                let p = k as f64 / n as f64;
                base + a * (1.0 - (2.0 * p - 1.0).abs())
            })
        })
        .collect()
}

/// `offset + amp · sin(2π f t)` for `seconds`.
pub fn sine(fs_hz: f64, seconds: f64, offset: f64, amp: f64, freq_hz: f64) -> Vec<f64> {
    let n = (seconds * fs_hz).round() as usize;
    (0..n)
        .map(|k| offset + amp * (2.0 * PI * freq_hz * k as f64 / fs_hz).sin())
        .collect()
}

/// `offset + amp/m · Σ_i sin(2π f_i t + φ_i)` over the `m` frequencies, Schroeder
/// phases `φ_i = −π i (i − 1)/m + phase` (a low crest factor); peak at most `amp`.
pub fn multisine(
    fs_hz: f64,
    seconds: f64,
    offset: f64,
    amp: f64,
    freqs_hz: &[f64],
    phase: f64,
) -> Vec<f64> {
    let n = (seconds * fs_hz).round() as usize;
    let m = freqs_hz.len() as f64;
    (0..n)
        .map(|k| {
            let t = k as f64 / fs_hz;
            let s: f64 = freqs_hz
                .iter()
                .enumerate()
                .map(|(i, f)| {
                    let i = i as f64;
                    (2.0 * PI * f * t - PI * i * (i - 1.0) / m + phase).sin()
                })
                .sum();
            offset + amp * s / m
        })
        .collect()
}

// ---------------------------------------------------------------- its own tests

#[cfg(test)]
mod checks {
    use super::*;
    use rustfft::num_complex::Complex64 as Complex;

    const FS: f64 = 5000.0;

    /// The analytic step response of `gain · ω²/(s² + 2ζω s + ω²)`.
    fn second_order_step(p: SecondOrder, t: f64) -> f64 {
        let w = p.omega();
        let wd = w * (1.0 - p.zeta * p.zeta).sqrt();
        p.gain
            * (1.0
                - (-p.zeta * w * t).exp()
                    * ((wd * t).cos() + p.zeta / (1.0 - p.zeta * p.zeta).sqrt() * (wd * t).sin()))
    }

    /// A unit step at sample 1 (the stage rests at 0 before).
    fn unit_step(n: usize) -> Vec<f64> {
        (0..n).map(|k| if k == 0 { 0.0 } else { 1.0 }).collect()
    }

    #[test]
    fn rk4_step_response_of_the_main_mode_matches_the_closed_form() {
        // 800 Hz, ζ 0.05: lightly damped, 6.25 samples a period, the hardest for the
        // integrator among the modes the tests use (ωh = 0.063 at h = T_s/16). The
        // phase error of RK4 is (ωh)⁵/120 a step; at most 1/(ζω) of it accumulates
        // before the ring decays: 2·8e-9·320/e = 2e-6 of a step of 2 (measured 1.9e-6).
        let p = SecondOrder {
            freq_hz: 800.0,
            zeta: 0.05,
            gain: 2.0,
        };
        let worst_error = |substeps: usize| {
            let stage = IndependentStage::new(FS)
                .substeps(substeps)
                .mode(p.freq_hz, p.zeta, p.gain);
            let y = stage.generate(&unit_step(2000), None);
            assert_eq!(y[0], 0.0);
            assert_eq!(y[1], 0.0, "the step acts from sample 1 on");
            (1..y.len())
                .map(|k| (y[k] - second_order_step(p, (k - 1) as f64 / FS)).abs())
                .fold(0.0, f64::max)
        };
        let (e8, e16) = (worst_error(8), worst_error(SUBSTEPS));
        eprintln!("RK4 vs closed form: worst error {e16:e} (16 sub-steps), {e8:e} (8)");
        assert!(e16 < 3e-6, "{e16:e}");
        // Fourth order: halving the step divides the error by 2⁴ = 16.
        let order = (e8 / e16).log2();
        assert!((order - 4.0).abs() < 0.2, "order {order}");
    }

    /// The step response of `main · Π sections` by partial fractions: the residue
    /// `N(p)/Π_{q≠p}(p − q)` of `N(s)/(s·D(s))` at each simple pole `p`.
    fn chain_step_closed_form(main: SecondOrder, pz: PoleZero, t: f64) -> f64 {
        let pair = |f_hz: f64, zeta: f64| {
            let w = 2.0 * PI * f_hz;
            let wd = w * (1.0 - zeta * zeta).sqrt();
            [Complex::new(-zeta * w, wd), Complex::new(-zeta * w, -wd)]
        };
        let mut poles = vec![Complex::new(0.0, 0.0)];
        poles.extend(pair(main.freq_hz, main.zeta));
        poles.extend(pair(pz.pole_hz, pz.pole_zeta));
        let zeros = pair(pz.zero_hz, pz.zero_zeta);
        let (wm, wz, wp) = (main.omega(), 2.0 * PI * pz.zero_hz, 2.0 * PI * pz.pole_hz);
        let k = main.gain * wm * wm * wp * wp / (wz * wz);
        poles
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let num: Complex = zeros.iter().map(|z| p - z).product::<Complex>() * k;
                let den: Complex = poles
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, q)| p - q)
                    .product();
                num / den * (p * t).exp()
            })
            .sum::<Complex>()
            .re
    }

    #[test]
    fn a_pole_zero_pair_in_series_matches_its_partial_fraction_step_response() {
        let main = SecondOrder {
            freq_hz: 300.0,
            zeta: 0.3,
            gain: 1.5,
        };
        let pz = PoleZero {
            zero_hz: 1250.0,
            zero_zeta: 0.03,
            pole_hz: 1100.0,
            pole_zeta: 0.02,
        };
        let stage = IndependentStage::new(FS)
            .mode(main.freq_hz, main.zeta, main.gain)
            .pole_zero(pz);
        let y = stage.generate(&unit_step(4000), None);
        let worst = (1..y.len())
            .map(|k| (y[k] - chain_step_closed_form(main, pz, (k - 1) as f64 / FS)).abs())
            .fold(0.0, f64::max);
        eprintln!("RK4 chain vs partial fractions: worst error {worst:e} of a step of 1.5");
        assert!(worst < 1e-6, "{worst:e}");
        // Unit DC gain of the pair: the step settles at the main mode's gain.
        assert!((y[3999] - 1.5).abs() < 1e-9, "{}", y[3999]);
    }

    #[test]
    fn a_dead_time_shifts_the_step_response_by_that_time() {
        let p = SecondOrder {
            freq_hz: 500.0,
            zeta: 0.2,
            gain: 1.0,
        };
        let base = IndependentStage::new(FS).mode(p.freq_hz, p.zeta, p.gain);
        let u = unit_step(1000);
        // 2.5 samples = 40 sub-steps: the step reaches the stage at t = 3.5 T_s.
        let y = base.clone().delay(2.5 / FS).generate(&u, None);
        for (k, &v) in y.iter().enumerate() {
            let t = k as f64 / FS - 3.5 / FS;
            let want = if t > 0.0 {
                second_order_step(p, t)
            } else {
                0.0
            };
            assert!((v - want).abs() < 1e-6, "{k}: {v} vs {want}");
        }
        // Whole samples: the undelayed recording shifted, to rounding.
        let y0 = base.generate(&u, None);
        let y2 = base.delay(2.0 / FS).generate(&u, None);
        for k in 2..u.len() {
            assert!((y2[k] - y0[k - 2]).abs() < 1e-12, "{k}");
        }
    }

    #[test]
    fn the_symmetric_play_operators_give_the_hand_computed_loop() {
        // r = [0, 1], q = [1, 0.5], z(−1) = [0, 0.5]. Operator 2, z = max(v − 1,
        // min(v + 1, z)): 0.5, 1, 2, 2, 1.5, 1.5, 1 along v = 0, 2, 3, 1, 0.5, 2.5, 0.
        let stage = IndependentStage::new(FS)
            .pi(&[0.0, 1.0], &[1.0, 0.5])
            .initial_state(&[0.0, 0.5]);
        let u = [0.0, 2.0, 3.0, 1.0, 0.5, 2.5, 0.0];
        let w = stage.pi_output(&u);
        let want = [0.25, 2.5, 4.0, 2.0, 1.25, 3.25, 0.5];
        for (a, b) in w.iter().zip(want) {
            assert!((a - b).abs() < 1e-15, "{w:?}");
        }
        // The envelope on top: w + 0.1 w² − 0.01 w³.
        let e = stage.clone().envelope(0.1, -0.01).stage_input(&u);
        for (a, b) in e.iter().zip(want) {
            let f = b + 0.1 * b * b - 0.01 * b * b * b;
            assert!((a - f).abs() < 1e-14, "{e:?}");
        }
        // From the virgin state a loop between ±3 is centred: at v = 0 the branches
        // are at ±Σ q_i r_i = ±0.5, and they meet at ±(3 + 0.5·2) = ±4.
        let virgin = IndependentStage::new(FS).pi(&[0.0, 1.0], &[1.0, 0.5]);
        let cycle = [0.0, 3.0, 0.0, -3.0, 0.0, 3.0];
        assert_eq!(virgin.pi_output(&cycle), [0.0, 4.0, 0.5, -4.0, -0.5, 4.0]);
    }

    #[test]
    fn log_creep_rises_by_its_coefficient_per_decade() {
        // A step at sample 1 into a stage without hysteresis: the mode settles within
        // milliseconds, the creep a·log10(1 + t/τ0) keeps rising.
        let (a, tau0) = (0.02, 0.01);
        let stage = IndependentStage::new(FS)
            .mode(1000.0, 0.5, 1.0)
            .log_creep(a, tau0);
        let n = (20.0 * FS) as usize;
        let y = stage.generate(&unit_step(n), None);
        let at = |t: f64| y[(t * FS).round() as usize + 1];
        // Exactly the closed form once the mode has settled (0.05 s: e^{−157} left).
        for t in [0.05, 0.3, 1.0, 7.0, 19.0] {
            let want = 1.0 + a * (1.0 + t / tau0).log10();
            assert!((at(t) - want).abs() < 1e-9, "{t}: {} vs {want}", at(t));
        }
        // The slope per decade: a, up to τ0/t.
        let per_decade = at(10.0) - at(1.0);
        assert!((per_decade - a).abs() < a * 0.01, "{per_decade}");
    }

    #[test]
    fn noise_has_its_rms_and_drift_its_polynomial() {
        let n = 100_000;
        let zero = vec![0.0; n];
        let noisy = IndependentStage::new(FS).noise(0.01, 7);
        let y = noisy.generate(&zero, None);
        let rms = (y.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let mean = y.iter().sum::<f64>() / n as f64;
        // The sample RMS of N Gaussian draws has a relative spread of 1/√(2N) = 0.22 %.
        assert!((rms - 0.01).abs() < 0.01 * 0.01, "{rms}");
        assert!(mean.abs() < 4.0 * 0.01 / (n as f64).sqrt(), "{mean}");
        assert_eq!(y, noisy.generate(&zero, None), "the seed fixes the draws");
        assert_ne!(y, noisy.clone().noise(0.01, 8).generate(&zero, None));
        let drifting = IndependentStage::new(FS).drift(0.003, -1e-4);
        for (k, v) in drifting.generate(&zero, None).iter().enumerate() {
            let t = k as f64 / FS;
            assert!((v - (0.003 * t - 1e-4 * t * t)).abs() < 1e-15, "{k}");
        }
    }

    #[test]
    fn the_coupled_channel_acts_through_its_own_second_order_path() {
        let path = SecondOrder {
            freq_hz: 150.0,
            zeta: 0.4,
            gain: -0.08,
        };
        let stage = IndependentStage::new(FS).coupling(path);
        let n = 2000;
        let y = stage.generate(&vec![0.0; n], Some(&unit_step(n)));
        for k in 1..n {
            let want = second_order_step(path, (k - 1) as f64 / FS);
            assert!((y[k] - want).abs() < 1e-8, "{k}");
        }
        // Without the other channel's command the path is silent.
        assert!(
            stage
                .generate(&vec![0.0; n], None)
                .iter()
                .all(|v| *v == 0.0)
        );
    }

    #[test]
    fn the_input_signals_have_their_levels_lengths_and_peaks() {
        let s = staircase(FS, &[1.0, 3.0, 2.0], 0.1);
        assert_eq!(s.len(), 1500);
        assert_eq!((s[0], s[499], s[500], s[1499]), (1.0, 1.0, 3.0, 2.0));
        let t = growing_triangles(FS, 1.0, &[2.0, 4.0], 1.0);
        assert_eq!(t.len(), 10_000);
        assert_eq!((t[0], t[2500], t[5000], t[7500]), (1.0, 3.0, 1.0, 5.0));
        let v = sine(FS, 1.0, 5.0, 2.0, 10.0);
        assert_eq!(v.len(), 5000);
        assert!((v[125] - 7.0).abs() < 1e-12, "a quarter period is the peak");
        let m = multisine(FS, 2.0, 5.0, 3.0, &[1.0, 2.5, 7.0, 13.0], 0.4);
        assert_eq!(m.len(), 10_000);
        assert!(m.iter().all(|x| (x - 5.0).abs() <= 3.0));
        let mean = m.iter().sum::<f64>() / m.len() as f64;
        assert!(
            (mean - 5.0).abs() < 1e-3,
            "whole periods average out: {mean}"
        );
    }
}
