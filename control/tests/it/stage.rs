//! Tests: the simulated stage and its extensions, against closed forms.

use control::hysteresis::PrandtlIshlinskii;
use control::model::extra::parse_extra_physics;
use control::model::{
    DynamicsSpec, ExtensionSpec, HysteresisSpec, InputSpec, MODEL_FORMAT, Model, ModelFile,
    OutputSpec,
};
use control::plants::ming2018_repaired;
use control::scenario::{HammersteinPlant, Plant};
use control::stage::SimulatedStage;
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

/// `y = w`: a static unit gain, so the stage's output shows what reaches the dynamics.
fn unit_gain() -> serde_json::Value {
    json!({"kind": "discrete_state_space", "a": [[0.0]], "b": [0.0], "c": [0.0], "d": 1.0})
}

/// `y = 0`: no dynamics, so the output is the extensions' part alone.
fn zero_dynamics() -> serde_json::Value {
    json!({"kind": "discrete_state_space", "a": [[0.0]], "b": [0.0], "c": [0.0], "d": 0.0})
}

fn lag() -> serde_json::Value {
    json!({"kind": "discrete_state_space", "a": [[0.9]], "b": [0.1], "c": [1.0], "d": 0.0})
}

fn table1() -> serde_json::Value {
    let h = PrandtlIshlinskii::ming2018_table1();
    json!({"kind": "prandtl_ishlinskii", "thresholds": h.thresholds(), "weights": h.weights()})
}

fn run_respond(stage: &mut SimulatedStage, u: &[f64]) -> Vec<f64> {
    u.iter().map(|&v| stage.respond(v)).collect()
}

/// The closed loop's view: the reading before each command.
fn run_plant(stage: &mut SimulatedStage, u: &[f64]) -> Vec<f64> {
    u.iter()
        .map(|&v| {
            let y = stage.measure();
            stage.apply(v);
            y
        })
        .collect()
}

#[test]
fn creep_step_response_is_the_sum_of_exponentials_at_sample_instants() {
    let fs = 1000.0;
    let terms = [(0.5, 0.05), (5.0, 0.02), (60.0, -0.01)];
    let ext: Vec<_> = terms
        .iter()
        .map(|(tau_s, gain)| json!({"kind": "creep", "tau_s": tau_s, "gain": gain}))
        .collect();
    let m = model(fs, json!(null), unit_gain(), json!(ext));
    let n = 30_000;
    let y = m.simulate(&vec![1.0; n]).unwrap();
    for (k, yk) in y.iter().enumerate() {
        let t = k as f64 / fs;
        let exact = 1.0
            + terms
                .iter()
                .map(|(tau, g)| g * (1.0 - (-t / tau).exp()))
                .sum::<f64>();
        assert!((yk - exact).abs() <= 1e-12, "k = {k}: {yk} vs {exact}");
    }
    // Through 000's order-6 dynamics the creep adds the same exponentials (the
    // branches are in parallel): the difference to the plain model is the closed form.
    let dynamics = ming2018_repaired();
    let rows: Vec<Vec<f64>> = dynamics
        .a_flat()
        .chunks(dynamics.order())
        .map(<[f64]>::to_vec)
        .collect();
    let dyn_json = json!({"kind": "discrete_state_space", "a": rows, "b": dynamics.b_flat(),
                          "c": dynamics.c_flat(), "d": dynamics.d()});
    let plain = model(5000.0, json!(null), dyn_json.clone(), json!([]));
    let crept = model(
        5000.0,
        json!(null),
        dyn_json,
        json!([{"kind": "creep", "tau_s": 0.2, "gain": 0.03}]),
    );
    let (a, b) = (
        plain.simulate(&vec![2.0; 5000]).unwrap(),
        crept.simulate(&vec![2.0; 5000]).unwrap(),
    );
    for k in 0..5000 {
        let exact = 2.0 * 0.03 * (1.0 - (-(k as f64) / 5000.0 / 0.2).exp());
        assert!((b[k] - a[k] - exact).abs() <= 1e-12, "k = {k}");
    }
}

#[test]
fn resonance_step_response_is_the_continuous_one_at_sample_instants() {
    // ZOH is exact for a step: y(kT) = g (1 − e^{−ζωt}(cos ω_d t + ζ/√(1−ζ²) sin ω_d t)).
    let (fs, f_n, zeta, gain): (f64, f64, f64, f64) = (20_000.0, 1200.0, 0.03, 0.4);
    let m = model(
        fs,
        json!(null),
        zero_dynamics(),
        json!([{"kind": "unmodeled_resonance", "freq_hz": f_n, "zeta": zeta, "gain": gain}]),
    );
    let y = m.simulate(&vec![1.0; 4000]).unwrap();
    let w = 2.0 * PI * f_n;
    let wd = w * (1.0 - zeta * zeta).sqrt();
    for (k, yk) in y.iter().enumerate() {
        let t = k as f64 / fs;
        let exact = gain
            * (1.0
                - (-zeta * w * t).exp()
                    * ((wd * t).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * t).sin()));
        assert!((yk - exact).abs() <= 1e-12, "k = {k}: {yk} vs {exact}");
    }
}

/// Steady-state amplitude of the stage's response to a unit sine at `f_hz`.
fn sine_amplitude(m: &Model, f_hz: f64, settle_s: f64, periods: usize) -> f64 {
    let fs = m.sample_rate_hz();
    let n_settle = (settle_s * fs) as usize;
    let n_fit = (periods as f64 * fs / f_hz).round() as usize;
    let u: Vec<f64> = (0..n_settle + n_fit)
        .map(|k| (2.0 * PI * f_hz * k as f64 / fs).sin())
        .collect();
    let y = m.simulate(&u).unwrap();
    // Least squares on [sin, cos] over whole periods.
    let (mut ss, mut cc, mut sc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in n_settle..n_settle + n_fit {
        let ph = 2.0 * PI * f_hz * k as f64 / fs;
        let (s, c) = ph.sin_cos();
        ss += s * s;
        cc += c * c;
        sc += s * c;
        ys += y[k] * s;
        yc += y[k] * c;
    }
    let det = ss * cc - sc * sc;
    let a = (ys * cc - yc * sc) / det;
    let b = (yc * ss - ys * sc) / det;
    a.hypot(b)
}

#[test]
fn resonance_peak_is_at_the_damped_peak_frequency_with_the_damping_height() {
    // |G(jω)| of g ω_n²/(s² + 2ζω_n s + ω_n²) peaks at ω_n √(1 − 2ζ²) with height
    // g / (2ζ √(1 − ζ²)). At 100 kHz the ZOH-discretised mode differs from the
    // continuous one by about (ωT)²/24 ≈ 2e-4 in magnitude near 1 kHz.
    let (fs, f_n, zeta, gain): (f64, f64, f64, f64) = (100_000.0, 1000.0, 0.02, 0.5);
    let m = model(
        fs,
        json!(null),
        zero_dynamics(),
        json!([{"kind": "unmodeled_resonance", "freq_hz": f_n, "zeta": zeta, "gain": gain}]),
    );
    let f_peak = f_n * (1.0 - 2.0 * zeta * zeta).sqrt();
    let height = gain / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
    // The decay time 1/(ζω_n) is 8 ms; 0.12 s of settling leaves e^{-15}.
    let grid: Vec<f64> = (0..41).map(|i| 990.0 + 0.5 * i as f64).collect();
    let amps: Vec<f64> = grid
        .iter()
        .map(|&f| sine_amplitude(&m, f, 0.12, 20))
        .collect();
    let (i_max, a_max) =
        amps.iter().enumerate().fold(
            (0, 0.0),
            |best, (i, &a)| if a > best.1 { (i, a) } else { best },
        );
    assert!(
        (grid[i_max] - f_peak).abs() <= 1.0,
        "peak at {} Hz, expected {f_peak}",
        grid[i_max]
    );
    assert!(
        (a_max - height).abs() <= 2e-3 * height,
        "peak {a_max}, expected {height}"
    );
    // Far below the mode the gain is the DC gain.
    let dc = sine_amplitude(&m, 10.0, 0.12, 2);
    assert!((dc - gain).abs() <= 1e-3 * gain, "{dc}");
}

#[test]
fn slew_limit_is_never_exceeded_and_is_reached() {
    let fs = 10_000.0;
    let rate = 2000.0; // V/s: 0.2 V per sample
    let m = model(
        fs,
        json!(null),
        unit_gain(),
        json!([{"kind": "slew_rate_limit", "v_per_s": rate}]),
    );
    // Square wave 0 ↔ 10 V, 50 ms per level: 10 V takes 50 samples at the limit.
    let u: Vec<f64> = (0..4000)
        .map(|k| if (k / 500) % 2 == 0 { 10.0 } else { 0.0 })
        .collect();
    let y = m.simulate(&u).unwrap();
    let step = rate / fs;
    let mut prev = 0.0;
    let mut at_limit = 0;
    for (k, &v) in y.iter().enumerate() {
        let dv = (v - prev).abs();
        assert!(dv <= step * (1.0 + 1e-12), "k = {k}: |Δv| = {dv}");
        if (dv - step).abs() <= 1e-9 {
            at_limit += 1;
        }
        prev = v;
    }
    // Eight edges of 10 V at 0.2 V per sample.
    assert_eq!(at_limit, 8 * 50);
    // The level is reached 50 samples after each edge and then held exactly.
    assert!((y[49] - 10.0).abs() <= 1e-12 && y[50] == 10.0 && y[499] == 10.0);
    assert!(y[549].abs() <= 1e-12 && y[550] == 0.0);
    let mut stage = SimulatedStage::new(&m);
    stage.apply(10.0);
    assert!((stage.amplifier_output_v() - step).abs() <= 1e-15);
}

#[test]
fn saturation_clips_the_command() {
    let m = model(
        1000.0,
        json!(null),
        unit_gain(),
        json!([{"kind": "input_saturation", "min": 1.0, "max": 9.0}]),
    );
    let u: Vec<f64> = (0..1000)
        .map(|k| 5.0 + 7.0 * (k as f64 * 0.01).sin())
        .collect();
    let y = m.simulate(&u).unwrap();
    for (uk, yk) in u.iter().zip(&y) {
        assert_eq!(*yk, uk.clamp(1.0, 9.0));
    }
    assert!(y.contains(&1.0) && y.contains(&9.0));
}

#[test]
fn noise_has_its_rms_and_is_reproducible_per_seed() {
    let noisy = |seed: u64| {
        model(
            20_000.0,
            json!(null),
            zero_dynamics(),
            json!([{"kind": "sensor_noise", "rms": 0.01, "seed": seed}]),
        )
    };
    let n = 100_000;
    let zeros = vec![0.0; n];
    let a = noisy(7).simulate(&zeros).unwrap();
    let rms = (a.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
    assert!((rms - 0.01).abs() <= 0.03 * 0.01, "rms {rms}");
    let mean = a.iter().sum::<f64>() / n as f64;
    // The mean of 1e5 draws has a standard deviation of 0.01/√1e5 = 3.2e-5.
    assert!(mean.abs() <= 1.5e-4, "mean {mean}");
    // Lag-1 correlation of white noise: 0 within 5/√n.
    let c1 = a.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / (n as f64 * rms * rms);
    assert!(
        c1.abs() <= 5.0 / (n as f64).sqrt(),
        "lag-1 correlation {c1}"
    );
    let again = noisy(7).simulate(&zeros).unwrap();
    assert!(
        a.iter()
            .zip(&again)
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
    let other = noisy(8).simulate(&zeros).unwrap();
    assert!(a.iter().zip(&other).filter(|(x, y)| x == y).count() < 10);
    // A reset replays the same noise.
    let m = noisy(7);
    let mut stage = SimulatedStage::new(&m);
    let first = run_respond(&mut stage, &zeros[..1000]);
    stage.reset();
    assert_eq!(first, run_respond(&mut stage, &zeros[..1000]));
    assert_eq!(first, a[..1000]);
}

#[test]
fn drift_is_linear_in_time() {
    let fs = 2000.0;
    let m = model(
        fs,
        json!(null),
        lag(),
        json!([{"kind": "sensor_drift", "um_per_s": 0.3, "initial_um": -0.1},
               {"kind": "sensor_drift", "um_per_s": -0.05}]),
    );
    let y = m.simulate(&vec![0.0; 20_000]).unwrap();
    for (k, yk) in y.iter().enumerate() {
        let exact = -0.1 + 0.25 * k as f64 / fs;
        assert!((yk - exact).abs() <= 1e-12, "k = {k}: {yk} vs {exact}");
    }
}

#[test]
fn gain_error_offset_and_drift_act_on_the_output() {
    let u: Vec<f64> = (0..2000)
        .map(|k| 5.0 + 4.0 * (k as f64 * 0.003).sin())
        .collect();
    let plain = model(5000.0, table1(), lag(), json!([]))
        .simulate(&u)
        .unwrap();
    let m = model(
        5000.0,
        table1(),
        lag(),
        json!([{"kind": "gain_error", "factor": 1.1}, {"kind": "gain_error", "factor": 0.95},
               {"kind": "output_offset", "value": 0.5}]),
    );
    assert!((m.extensions().gain - 1.045).abs() <= 1e-15);
    for (a, b) in m.simulate(&u).unwrap().iter().zip(&plain) {
        assert!((a - (1.1 * 0.95 * b + 0.5)).abs() <= 1e-12);
    }
}

/// Every extension at once on 000's order-6 dynamics and Table 1's hysteresis.
fn everything() -> Model {
    let dynamics = ming2018_repaired();
    let rows: Vec<Vec<f64>> = dynamics
        .a_flat()
        .chunks(dynamics.order())
        .map(<[f64]>::to_vec)
        .collect();
    let base = model(
        5000.0,
        table1(),
        json!({"kind": "discrete_state_space", "a": rows, "b": dynamics.b_flat(),
               "c": dynamics.c_flat(), "d": dynamics.d()}),
        json!([]),
    );
    let extra = parse_extra_physics(
        "input_saturation:min=0.5,max=9.5;slew_rate_limit:v_per_s=2000;input_delay:samples=3;\
         unmodeled_resonance:freq_hz=800,zeta=0.05,gain=0.02;creep:tau_s=0.5,gain=0.05;\
         creep:tau_s=10,gain=0.02;gain_error:factor=1.03;output_offset:value=0.2;\
         sensor_drift:um_per_s=0.01,initial_um=0.1;sensor_noise:rms=0.001,seed=42",
    )
    .unwrap();
    base.with_extra(&extra).unwrap()
}

#[test]
fn the_loop_view_and_the_batch_view_give_the_same_bits() {
    // D = 0 for 000's dynamics, so the reading before command k is the model's y(k).
    let m = everything();
    assert_eq!(m.dynamics().d(), 0.0);
    let u: Vec<f64> = (0..5000)
        .map(|k| 5.0 + 5.5 * (k as f64 * 0.004).sin())
        .collect();
    let batch = m.simulate(&u).unwrap();
    let mut stage = SimulatedStage::new(&m);
    let looped = run_plant(&mut stage, &u);
    assert!(
        batch
            .iter()
            .zip(&looped)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    assert_eq!(stage.sample_index(), 5000);
    stage.reset();
    assert_eq!(run_plant(&mut stage, &u), looped);
}

#[test]
fn without_extensions_the_stage_is_the_hammerstein_plant_to_the_bit() {
    let dynamics = ming2018_repaired();
    let h = PrandtlIshlinskii::ming2018_table1();
    let rows: Vec<Vec<f64>> = dynamics
        .a_flat()
        .chunks(dynamics.order())
        .map(<[f64]>::to_vec)
        .collect();
    // Built from the values themselves, not from text, so both hold the same bits.
    let m = Model::new(ModelFile {
        format: MODEL_FORMAT.into(),
        sample_rate_hz: 5000.0,
        input: InputSpec {
            unit: "V".into(),
            min: 0.0,
            max: 10.0,
        },
        output: OutputSpec { unit: "V".into() },
        hysteresis: Some(HysteresisSpec::PrandtlIshlinskii {
            thresholds: h.thresholds().to_vec(),
            weights: h.weights().to_vec(),
        }),
        dynamics: DynamicsSpec::DiscreteStateSpace {
            a: rows,
            b: dynamics.b_flat().to_vec(),
            c: dynamics.c_flat().to_vec(),
            d: dynamics.d(),
        },
        extensions: vec![],
    })
    .unwrap();
    assert!(m.extensions().is_empty());
    let mut plant = HammersteinPlant::new(Some(h), dynamics);
    let mut stage = SimulatedStage::new(&m);
    for k in 0..3000 {
        let u = 5.0 + 4.0 * (k as f64 * 0.01).sin();
        assert_eq!(plant.measure().to_bits(), stage.measure().to_bits(), "{k}");
        plant.apply(u);
        stage.apply(u);
    }
}

#[test]
fn a_biproper_model_reads_its_feedthrough_one_sample_late_in_the_loop() {
    // y(k) = 0.5 x(k) + 2 w(k): the loop's reading has 2 w(k−1), the model's 2 w(k).
    let m = model(
        1000.0,
        json!(null),
        json!({"kind": "discrete_state_space", "a": [[0.5]], "b": [1.0], "c": [0.5], "d": 2.0}),
        json!([]),
    );
    let u = [1.0, 3.0, -2.0, 4.0];
    let mut a = SimulatedStage::new(&m);
    let mut b = SimulatedStage::new(&m);
    let mut x = 0.0;
    let mut w_prev = 0.0;
    for &uk in &u {
        assert_eq!(b.measure(), 0.5 * x + 2.0 * w_prev);
        assert_eq!(a.respond(uk), 0.5 * x + 2.0 * uk);
        b.apply(uk);
        x = 0.5 * x + uk;
        w_prev = uk;
    }
}

#[test]
fn non_finite_commands_hold_the_amplifier() {
    let m = model(1000.0, json!(null), unit_gain(), json!([]));
    let mut s = SimulatedStage::new(&m);
    assert_eq!(s.respond(3.0), 3.0);
    assert_eq!(s.respond(f64::NAN), 3.0);
    assert_eq!(s.respond(f64::INFINITY), 3.0);
    assert_eq!(s.respond(4.0), 4.0);
}

fn extra_error(base: &Model, text: &str) -> String {
    base.with_extra(&parse_extra_physics(text).unwrap())
        .unwrap_err()
        .to_string()
}

#[test]
fn out_of_range_extra_physics_names_the_field_and_the_range() {
    let base = model(
        5000.0,
        json!(null),
        lag(),
        json!([{"kind": "sensor_noise", "rms": 0.1, "seed": 1}]),
    );
    let cases = [
        (
            "creep:tau_s=0.004,gain=1",
            "field `extra[0].tau_s`: 0.004 is not allowed (allowed: 0.005..=1000)",
        ),
        (
            "creep:tau_s=1,gain=1;creep:tau_s=1001,gain=1",
            "field `extra[1].tau_s`: 1001",
        ),
        (
            "unmodeled_resonance:freq_hz=2500,zeta=0.1,gain=1",
            "field `extra[0].freq_hz`: 2500 is not allowed (allowed: 0 < freq_hz < sample_rate_hz / 2)",
        ),
        (
            "unmodeled_resonance:freq_hz=100,zeta=1,gain=1",
            "field `extra[0].zeta`: 1 is not allowed (allowed: 0 < zeta < 1)",
        ),
        (
            "unmodeled_resonance:freq_hz=100,zeta=0.1,gain=inf",
            "field `extra[0].gain`: inf",
        ),
        (
            "input_saturation:min=-1,max=5",
            "field `extra[0].min`: -1 is not allowed (allowed: input.min <= min < input.max)",
        ),
        (
            "input_saturation:min=1,max=11",
            "field `extra[0].max`: 11 is not allowed (allowed: min < max <= input.max)",
        ),
        (
            "slew_rate_limit:v_per_s=0",
            "field `extra[0].v_per_s`: 0 is not allowed (allowed: finite and > 0)",
        ),
        (
            "slew_rate_limit:v_per_s=1;slew_rate_limit:v_per_s=2",
            "field `extra[1]`: a second `slew_rate_limit` is not allowed",
        ),
        (
            "sensor_noise:rms=0.1,seed=2",
            "field `extra[0]`: a second `sensor_noise`",
        ),
        (
            "sensor_noise:rms=-1,seed=2",
            "field `extra[0].rms`: -1 is not allowed (allowed: finite and >= 0)",
        ),
        (
            "gain_error:factor=0",
            "field `extra[0].factor`: 0 is not allowed (allowed: finite and > 0)",
        ),
        (
            "sensor_drift:um_per_s=NaN",
            "field `extra[0].um_per_s`: NaN is not allowed (allowed: finite)",
        ),
        (
            "input_delay:samples=15000;input_delay:samples=6000",
            "field `extra[1].samples`: 21000 samples of input delay in all",
        ),
    ];
    for (text, expect) in cases {
        let e = extra_error(&base, text);
        assert!(e.contains(expect), "{text}: expected `{expect}` in: {e}");
    }
    let nine: Vec<ExtensionSpec> = (0..9)
        .map(|i| ExtensionSpec::Creep {
            tau_s: 1.0 + i as f64,
            gain: 0.01,
        })
        .collect();
    assert!(
        base.with_extra(&nine)
            .unwrap_err()
            .to_string()
            .contains("field `extra[8]`: a 9th creep term is not allowed (allowed: at most 8")
    );
    // The true stage keeps the model's entries and appends the extra ones.
    let t = base
        .with_extra(&parse_extra_physics("creep:tau_s=1,gain=0.1").unwrap())
        .unwrap();
    assert_eq!(t.file().extensions.len(), 2);
    assert_eq!(t.extensions().creep.len(), 1);
    assert!(t.extensions().noise.is_some());
    let back = Model::from_json(&t.to_json()).unwrap();
    assert_eq!(back, t);
}

#[test]
fn rate_dependent_play_lags_a_ramp_by_its_threshold_plus_the_widening() {
    // One play of threshold 0.5 V, weight 1, a static unit gain: on a ramp of ρ V/s
    // the output settles at u − (0.5 + rate_s·ρ); at rest (first sample) and for
    // rate_s = 0 it is the classical play's u − 0.5.
    let h = json!({"kind": "prandtl_ishlinskii", "thresholds": [0.5], "weights": [1.0]});
    let (fs, rho, rate_s) = (1000.0, 20.0, 0.01);
    let u: Vec<f64> = (0..200).map(|k| rho * k as f64 / fs).collect();
    let plain = model(fs, h.clone(), unit_gain(), json!([]));
    let fast = model(
        fs,
        h,
        unit_gain(),
        json!([{"kind": "rate_dependent_hysteresis", "rate_s": rate_s}]),
    );
    let (y0, y1) = (plain.simulate(&u).unwrap(), fast.simulate(&u).unwrap());
    for k in 100..200 {
        assert!((y0[k] - (u[k] - 0.5)).abs() < 1e-12, "{k}");
        assert!((y1[k] - (u[k] - 0.5 - rate_s * rho)).abs() < 1e-12, "{k}");
    }
    // A model without hysteresis cannot carry it.
    let text = json!({
        "format": "piezolab.model/1", "sample_rate_hz": fs,
        "input": {"unit": "V", "min": 0.0, "max": 10.0}, "output": {"unit": "um"},
        "hysteresis": null, "dynamics": unit_gain(),
        "extensions": [{"kind": "rate_dependent_hysteresis", "rate_s": 0.01}],
    })
    .to_string();
    let e = Model::from_json(&text).unwrap_err().to_string();
    assert!(
        e.contains("extensions[0]") && e.contains("hysteresis"),
        "{e}"
    );
}

#[test]
fn the_asymmetry_polynomial_adds_to_the_hysteresis_output() {
    // Table 1's P-I, a static unit gain: y = H[v] + q (v − c)² + k (v − c)³ exactly.
    let ext = json!([{"kind": "asymmetric_hysteresis", "centre_v": 5.0, "quadratic": 0.01, "cubic": -0.002}]);
    let m = model(5000.0, table1(), unit_gain(), ext);
    let u: Vec<f64> = (0..5000)
        .map(|k| 5.0 + 4.0 * (2.0 * PI * k as f64 / 5000.0).sin())
        .collect();
    let h = PrandtlIshlinskii::ming2018_table1().evaluate(&u);
    let y = m.simulate(&u).unwrap();
    for k in 0..u.len() {
        let x = u[k] - 5.0;
        let expect = h[k] + 0.01 * x * x - 0.002 * x * x * x;
        assert!((y[k] - expect).abs() < 1e-12, "{k}: {} vs {expect}", y[k]);
    }
    // The inline form of the command line reads both kinds.
    let extra = parse_extra_physics(
        "rate_dependent_hysteresis:rate_s=0.001;asymmetric_hysteresis:centre_v=5,quadratic=0.01,cubic=0",
    )
    .unwrap();
    assert_eq!(
        extra[0],
        ExtensionSpec::RateDependentHysteresis { rate_s: 0.001 }
    );
    assert!(m.with_extra(&extra[..1]).is_ok());
    // At most one of each.
    let e = m.with_extra(&extra[1..]).unwrap_err().to_string();
    assert!(e.contains("extra[0]") && e.contains("at most one"), "{e}");
}

/// 000's order-6 dynamics as a model-file object.
fn ming_dynamics() -> serde_json::Value {
    let dynamics = ming2018_repaired();
    let rows: Vec<Vec<f64>> = dynamics
        .a_flat()
        .chunks(dynamics.order())
        .map(<[f64]>::to_vec)
        .collect();
    json!({"kind": "discrete_state_space", "a": rows, "b": dynamics.b_flat(),
           "c": dynamics.c_flat(), "d": dynamics.d()})
}

#[test]
fn a_rest_at_rest_v_gives_a_constant_output_from_sample_0() {
    // Table 1's P-I with the asymmetry, 000's dynamics, a mode, two creep terms, an
    // input delay, a slew limit, the rate term and a structural mode (DC gain 1): at
    // rest every part of the output is its DC gain times the hysteresis output at rest,
    // w_rest = S(Σ q_i·rest_v + quadratic·(rest_v − c)² + cubic·(rest_v − c)³) with S
    // the output asymmetry.
    let rest_v = 6.5;
    let ext = json!([
        {"kind": "asymmetric_hysteresis", "centre_v": 5.0, "quadratic": 0.01, "cubic": -0.002},
        {"kind": "unmodeled_resonance", "freq_hz": 800.0, "zeta": 0.05, "gain": 0.02},
        {"kind": "creep", "tau_s": 0.5, "gain": 0.05},
        {"kind": "creep", "tau_s": 20.0, "gain": -0.01},
        {"kind": "input_delay", "samples": 4},
        {"kind": "slew_rate_limit", "v_per_s": 2000.0},
        {"kind": "rate_dependent_hysteresis", "rate_s": 0.001},
        {"kind": "gain_error", "factor": 1.03},
        {"kind": "output_offset", "value": 0.2},
        {"kind": "structural_mode", "freq_hz": 900.0, "zeta": 0.04, "zero_freq_hz": 700.0, "zero_zeta": -0.02},
        {"kind": "output_asymmetry", "centre": 4.0, "quadratic": 0.01, "cubic": 0.002},
        {"kind": "initial_hysteresis_state", "rest_v": rest_v}
    ]);
    let m = model(5000.0, table1(), ming_dynamics(), ext);
    let q_sum: f64 = PrandtlIshlinskii::ming2018_table1().weights().iter().sum();
    let x = rest_v - 5.0;
    let w_asym = q_sum * rest_v + 0.01 * x * x - 0.002 * x * x * x;
    // Then the output asymmetry: w + 0.01 (w − 4)² + 0.002 (w − 4)³.
    let w_rest = w_asym + 0.01 * (w_asym - 4.0).powi(2) + 0.002 * (w_asym - 4.0).powi(3);
    let g1 = ming2018_repaired().dc_gain().unwrap();
    let expect = 1.03 * (g1 + 0.02 + 0.05 - 0.01) * w_rest + 0.2;
    let y = m.simulate(&vec![rest_v; 20_000]).unwrap();
    for (k, yk) in y.iter().enumerate() {
        assert!(
            (yk - expect).abs() <= 1e-11 * expect.abs(),
            "k = {k}: {yk} vs {expect}"
        );
    }
    // The loop's view reads the same from the first sample, and a reset returns there.
    let mut stage = SimulatedStage::new(&m);
    let looped = run_plant(&mut stage, &[rest_v, rest_v, 3.0, 7.0, 2.0]);
    assert!((looped[0] - expect).abs() <= 1e-11 * expect);
    stage.reset();
    assert_eq!(
        run_plant(&mut stage, &[rest_v, rest_v, 3.0, 7.0, 2.0]),
        looped
    );
    // The slew limit starts from rest_v: 6.5, 6.5, 6.1, 6.5, 6.1 (0.4 V per sample).
    assert!((stage.amplifier_output_v() - 6.1).abs() <= 1e-12);
}

#[test]
fn a_rest_at_rest_v_is_the_plain_model_after_coming_down_to_rest_v_and_waiting() {
    // Without the extension, an input that rises to 10 V and comes down to rest_v
    // leaves every play of Table 1 (r ≤ 4.5 V) at rest_v (10 − r ≥ rest_v), and 10 s
    // of waiting lets every linear state settle (creep τ = 0.2 s: e^{−50}). From
    // there both models see the same input and must give the same output.
    let rest_v = 5.0;
    let fs = 5000.0;
    let ext = [
        json!({"kind": "creep", "tau_s": 0.2, "gain": 0.04}),
        json!({"kind": "unmodeled_resonance", "freq_hz": 600.0, "zeta": 0.1, "gain": 0.03}),
        json!({"kind": "input_delay", "samples": 3}),
        json!({"kind": "asymmetric_hysteresis", "centre_v": 4.0, "quadratic": 0.02, "cubic": 0.001}),
    ];
    let plain = model(fs, table1(), ming_dynamics(), json!(ext));
    let mut with_rest = ext.to_vec();
    with_rest.push(json!({"kind": "initial_hysteresis_state", "rest_v": rest_v}));
    let rested = model(fs, table1(), ming_dynamics(), json!(with_rest));
    let mut prefix: Vec<f64> = (0..=1000).map(|k| 10.0 * k as f64 / 1000.0).collect();
    prefix.extend((0..=1000).map(|k| 10.0 - (10.0 - rest_v) * k as f64 / 1000.0));
    prefix.extend(std::iter::repeat_n(rest_v, 50_000));
    let tail: Vec<f64> = (0..5000)
        .map(|k| rest_v + 3.0 * (2.0 * PI * 3.0 * k as f64 / fs).sin())
        .collect();
    let mut long = prefix.clone();
    long.extend_from_slice(&tail);
    let y_plain = plain.simulate(&long).unwrap();
    let y_rest = rested.simulate(&tail).unwrap();
    for k in 0..tail.len() {
        let a = y_plain[prefix.len() + k];
        assert!(
            (a - y_rest[k]).abs() <= 1e-9,
            "k = {k}: {a} vs {}",
            y_rest[k]
        );
    }
    // And the hysteresis alone is the P-I stepped from `state_at_rest`.
    let h = PrandtlIshlinskii::ming2018_table1();
    let mut s = h.state_at_rest(rest_v);
    assert!(s.outputs().iter().all(|&w| w == rest_v));
    let alone = model(
        fs,
        table1(),
        unit_gain(),
        json!([{"kind": "initial_hysteresis_state", "rest_v": rest_v}]),
    );
    let y = alone.simulate(&tail).unwrap();
    for (k, &u) in tail.iter().enumerate() {
        let e = h.step(&mut s, u);
        assert!((y[k] - e).abs() <= 1e-12, "k = {k}: {} vs {e}", y[k]);
    }
}

#[test]
fn a_rest_state_works_for_the_modified_pi_without_hysteresis_and_at_high_order() {
    // Modified P-I: w_rest = a1 v³ + a2 v + Σ p_i v.
    let h = json!({"kind": "modified_prandtl_ishlinskii", "cubic": 0.001, "linear": 0.3,
                   "thresholds": [0.0, 1.0, 2.0], "weights": [0.5, 0.2, 0.1]});
    let v: f64 = 4.0;
    let w_rest = 0.001 * v.powi(3) + 0.3 * v + 0.8 * v;
    let m = model(
        1000.0,
        h,
        lag(),
        json!([{"kind": "initial_hysteresis_state", "rest_v": v}]),
    );
    for yk in m.simulate(&[v; 300]).unwrap() {
        assert!((yk - w_rest).abs() <= 1e-13, "{yk} vs {w_rest}");
    }
    // Without hysteresis w = v, and a 10-state model (the general, unpadded path)
    // starts at its steady state too: diagonal A, y = Σ c_i b_i/(1 − a_i) v.
    let n = 10;
    let a: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if i == j { 0.5 + 0.04 * i as f64 } else { 0.0 })
                .collect()
        })
        .collect();
    let b: Vec<f64> = (0..n).map(|i| 0.1 + 0.01 * i as f64).collect();
    let c = vec![1.0; n];
    let dc: f64 = (0..n).map(|i| b[i] / (1.0 - a[i][i])).sum();
    let big = model(
        1000.0,
        json!(null),
        json!({"kind": "discrete_state_space", "a": a, "b": b, "c": c, "d": 0.25}),
        json!([{"kind": "initial_hysteresis_state", "rest_v": 2.0}]),
    );
    let mut stage = SimulatedStage::new(&big);
    for _ in 0..3 {
        for yk in run_respond(&mut stage, &[2.0; 200]) {
            assert!((yk - (dc + 0.25) * 2.0).abs() <= 1e-13, "{yk}");
        }
        stage.reset();
    }
    // With saturation the rest is at the rail.
    let railed = model(
        1000.0,
        json!(null),
        unit_gain(),
        json!([{"kind": "input_saturation", "min": 1.0, "max": 3.0},
               {"kind": "initial_hysteresis_state", "rest_v": 5.0},
               {"kind": "slew_rate_limit", "v_per_s": 1000.0}]),
    );
    let y = railed.simulate(&[5.0, 5.0, 0.0]).unwrap();
    assert_eq!(y, vec![3.0, 3.0, 2.0]);
}

#[test]
fn a_rest_state_is_refused_outside_the_input_range_twice_or_with_an_integrator() {
    let base = model(1000.0, table1(), lag(), json!([]));
    assert!(
        extra_error(&base, "initial_hysteresis_state:rest_v=11").contains(
            "field `extra[0].rest_v`: 11 is not allowed (allowed: input.min <= rest_v <= input.max)"
        )
    );
    assert!(
        extra_error(
            &base,
            "initial_hysteresis_state:rest_v=1;initial_hysteresis_state:rest_v=2"
        )
        .contains("field `extra[1]`: a second `initial_hysteresis_state`")
    );
    let integrator = model(
        1000.0,
        json!(null),
        json!({"kind": "discrete_state_space", "a": [[1.0]], "b": [0.001], "c": [1.0], "d": 0.0}),
        json!([]),
    );
    let e = extra_error(&integrator, "initial_hysteresis_state:rest_v=1");
    assert!(
        e.contains("field `extra[0].rest_v`") && e.contains("steady state"),
        "{e}"
    );
    // Absent, or at 0: the zero state of today.
    let zero = base
        .with_extra(&parse_extra_physics("initial_hysteresis_state:rest_v=0").unwrap())
        .unwrap();
    let u: Vec<f64> = (0..500)
        .map(|k| 5.0 + 4.0 * (k as f64 * 0.02).sin())
        .collect();
    assert_eq!(zero.simulate(&u).unwrap(), base.simulate(&u).unwrap());
}
