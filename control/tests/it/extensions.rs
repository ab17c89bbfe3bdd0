//! Tests: the model extensions structural_mode, output_asymmetry, log_creep,
//! sensor_nonlinearity and cross_coupling, against closed forms and against a second
//! method written here (RK4 of the continuous systems, direct sums).

use control::hysteresis::PrandtlIshlinskii;
use control::model::extra::parse_extra_physics;
use control::model::{ExtensionSpec, Model, structural_mode_coefficients, structural_mode_zero};
use serde_json::json;
use std::f64::consts::PI;

/// A model at `fs` Hz on [0, 10] V with the given hysteresis, dynamics and extensions.
fn model(
    fs: f64,
    hysteresis: serde_json::Value,
    dynamics: serde_json::Value,
    extensions: serde_json::Value,
) -> Model {
    let text = json!({
        "format": "piezolab.model/1", "sample_rate_hz": fs,
        "input": {"unit": "V", "min": 0.0, "max": 10.0}, "output": {"unit": "um"},
        "hysteresis": hysteresis, "dynamics": dynamics, "extensions": extensions,
    })
    .to_string();
    Model::from_json(&text).unwrap()
}

/// `y = w`: a static unit gain.
fn unit_gain() -> serde_json::Value {
    json!({"kind": "discrete_state_space", "a": [[0.0]], "b": [0.0], "c": [0.0], "d": 1.0})
}

/// `y = 0`: no dynamics.
fn zero_dynamics() -> serde_json::Value {
    json!({"kind": "discrete_state_space", "a": [[0.0]], "b": [0.0], "c": [0.0], "d": 0.0})
}

fn table1() -> serde_json::Value {
    let h = PrandtlIshlinskii::ming2018_table1();
    json!({"kind": "prandtl_ishlinskii", "thresholds": h.thresholds(), "weights": h.weights()})
}

fn extra_error(base: &Model, text: &str) -> String {
    base.with_extra(&parse_extra_physics(text).unwrap())
        .unwrap_err()
        .to_string()
}

/// A continuous SISO system `num(s)/den(s)` (descending powers, proper) in the
/// phase-variable form, written here apart from the library: `z⁽ⁿ⁾ = u − Σ a_j z⁽ⁿ⁻ʲ⁾`,
/// `y = Σ β_j z⁽ⁿ⁻ʲ⁾ + b0 u` with `β_j = b_j − b0 a_j` (den made monic).
#[derive(Clone)]
struct Ccf {
    a: Vec<f64>,
    beta: Vec<f64>,
    d: f64,
}

impl Ccf {
    fn new(num: &[f64], den: &[f64]) -> Self {
        let n = den.len() - 1;
        let lead = den[0];
        let a: Vec<f64> = den[1..].iter().map(|v| v / lead).collect();
        let mut b = vec![0.0; n + 1 - num.len()];
        b.extend(num.iter().map(|v| v / lead));
        let beta = (0..n).map(|j| b[j + 1] - b[0] * a[j]).collect();
        Self { a, beta, d: b[0] }
    }

    /// `dx/dt`, with `x[i] = z⁽ⁱ⁾`.
    fn deriv(&self, x: &[f64], u: f64, dx: &mut [f64]) {
        let n = self.a.len();
        dx[..n - 1].copy_from_slice(&x[1..]);
        dx[n - 1] = u - (0..n).map(|j| self.a[j] * x[n - 1 - j]).sum::<f64>();
    }

    fn output(&self, x: &[f64], u: f64) -> f64 {
        let n = self.a.len();
        (0..n).map(|j| self.beta[j] * x[n - 1 - j]).sum::<f64>() + self.d * u
    }
}

/// A cascade of continuous systems driven by `u` held between samples, integrated by
/// RK4 with `sub` steps per sample and read at the sample instants. `held[i]`: the
/// input of stage `i + 1` is stage `i`'s output sampled at `kT` and held (as a
/// discrete chain of ZOH models sees it); otherwise the continuous signal.
fn cascade(stages: &[Ccf], held: &[bool], u: &[f64], ts: f64, sub: usize) -> Vec<f64> {
    let mut xs: Vec<Vec<f64>> = stages.iter().map(|s| vec![0.0; s.a.len()]).collect();
    let h = ts / sub as f64;
    let mut y = Vec::with_capacity(u.len());
    for &uk in u {
        // The inputs held over this sample: u(k) and the sampled outputs upstream.
        let mut held_in = vec![uk; stages.len()];
        let mut sig = uk;
        for (i, s) in stages.iter().enumerate() {
            held_in[i] = sig;
            sig = s.output(&xs[i], sig);
        }
        y.push(sig);
        // The derivative of the whole cascade at state `x`.
        let f = |x: &[Vec<f64>]| -> Vec<Vec<f64>> {
            let mut out = Vec::with_capacity(stages.len());
            let mut sig = uk;
            for (i, s) in stages.iter().enumerate() {
                let inp = if i > 0 && held[i - 1] {
                    held_in[i]
                } else {
                    sig
                };
                let mut dx = vec![0.0; s.a.len()];
                s.deriv(&x[i], inp, &mut dx);
                out.push(dx);
                sig = s.output(&x[i], inp);
            }
            out
        };
        let axpy = |x: &[Vec<f64>], k: &[Vec<f64>], c: f64| -> Vec<Vec<f64>> {
            x.iter()
                .zip(k)
                .map(|(xi, ki)| xi.iter().zip(ki).map(|(a, b)| a + c * b).collect())
                .collect()
        };
        for _ in 0..sub {
            let k1 = f(&xs);
            let k2 = f(&axpy(&xs, &k1, h / 2.0));
            let k3 = f(&axpy(&xs, &k2, h / 2.0));
            let k4 = f(&axpy(&xs, &k3, h));
            for i in 0..xs.len() {
                for j in 0..xs[i].len() {
                    xs[i][j] += h / 6.0 * (k1[i][j] + 2.0 * k2[i][j] + 2.0 * k3[i][j] + k4[i][j]);
                }
            }
        }
    }
    y
}

/// `M(s)` as num/den from its definition.
fn mode_tf(fp: f64, zp: f64, fz: f64, zz: f64) -> Ccf {
    let (wp, wz) = (2.0 * PI * fp, 2.0 * PI * fz);
    let k = wp * wp / (wz * wz);
    Ccf::new(
        &[k, k * 2.0 * zz * wz, k * wz * wz],
        &[1.0, 2.0 * zp * wp, wp * wp],
    )
}

fn structural(fp: f64, zp: f64, fz: f64, zz: f64) -> serde_json::Value {
    json!({"kind": "structural_mode", "freq_hz": fp, "zeta": zp, "zero_freq_hz": fz, "zero_zeta": zz})
}

/// A test input: a step, a ramp and a chirp-like sweep, piecewise.
fn wiggle(n: usize, fs: f64) -> Vec<f64> {
    (0..n)
        .map(|k| {
            let t = k as f64 / fs;
            if k < n / 4 {
                1.0
            } else {
                1.0 + 0.5 * (2.0 * PI * (200.0 + 4000.0 * t) * t).sin() + 0.3 * t
            }
        })
        .collect()
}

#[test]
fn a_structural_mode_is_its_continuous_transfer_function_at_the_sample_instants() {
    // ZOH is exact for an input held between samples: y(kT) of the discretised M is
    // the continuous M's output at kT (with its feedthrough (ωp/ωz)² u(k)). RK4 with
    // 160 steps per sample (ωp h ≈ 2.4e-3) is accurate to ~1e-11 here (with 40 steps
    // its own error reaches 1e-9).
    let fs = 20_000.0;
    let u = wiggle(4000, fs);
    for (fp, zp, fz, zz) in [
        (1200.0, 0.03, 800.0, 0.02),
        (1200.0, 0.03, 1500.0, -0.05),
        (500.0, 0.2, 3000.0, 0.5),
    ] {
        let m = model(
            fs,
            json!(null),
            unit_gain(),
            json!([structural(fp, zp, fz, zz)]),
        );
        let y = m.simulate(&u).unwrap();
        let exact = cascade(&[mode_tf(fp, zp, fz, zz)], &[], &u, 1.0 / fs, 160);
        for k in 0..u.len() {
            assert!(
                (y[k] - exact[k]).abs() <= 1e-9,
                "{fp} {fz} {zz}, k = {k}: {} vs {}",
                y[k],
                exact[k]
            );
        }
    }
}

#[test]
fn structural_modes_multiply_the_dynamics_and_each_other() {
    // Through G(s) = ωg²/(s² + 2·0.5 ωg s + ωg²) at 300 Hz (the model's own ZOH of it)
    // and two cascaded modes: the discrete chain is each part's ZOH in series, i.e.
    // the continuous parts with every intermediate output sampled and held. RK4 of
    // that chain agrees to rounding.
    let fs = 20_000.0;
    let wg = 2.0 * PI * 300.0;
    let g = json!({"kind": "continuous_transfer_function", "num": [wg * wg], "den": [1.0, wg, wg * wg]});
    let ext = json!([
        structural(1200.0, 0.03, 800.0, 0.02),
        structural(2500.0, 0.05, 2700.0, -0.1)
    ]);
    let m = model(fs, json!(null), g.clone(), ext);
    let u = wiggle(4000, fs);
    let y = m.simulate(&u).unwrap();
    let stages = [
        mode_tf(1200.0, 0.03, 800.0, 0.02),
        mode_tf(2500.0, 0.05, 2700.0, -0.1),
        Ccf::new(&[wg * wg], &[1.0, wg, wg * wg]),
    ];
    let chain = cascade(&stages, &[true, true], &u, 1.0 / fs, 160);
    for k in 0..u.len() {
        assert!(
            (y[k] - chain[k]).abs() <= 1e-9,
            "k = {k}: {} vs {}",
            y[k],
            chain[k]
        );
    }
    // Against the continuous G·M1·M2 (no intermediate hold), at 200 kHz: each hold
    // delays what the next part sees by T/2 on average, so the difference stays within
    // T·max|dy/dt| of the continuous output (two holds of T/2).
    let fs = 200_000.0;
    let m = model(
        fs,
        json!(null),
        g,
        json!([
            structural(1200.0, 0.03, 800.0, 0.02),
            structural(2500.0, 0.05, 2700.0, -0.1)
        ]),
    );
    let u = wiggle(40_000, fs);
    let y = m.simulate(&u).unwrap();
    let cont = cascade(&stages, &[false, false], &u, 1.0 / fs, 8);
    let slope = cont
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    let worst = y
        .iter()
        .zip(&cont)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst <= slope, "worst {worst}, bound {slope}");
    // And the step response settles at G(0)·M1(0)·M2(0) = 1.
    let settled = m.simulate(&vec![1.0; 100_000]).unwrap();
    assert!((settled[99_999] - 1.0).abs() <= 1e-9, "{}", settled[99_999]);
}

#[test]
fn a_structural_mode_has_unit_dc_gain_and_a_notch_below_a_peak() {
    let fs = 100_000.0;
    let (fp, zp, fz, zz) = (1000.0, 0.02, 600.0, 0.01);
    let m = model(
        fs,
        json!(null),
        unit_gain(),
        json!([structural(fp, zp, fz, zz)]),
    );
    // DC gain 1: the step response settles at 1 (decay 1/(ζp ωp) = 8 ms; 0.3 s).
    let y = m.simulate(&vec![1.0; 30_000]).unwrap();
    assert!((y[29_999] - 1.0).abs() <= 1e-10, "{}", y[29_999]);
    // The Bode magnitude from sine responses, against |M(jω)| of the definition. The
    // ZOH model's feedthrough (ωp/ωz)²·u(k) sees the sample itself while its states
    // see the held input, on average T/2 later: a phase slip of ωT/2 between the two
    // parts, so |Δ| ≤ ωT/2·((ωp/ωz)² + |M(jω)|) (about 4e-2 at 1 kHz).
    let closed = |f: f64| {
        let (wp, wz, w) = (2.0 * PI * fp, 2.0 * PI * fz, 2.0 * PI * f);
        let num = nalgebra::Complex::new(wz * wz - w * w, 2.0 * zz * wz * w);
        let den = nalgebra::Complex::new(wp * wp - w * w, 2.0 * zp * wp * w);
        (wp * wp / (wz * wz)) * (num / den).norm()
    };
    let grid: Vec<f64> = (0..=100).map(|i| 400.0 + 10.0 * i as f64).collect();
    let amps: Vec<f64> = grid
        .iter()
        .map(|&f| sine_amplitude(&m, f, 0.12, 10))
        .collect();
    let d = (fp / fz) * (fp / fz);
    for (f, a) in grid.iter().zip(&amps) {
        let bound = PI * f / fs * (d + closed(*f));
        assert!(
            (a - closed(*f)).abs() <= bound,
            "{f} Hz: {a} vs {}",
            closed(*f)
        );
    }
    let argmin = (0..grid.len())
        .min_by(|&i, &j| amps[i].total_cmp(&amps[j]))
        .unwrap();
    let argmax = (0..grid.len())
        .max_by(|&i, &j| amps[i].total_cmp(&amps[j]))
        .unwrap();
    // The anti-resonance: near 600 Hz, far below the DC gain, and before the peak.
    assert!(
        (grid[argmin] - fz).abs() <= 10.0,
        "notch at {}",
        grid[argmin]
    );
    assert!(amps[argmin] < 0.1, "notch depth {}", amps[argmin]);
    assert!(
        (grid[argmax] - fp).abs() <= 10.0,
        "peak at {}",
        grid[argmax]
    );
    assert!(amps[argmax] > 10.0 && grid[argmin] < grid[argmax]);
    assert!((sine_amplitude(&m, 5.0, 0.12, 2) - 1.0).abs() <= 1e-3);
}

/// Steady-state amplitude of the model's response to a unit sine at `f_hz`.
fn sine_amplitude(m: &Model, f_hz: f64, settle_s: f64, periods: usize) -> f64 {
    let fs = m.sample_rate_hz();
    let n_settle = (settle_s * fs) as usize;
    let n_fit = (periods as f64 * fs / f_hz).round() as usize;
    let u: Vec<f64> = (0..n_settle + n_fit)
        .map(|k| (2.0 * PI * f_hz * k as f64 / fs).sin())
        .collect();
    let y = m.simulate(&u).unwrap();
    let (mut ss, mut cc, mut sc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in n_settle..n_settle + n_fit {
        let (s, c) = (2.0 * PI * f_hz * k as f64 / fs).sin_cos();
        ss += s * s;
        cc += c * c;
        sc += s * c;
        ys += y[k] * s;
        yc += y[k] * c;
    }
    let det = ss * cc - sc * sc;
    ((ys * cc - yc * sc) / det).hypot((yc * ss - ys * sc) / det)
}

#[test]
fn structural_mode_coefficients_map_both_ways_and_the_response_is_linear_in_them() {
    let (fp, zp) = (1500.0, 0.04);
    for (fz, zz) in [(800.0, 0.02), (1500.0, 0.04), (2900.0, -0.3), (100.0, 0.9)] {
        let (c1, c2) = structural_mode_coefficients(fp, zp, fz, zz);
        let (fz2, zz2) = structural_mode_zero(fp, zp, c1, c2).unwrap();
        assert!(
            (fz2 - fz).abs() <= 1e-12 * fz && (zz2 - zz).abs() <= 1e-12,
            "{fz} {zz}"
        );
    }
    // A zero pair equal to the pole pair is no mode: c1 = c2 = 0.
    let (c1, c2) = structural_mode_coefficients(fp, zp, fp, zp);
    assert!(c1.abs() <= 1e-9 && c2.abs() <= 1e-15);
    // c2 = ωp²/ωz² − 1 and c1 = 2ζz ωp²/ωz − 2ζp ωp by hand for fz = fp/2.
    let wp = 2.0 * PI * fp;
    let (c1, c2) = structural_mode_coefficients(fp, zp, fp / 2.0, 0.1);
    assert!(
        (c2 - 3.0).abs() <= 1e-14 && (c1 - (2.0 * 0.1 * 2.0 * wp - 2.0 * zp * wp)).abs() <= 1e-9
    );
    // No zero pair: 1 + c2 <= 0, |ζz| >= 1, or not finite.
    assert_eq!(structural_mode_zero(fp, zp, 0.0, -1.0), None);
    assert_eq!(structural_mode_zero(fp, zp, 1e9, 0.0), None);
    assert_eq!(structural_mode_zero(fp, zp, f64::NAN, 0.0), None);
    assert_eq!(structural_mode_zero(0.0, zp, 0.0, 0.0), None);
    // y_M = w + c2·(s²/D)w + c1·(s/D)w: the change of the response is linear in
    // (c1, c2), so a residual is fitted by linear least squares.
    let fs = 20_000.0;
    let u = wiggle(2000, fs);
    let sim = |c1: f64, c2: f64| {
        let (fz, zz) = structural_mode_zero(fp, zp, c1, c2).unwrap();
        model(
            fs,
            json!(null),
            unit_gain(),
            json!([structural(fp, zp, fz, zz)]),
        )
        .simulate(&u)
        .unwrap()
    };
    let (a1, a2) = (2000.0, 0.5);
    let (b1, b2) = (-1500.0, 0.3);
    let ya = sim(a1, a2);
    let yb = sim(b1, b2);
    let yab = sim(0.4 * a1 + 0.6 * b1, 0.4 * a2 + 0.6 * b2);
    for k in 0..u.len() {
        let lin = 0.4 * (ya[k] - u[k]) + 0.6 * (yb[k] - u[k]) + u[k];
        assert!(
            (yab[k] - lin).abs() <= 1e-10,
            "k = {k}: {} vs {lin}",
            yab[k]
        );
    }
}

#[test]
fn structural_mode_ranges_are_checked() {
    let base = model(5000.0, json!(null), zero_dynamics(), json!([]));
    let cases = [
        (
            "structural_mode:freq_hz=2500,zeta=0.1,zero_freq_hz=100,zero_zeta=0",
            "field `extra[0].freq_hz`: 2500 is not allowed (allowed: 0 < freq_hz < sample_rate_hz / 2)",
        ),
        (
            "structural_mode:freq_hz=100,zeta=0,zero_freq_hz=100,zero_zeta=0",
            "field `extra[0].zeta`: 0 is not allowed (allowed: 0 < zeta < 1)",
        ),
        (
            "structural_mode:freq_hz=100,zeta=0.1,zero_freq_hz=0,zero_zeta=0",
            "field `extra[0].zero_freq_hz`: 0 is not allowed (allowed: 0 < zero_freq_hz < sample_rate_hz / 2)",
        ),
        (
            "structural_mode:freq_hz=100,zeta=0.1,zero_freq_hz=3000,zero_zeta=0",
            "field `extra[0].zero_freq_hz`: 3000",
        ),
        (
            "structural_mode:freq_hz=100,zeta=0.1,zero_freq_hz=50,zero_zeta=-1",
            "field `extra[0].zero_zeta`: -1 is not allowed (allowed: -1 < zero_zeta < 1)",
        ),
        (
            "structural_mode:freq_hz=100,zeta=0.1,zero_freq_hz=50,zero_zeta=1",
            "field `extra[0].zero_zeta`: 1 is not allowed",
        ),
    ];
    for (text, expect) in cases {
        let e = extra_error(&base, text);
        assert!(e.contains(expect), "{text}: expected `{expect}` in: {e}");
    }
    let five = ["structural_mode:freq_hz=100,zeta=0.1,zero_freq_hz=90,zero_zeta=0.1"; 5].join(";");
    assert!(
        extra_error(&base, &five)
            .contains("field `extra[4]`: a 5th structural mode is not allowed (allowed: at most 4")
    );
    let four = ["structural_mode:freq_hz=100,zeta=0.1,zero_freq_hz=90,zero_zeta=0.1"; 4].join(";");
    let m = base
        .with_extra(&parse_extra_physics(&four).unwrap())
        .unwrap();
    assert_eq!(m.extensions().structural_modes.len(), 4);
}

#[test]
fn the_output_asymmetry_shapes_the_hysteresis_output_before_the_delay() {
    // Table 1's P-I plus the input asymmetry, then w' = w + q (w − c)² + k (w − c)³,
    // delayed by 2 samples into a static unit gain: y(k) = w'(k − 2), 0 before.
    let ext = json!([
        {"kind": "input_delay", "samples": 2},
        {"kind": "output_asymmetry", "centre": 3.0, "quadratic": 0.02, "cubic": -0.004},
        {"kind": "asymmetric_hysteresis", "centre_v": 5.0, "quadratic": 0.01, "cubic": 0.001}
    ]);
    let m = model(5000.0, table1(), unit_gain(), ext);
    let u: Vec<f64> = (0..5000)
        .map(|k| 5.0 + 4.5 * (2.0 * PI * k as f64 / 2500.0).sin())
        .collect();
    let h = PrandtlIshlinskii::ming2018_table1().evaluate(&u);
    let y = m.simulate(&u).unwrap();
    assert_eq!(&y[..2], &[0.0, 0.0]);
    for k in 2..u.len() {
        let x = u[k - 2] - 5.0;
        let w = h[k - 2] + 0.01 * x * x + 0.001 * x * x * x;
        let d = w - 3.0;
        let expect = w + 0.02 * d * d - 0.004 * d * d * d;
        assert!((y[k] - expect).abs() <= 1e-12, "{k}: {} vs {expect}", y[k]);
    }
    // Only with a hysteresis, and at most one.
    let text = json!({
        "format": "piezolab.model/1", "sample_rate_hz": 1000.0,
        "input": {"unit": "V", "min": 0.0, "max": 10.0}, "output": {"unit": "um"},
        "hysteresis": null, "dynamics": unit_gain(),
        "extensions": [{"kind": "output_asymmetry", "centre": 0.0, "quadratic": 0.1, "cubic": 0.0}],
    })
    .to_string();
    let e = Model::from_json(&text).unwrap_err().to_string();
    assert!(
        e.contains("field `extensions[0]`")
            && e.contains("only in a model whose `hysteresis` is not null"),
        "{e}"
    );
    let e = extra_error(&m, "output_asymmetry:centre=0,quadratic=0,cubic=0");
    assert!(
        e.contains("field `extra[0]`: a second `output_asymmetry`"),
        "{e}"
    );
    let e = extra_error(
        &model(1000.0, table1(), unit_gain(), json!([])),
        "output_asymmetry:centre=0,quadratic=inf,cubic=0",
    );
    assert!(
        e.contains("field `extra[0].quadratic`: inf is not allowed (allowed: finite)"),
        "{e}"
    );
}

#[test]
fn log_creep_is_the_sum_of_its_log_spaced_exponentials() {
    // τ_i = τ_min (τ_max/τ_min)^(i/(n−1)), computed here as 10^(log10 τ_min + i Δ):
    // the step response is Σ g_i (1 − e^{−kT/τ_i}) at the sample instants, exactly.
    let fs = 1000.0;
    let gains = [0.02, 0.0, 0.01, 0.03, 0.005];
    let (lo, hi): (f64, f64) = (0.005, 40.0);
    let m = model(
        fs,
        json!(null),
        unit_gain(),
        json!([{"kind": "log_creep", "tau_min_s": lo, "tau_max_s": hi, "gains": gains}]),
    );
    let step = (hi.log10() - lo.log10()) / (gains.len() - 1) as f64;
    let taus: Vec<f64> = (0..gains.len())
        .map(|i| 10f64.powf(lo.log10() + i as f64 * step))
        .collect();
    let y = m.simulate(&vec![1.0; 60_000]).unwrap();
    for (k, yk) in y.iter().enumerate() {
        let t = k as f64 / fs;
        let exact = 1.0
            + gains
                .iter()
                .zip(&taus)
                .map(|(g, tau)| g * (1.0 - (-t / tau).exp()))
                .sum::<f64>();
        assert!((yk - exact).abs() <= 1e-12, "k = {k}: {yk} vs {exact}");
    }
    // One lag: τ = tau_min_s = tau_max_s, the same as a `creep` term.
    let one = model(
        fs,
        json!(null),
        unit_gain(),
        json!([{"kind": "log_creep", "tau_min_s": 0.3, "tau_max_s": 0.3, "gains": [0.05]}]),
    );
    let creep = model(
        fs,
        json!(null),
        unit_gain(),
        json!([{"kind": "creep", "tau_s": 0.3, "gain": 0.05}]),
    );
    let u: Vec<f64> = (0..3000).map(|k| (k as f64 * 0.003).sin()).collect();
    assert_eq!(one.simulate(&u).unwrap(), creep.simulate(&u).unwrap());
}

#[test]
fn equal_log_creep_gains_per_decade_give_a_logarithmic_step_response() {
    // 16 lags from 0.01 s to 1000 s, 3 per decade, each g = 0.01: over 0.1..10 s (a
    // decade inside either end) the step response is a·log10(t) + b with a = 3g,
    // since d/d(ln t) Σ g (1 − e^{−t/τ_i}) = Σ g (t/τ_i) e^{−t/τ_i} ≈ g/Δ for lags Δ
    // apart in ln τ, i.e. g·m per decade. The lags beyond the ends bend it by at most
    // about 1 % of a (the ripple of 3 per decade is ~1e-5 of a).
    let fs = 1000.0;
    let g = 0.01;
    let m = model(
        fs,
        json!(null),
        zero_dynamics(),
        json!([{"kind": "log_creep", "tau_min_s": 0.01, "tau_max_s": 1000.0, "gains": vec![g; 16]}]),
    );
    let y = m.simulate(&vec![1.0; 10_001]).unwrap();
    // Log-spaced samples over 0.1..10 s, and a least-squares line in log10 t.
    let ks: Vec<usize> = (0..=40)
        .map(|i| (100.0 * 10f64.powf(i as f64 / 20.0)).round() as usize)
        .collect();
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for &k in &ks {
        let x = (k as f64 / fs).log10();
        sx += x;
        sy += y[k];
        sxx += x * x;
        sxy += x * y[k];
    }
    let n = ks.len() as f64;
    let a = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    let b = (sy - a * sx) / n;
    assert!(
        (a - 3.0 * g).abs() <= 0.01 * 3.0 * g,
        "slope {a}, expected {}",
        3.0 * g
    );
    for &k in &ks {
        let fit = a * (k as f64 / fs).log10() + b;
        assert!(
            (y[k] - fit).abs() <= 0.01 * a,
            "t = {}: {} vs {fit}",
            k as f64 / fs,
            y[k]
        );
    }
}

#[test]
fn log_creep_ranges_are_checked() {
    let base = model(1000.0, json!(null), zero_dynamics(), json!([]));
    let cases = [
        (
            "log_creep:tau_min_s=0.001,tau_max_s=1,gains=0.1 0.1",
            "field `extra[0].tau_min_s`: 0.001 is not allowed (allowed: 0.005 <= tau_min_s <= tau_max_s <= 1000)",
        ),
        (
            "log_creep:tau_min_s=1,tau_max_s=0.5,gains=0.1 0.1",
            "field `extra[0].tau_max_s`: 0.5 is not allowed (allowed: 0.005 <= tau_min_s <= tau_max_s <= 1000)",
        ),
        (
            "log_creep:tau_min_s=1,tau_max_s=2000,gains=0.1 0.1",
            "field `extra[0].tau_max_s`: 2000",
        ),
        (
            "log_creep:tau_min_s=1,tau_max_s=10,gains=",
            "field `extra[0].gains`: 0 gains is not allowed (allowed: 1..=24 gains)",
        ),
        (
            "log_creep:tau_min_s=1,tau_max_s=10,gains=0.1",
            "field `extra[0].tau_max_s`: 10 is not allowed (allowed: equal to tau_min_s when `gains` has one entry)",
        ),
        (
            "log_creep:tau_min_s=1,tau_max_s=10,gains=0.1 -0.01",
            "field `extra[0].gains[1]`: -0.01 is not allowed (allowed: >= 0)",
        ),
        (
            "log_creep:tau_min_s=1,tau_max_s=10,gains=0.1 NaN",
            "field `extra[0].gains[1]`: NaN is not allowed (allowed: finite)",
        ),
        (
            "log_creep:tau_min_s=1,tau_max_s=10,gains=0 0;log_creep:tau_min_s=1,tau_max_s=10,gains=0 0",
            "field `extra[1]`: a second `log_creep`",
        ),
    ];
    for (text, expect) in cases {
        let e = extra_error(&base, text);
        assert!(e.contains(expect), "{text}: expected `{expect}` in: {e}");
    }
    let many = format!(
        "log_creep:tau_min_s=1,tau_max_s=10,gains={}",
        vec!["0.1"; 25].join(" ")
    );
    assert!(extra_error(&base, &many).contains("25 gains is not allowed (allowed: 1..=24 gains)"));
    let e = parse_extra_physics("log_creep:tau_min_s=1,tau_max_s=10,gains=0.1 x")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(
            "key `gains`: `0.1 x` is not allowed (allowed: decimal numbers separated by spaces)"
        ),
        "{e}"
    );
}

#[test]
fn the_sensor_nonlinearity_acts_after_the_gain_error_and_before_the_offset_and_drift() {
    // A first-order lag y_lin, then y' = 1.05 y_lin, y = y' + q (y' − c)² + k (y' − c)³
    // + offset + drift·t, against the lag written out here.
    let fs = 1000.0;
    let lag =
        json!({"kind": "discrete_state_space", "a": [[0.9]], "b": [0.1], "c": [1.0], "d": 0.0});
    let m = model(
        fs,
        json!(null),
        lag,
        json!([
            {"kind": "output_offset", "value": 0.3},
            {"kind": "sensor_nonlinearity", "centre": 2.0, "quadratic": 0.03, "cubic": -0.005},
            {"kind": "sensor_drift", "um_per_s": 0.1},
            {"kind": "gain_error", "factor": 1.05}
        ]),
    );
    let u: Vec<f64> = (0..2000)
        .map(|k| 5.0 + 4.0 * (k as f64 * 0.01).sin())
        .collect();
    let y = m.simulate(&u).unwrap();
    let mut x = 0.0;
    for k in 0..u.len() {
        let yp = 1.05 * x;
        let d = yp - 2.0;
        let expect = yp + 0.03 * d * d - 0.005 * d * d * d + 0.3 + 0.1 * k as f64 / fs;
        assert!((y[k] - expect).abs() <= 1e-12, "{k}: {} vs {expect}", y[k]);
        x = 0.9 * x + 0.1 * u[k];
    }
    let e = extra_error(&m, "sensor_nonlinearity:centre=0,quadratic=0,cubic=0");
    assert!(
        e.contains("field `extra[0]`: a second `sensor_nonlinearity`"),
        "{e}"
    );
    let e = extra_error(
        &model(fs, json!(null), unit_gain(), json!([])),
        "sensor_nonlinearity:centre=NaN,quadratic=0,cubic=0",
    );
    assert!(
        e.contains("field `extra[0].centre`: NaN is not allowed (allowed: finite)"),
        "{e}"
    );
}

#[test]
fn cross_coupling_adds_each_other_input_through_its_transfer_function() {
    // A lag on u; channel 1 through 20/(s + 40) (strictly proper), channel 2 through
    // (0.5 s + 30)/(s + 100) (biproper); gain_error 1.1 on their sum. ZOH is exact for
    // held inputs, so each path is its continuous response at the sample instants
    // (RK4 here, 50 steps per sample).
    let fs = 1000.0;
    let lag =
        json!({"kind": "discrete_state_space", "a": [[0.9]], "b": [0.1], "c": [1.0], "d": 0.0});
    let ext = json!([
        {"kind": "cross_coupling", "channel": 1, "num": [20.0], "den": [1.0, 40.0]},
        {"kind": "cross_coupling", "channel": 2, "num": [0.5, 30.0], "den": [1.0, 100.0]},
        {"kind": "gain_error", "factor": 1.1}
    ]);
    let m = model(fs, json!(null), lag.clone(), ext);
    let plain = model(
        fs,
        json!(null),
        lag,
        json!([{"kind": "gain_error", "factor": 1.1}]),
    );
    let n = 3000;
    let u: Vec<f64> = (0..n).map(|k| 2.0 + (k as f64 * 0.01).sin()).collect();
    let o1: Vec<f64> = (0..n)
        .map(|k| if k % 700 < 350 { 1.0 } else { -0.5 })
        .collect();
    let o2: Vec<f64> = (0..n).map(|k| (k as f64 * 0.037).cos()).collect();
    let y = m.simulate_with_inputs(&u, &[&o1, &o2]).unwrap();
    let base = plain.simulate(&u).unwrap();
    let p1 = cascade(&[Ccf::new(&[20.0], &[1.0, 40.0])], &[], &o1, 1.0 / fs, 50);
    let p2 = cascade(
        &[Ccf::new(&[0.5, 30.0], &[1.0, 100.0])],
        &[],
        &o2,
        1.0 / fs,
        50,
    );
    for k in 0..n {
        let expect = base[k] + 1.1 * (p1[k] + p2[k]);
        assert!(
            (y[k] - expect).abs() <= 1e-10,
            "k = {k}: {} vs {expect}",
            y[k]
        );
    }
    // simulate runs the other inputs at 0: the plain model's output.
    let at_zero = m.simulate(&u).unwrap();
    for k in 0..n {
        assert!((at_zero[k] - base[k]).abs() <= 1e-15, "{k}");
    }
    // The stage per sample gives the batch's bits; the loop's view reads the
    // biproper path's feedthrough one sample late, as it does the dynamics'.
    let mut stage = control::stage::SimulatedStage::new(&m);
    let mut looped = control::stage::SimulatedStage::new(&m);
    for k in 0..n {
        assert_eq!(
            stage.respond_with_inputs(u[k], &[o1[k], o2[k]]).to_bits(),
            y[k].to_bits()
        );
        use control::scenario::Plant;
        let read = looped.measure();
        if k > 0 {
            let late = y[k] - 1.1 * 0.5 * (o2[k] - o2[k - 1]);
            assert!((read - late).abs() <= 1e-12, "k = {k}: {read} vs {late}");
        }
        looped.apply_with_inputs(u[k], &[o1[k], o2[k]]);
    }
}

#[test]
fn cross_coupling_inputs_and_ranges_are_checked() {
    let fs = 1000.0;
    let m = model(
        fs,
        json!(null),
        unit_gain(),
        json!([{"kind": "cross_coupling", "channel": 2, "num": [1.0], "den": [0.01, 1.0]}]),
    );
    let u = [1.0; 10];
    let short = [0.0; 9];
    let ok = [0.0; 10];
    let e = m.simulate_with_inputs(&u, &[&ok]).unwrap_err().to_string();
    assert!(
        e.contains(
            "field `others`: 1 other input(s) for a cross_coupling of channel 2 is not allowed"
        ),
        "{e}"
    );
    let e = m
        .simulate_with_inputs(&u, &[&ok, &short])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("field `others[1]`: 9 samples for 10 of `u` is not allowed (allowed: as many samples as `u`)"),
        "{e}"
    );
    let bad = [0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let e = m
        .simulate_with_inputs(&u, &[&ok, &bad])
        .unwrap_err()
        .to_string();
    assert!(e.contains("field `others[1]`: sample 1 = NaN"), "{e}");
    assert_eq!(
        m.simulate_with_inputs(&u, &[&ok, &ok]).unwrap(),
        vec![1.0; 10]
    );
    let base = model(fs, json!(null), unit_gain(), json!([]));
    let cases = [
        (
            "cross_coupling:channel=0,num=1,den=1 1",
            "field `extra[0].channel`: 0 is not allowed (allowed: an integer >= 1",
        ),
        (
            "cross_coupling:channel=1,num=1 0 0,den=1 1",
            "in `extra[0]`: field `num`: degree 2 is not allowed",
        ),
        (
            "cross_coupling:channel=1,num=1,den=0",
            "in `extra[0]`: field `den`",
        ),
        (
            "cross_coupling:channel=1,num=,den=1",
            "in `extra[0]`: field `num`: no coefficients given",
        ),
    ];
    for (text, expect) in cases {
        let e = extra_error(&base, text);
        assert!(e.contains(expect), "{text}: expected `{expect}` in: {e}");
    }
    let nine = ["cross_coupling:channel=1,num=1,den=1 1"; 9].join(";");
    assert!(extra_error(&base, &nine).contains(
        "field `extra[8]`: a 9th cross_coupling path is not allowed (allowed: at most 8"
    ));
    let e = parse_extra_physics("cross_coupling:channel=-1,num=1,den=1")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("key `channel`: `-1` is not allowed (allowed: an integer >= 1)"),
        "{e}"
    );
}

#[test]
fn a_parallel_branch_alone_is_what_it_adds_to_the_whole_stage() {
    // The response of a branch to the linear part's input, times the gain error,
    // against the difference of two runs of the whole stage with and without it.
    let base = Model::from_json(include_str!("../../../examples/ming2018-stage.json"))
        .unwrap()
        .with_extra(&[
            ExtensionSpec::GainError { factor: 1.03 },
            ExtensionSpec::InputDelay { samples: 2 },
        ])
        .unwrap();
    let ts_s = 1.0 / base.sample_rate_hz();
    let u: Vec<f64> = (0..4000)
        .map(|k| 5.0 + 4.0 * (2.0 * std::f64::consts::PI * 3.0 * k as f64 * ts_s).sin())
        .collect();
    let w = base.linear_input(&u).unwrap();
    let y0 = base.simulate(&u).unwrap();
    for ext in [
        ExtensionSpec::Creep {
            tau_s: 0.3,
            gain: 0.02,
        },
        ExtensionSpec::UnmodeledResonance {
            freq_hz: 400.0,
            zeta: 0.05,
            gain: 0.01,
        },
        ExtensionSpec::LogCreep {
            tau_min_s: 0.01,
            tau_max_s: 1.0,
            gains: vec![0.01, 0.0, 0.02],
        },
    ] {
        let y1 = base
            .with_extra(std::slice::from_ref(&ext))
            .unwrap()
            .simulate(&u)
            .unwrap();
        let b = control::stage::parallel_branch_response(&ext, ts_s, &w).unwrap();
        for k in 0..u.len() {
            assert!(
                (y1[k] - y0[k] - 1.03 * b[k]).abs() < 1e-12,
                "{ext:?} at {k}: {} vs {}",
                y1[k] - y0[k],
                1.03 * b[k]
            );
        }
    }
}

#[test]
fn a_change_of_the_linear_input_alone_is_what_it_does_to_the_whole_stage() {
    // A structural mode and more input delay act on the linear part's input only: the
    // linear part's response to the changed input, times the gain error, against two
    // runs of the whole stage.
    let base = Model::from_json(include_str!("../../../examples/ming2018-stage.json"))
        .unwrap()
        .with_extra(&[
            ExtensionSpec::GainError { factor: 0.98 },
            ExtensionSpec::Creep {
                tau_s: 0.5,
                gain: 0.02,
            },
        ])
        .unwrap();
    let ts_s = 1.0 / base.sample_rate_hz();
    let u: Vec<f64> = (0..4000)
        .map(|k| 5.0 + 4.0 * (2.0 * std::f64::consts::PI * 7.0 * k as f64 * ts_s).sin())
        .collect();
    let w = base.linear_input(&u).unwrap();
    let y0 = base.simulate(&u).unwrap();
    let l0 = control::stage::linear_part_response(&base, &w);
    let mode = ExtensionSpec::StructuralMode {
        freq_hz: 700.0,
        zeta: 0.03,
        zero_freq_hz: 500.0,
        zero_zeta: 0.02,
    };
    let mw = control::stage::structural_mode_response(&mode, ts_s, &w).unwrap();
    let shifted: Vec<f64> = (0..w.len())
        .map(|k| if k >= 3 { w[k - 3] } else { 0.0 })
        .collect();
    for (ext, w_new) in [
        (mode, mw),
        (ExtensionSpec::InputDelay { samples: 3 }, shifted),
    ] {
        let y1 = base
            .with_extra(std::slice::from_ref(&ext))
            .unwrap()
            .simulate(&u)
            .unwrap();
        let l1 = control::stage::linear_part_response(&base, &w_new);
        for k in 0..u.len() {
            let fast = 0.98 * (l1[k] - l0[k]);
            assert!(
                (y1[k] - y0[k] - fast).abs() < 1e-9,
                "{ext:?} at {k}: {} vs {fast}",
                y1[k] - y0[k]
            );
        }
    }
}

/// A path given as a discrete state space runs as its recursion, written out here:
/// a damped rotation `x(k+1) = A x(k) + B u_c(k)`, `y_x = C x + D u_c`.
#[test]
fn a_state_space_coupling_path_is_its_recursion() {
    let fs = 1000.0;
    let (a, b, c, d) = ([[0.9, 0.2], [-0.2, 0.9]], [1.0, 0.5], [0.3, -0.1], 0.05);
    let m = model(
        fs,
        json!(null),
        unit_gain(),
        json!([{"kind": "cross_coupling_state_space", "channel": 1,
                "a": a, "b": b, "c": c, "d": d}]),
    );
    let u = wiggle(400, fs);
    let other: Vec<f64> = (0..400).map(|k| ((k * 7) % 11) as f64 - 5.0).collect();
    let got = m.simulate_with_inputs(&u, &[&other]).unwrap();
    let mut x = [0.0f64; 2];
    for k in 0..u.len() {
        let path = c[0] * x[0] + c[1] * x[1] + d * other[k];
        assert!((got[k] - (u[k] + path)).abs() < 1e-12, "sample {k}");
        x = [
            a[0][0] * x[0] + a[0][1] * x[1] + b[0] * other[k],
            a[1][0] * x[0] + a[1][1] * x[1] + b[1] * other[k],
        ];
    }
    // The inline form parses back to the same entry.
    let text = m.file().extensions[0].to_string();
    assert_eq!(
        text,
        "cross_coupling_state_space:channel=1,a=0.9 0.2/-0.2 0.9,b=1 0.5,c=0.3 -0.1,d=0.05"
    );
    assert_eq!(
        &text.parse::<ExtensionSpec>().unwrap(),
        &m.file().extensions[0]
    );
    // An unstable path, and a matrix of the wrong shape, are refused with the field.
    let base = model(fs, json!(null), unit_gain(), json!([]));
    let cases = [
        (
            "cross_coupling_state_space:channel=1,a=1.01,b=1,c=1,d=0",
            "field `extra[0].a`: a matrix with an eigenvalue on or outside the unit circle is not allowed (allowed: every eigenvalue strictly inside the unit circle",
        ),
        (
            "cross_coupling_state_space:channel=1,a=0.5 0/0 0.5,b=1,c=1 1,d=0",
            "in `extra[0]`:",
        ),
        (
            "cross_coupling_state_space:channel=0,a=0.5,b=1,c=1,d=0",
            "field `extra[0].channel`: 0 is not allowed",
        ),
    ];
    for (text, expect) in cases {
        let e = extra_error(&base, text);
        assert!(e.contains(expect), "{text}: expected `{expect}` in: {e}");
    }
}

/// The linear chain's frequency response against the DFT of the simulated impulse
/// response (a second method: the stage's own recursion, run in time): dynamics, a
/// mode, creep, a log-creep bank, a structural mode, a delay and a gain error. The
/// impulse response has decayed to below 1e-12 after 20 000 samples; observed
/// relative difference 7.6e-14, bound 1e-8. The chain's one state space runs as the
/// stage to 1e-12.
#[test]
fn the_linear_chain_response_is_the_transform_of_the_impulse_response() {
    let fs = 1000.0;
    let m = model(
        fs,
        json!(null),
        json!({"kind": "continuous_transfer_function", "num": [6.0e4], "den": [1.0, 120.0, 4.0e4]}),
        json!([
            {"kind": "unmodeled_resonance", "freq_hz": 80.0, "zeta": 0.05, "gain": 0.2},
            {"kind": "creep", "tau_s": 0.05, "gain": 0.1},
            {"kind": "log_creep", "tau_min_s": 0.01, "tau_max_s": 0.2, "gains": [0.02, 0.01, 0.03]},
            {"kind": "structural_mode", "freq_hz": 150.0, "zeta": 0.03, "zero_freq_hz": 120.0, "zero_zeta": 0.05},
            {"kind": "input_delay", "samples": 3},
            {"kind": "gain_error", "factor": 1.1}
        ]),
    );
    let n = 20_000;
    let mut u = vec![0.0; n];
    u[0] = 1.0;
    let h = m.simulate(&u).unwrap();
    assert!(h[n - 100..].iter().all(|v| v.abs() < 1e-12));
    let mut worst = 0.0f64;
    for f in [1.0, 10.0, 55.5, 80.0, 120.0, 150.0, 300.0, 499.0] {
        let w = -2.0 * PI * f / fs;
        let dft: nalgebra::Complex<f64> = h
            .iter()
            .enumerate()
            .map(|(k, v)| nalgebra::Complex::from_polar(*v, w * k as f64))
            .sum();
        let closed = control::stage::linear_chain_response(&m, f);
        worst = worst.max((dft - closed).norm() / closed.norm());
    }
    assert!(worst < 1e-8, "worst relative difference {worst}");
    // The chain as one state space (the controllers' internal model) runs as the
    // stage: 3 delay states, 2 of the structural mode, 2 of the dynamics, 2 of the
    // mode, 1 of the creep and 3 of the log creep.
    let ss = control::stage::linear_chain_ss(&m).unwrap();
    assert_eq!(ss.order(), 13);
    let run = ss.dlsim(&u);
    let far = run
        .iter()
        .zip(&h)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    let peak = h.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(
        far < 1e-12 * peak.max(1.0),
        "impulse responses differ by {far}"
    );
}
