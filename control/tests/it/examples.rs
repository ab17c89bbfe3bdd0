//! Tests: the files in `examples/` are generated here from the reproductions' own
//! constants and fits (so they cannot drift), and each controller they describe,
//! built by `ControllerConfig::build` on the example stage model, reproduces the
//! corresponding cell of `papers::ming2018::reproduce()` / `papers::yang2014::reproduce()`.
//!
//! Rewrite the files after a deliberate change with
//! `PIEZOLAB_WRITE_EXAMPLES=1 cargo test -p control --test it -- examples::`.

use std::path::{Path, PathBuf};

use control::controller_config::{
    CompensatorSpec, ConfiguredController, ControllerConfig, ControllerFile, ControllerSpec,
    DelaySpec, GainSpec, IntegralSpec, QpBackendSpec, ShaperSpec,
};
use control::hysteresis::{ModifiedPrandtlIshlinskii, PrandtlIshlinskii, uniform_thresholds};
use control::identify::mpi_least_squares;
use control::metrics::{delay_shifted_errors, step_metrics};
use control::model::{HysteresisModel, Model};
use control::papers::{ming2018, yang2014};
use control::plants;
use control::scenario::{HammersteinPlant, InputRange, Plant, Tracking, run_closed_loop};
use serde_json::json;

use crate::papers::{ming, yang};

/// Relative tolerance of the golden comparisons: the example files hold every number
/// to full precision, so the runs agree to rounding (in fact bit for bit).
const GOLDEN_REL_TOL: f64 = 1e-9;

fn examples_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn read_example(name: &str) -> String {
    let path = examples_dir().join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= GOLDEN_REL_TOL * a.abs().max(b.abs()) || a == b
}

// ---------------------------------------------------------------- 000 (Ming 2018)

/// Table 1's P-I followed by the repaired eq-4 dynamics, in the DAQ's units (V in,
/// sensor V out), as the reproduction runs it.
fn ming_stage_json() -> String {
    let h = PrandtlIshlinskii::ming2018_table1();
    let g = plants::ming2018_repaired();
    let n = g.order();
    let a: Vec<Vec<f64>> = g.a_flat().chunks(n).map(|r| r.to_vec()).collect();
    let file = json!({
        "format": "piezolab.model/1",
        "sample_rate_hz": 5000.0,
        "input": {"unit": "V", "min": ming2018::U_MIN_V, "max": ming2018::U_MAX_V},
        "output": {"unit": "V"},
        "hysteresis": {"kind": "prandtl_ishlinskii", "thresholds": h.thresholds(), "weights": h.weights()},
        "dynamics": {"kind": "discrete_state_space", "a": a, "b": g.b_flat(), "c": g.c_flat(), "d": g.d()},
    });
    Model::from_json(&file.to_string()).unwrap().to_json()
}

/// The reproduction's "Without" column: the secant gain of the stage's initial
/// loading curve at the reference's peak (here the 1 Hz sine's 5 V), by bisection.
fn ming_calibration_gain(r_peak_v: f64) -> f64 {
    let h = PrandtlIshlinskii::ming2018_table1();
    let dc_gain = plants::ming2018_repaired().dc_gain().unwrap();
    let loading = |u: f64| -> f64 {
        h.thresholds()
            .iter()
            .zip(h.weights())
            .map(|(r, q)| q * (u - r).max(0.0))
            .sum()
    };
    let (mut lo, mut hi) = (0.0, ming2018::U_MAX_V);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if dc_gain * loading(mid) < r_peak_v {
            lo = mid
        } else {
            hi = mid
        }
    }
    r_peak_v / (0.5 * (lo + hi))
}

/// Signal `i` of Tables 2-3 (0: the 1 Hz sine), its samples in sensor V and its period in samples.
fn ming_signal(i: usize) -> (ming2018::Signal, Vec<f64>, usize) {
    let (signal, _) = ming2018::signals()[i];
    let per_period = (signal.period_s() / ming2018::TS_S).round() as usize;
    let r = signal.samples_v(per_period * signal.periods()).unwrap();
    (signal, r, per_period)
}

fn config(description: &str, controller: ControllerSpec) -> String {
    let file = ControllerFile {
        format: "piezolab.controller/1".into(),
        description: Some(description.into()),
        controller,
    };
    ControllerConfig::new(file).unwrap().to_json()
}

fn ming_mpc(constrained: bool, ki: Option<f64>, ff: bool) -> ControllerSpec {
    ControllerSpec::Mpc {
        np: ming2018::NP,
        nc: ming2018::NC,
        q0: ming2018::Q0,
        r0: ming2018::R0,
        constraints: constrained.then(|| control::controller_config::ConstraintsSpec {
            u_min: ming2018::U_MIN_V,
            u_max: ming2018::U_MAX_V,
            du_min: -ming2018::DU_MAX_V,
            du_max: ming2018::DU_MAX_V,
            qp_backend: Some(QpBackendSpec::ActiveSet),
            max_iterations: None,
        }),
        integral: ki.map(|ki| IntegralSpec { ki }),
        compensator: ff.then_some(CompensatorSpec::InverseMultiplicative {}),
        input_range_rails: false,
    }
}

/// 000 §4.1 (Fig. 9): the MPC with integral compensation alone uses K_i = 595.
const MING2018_FIG9_KI: f64 = 595.0;

fn ming_examples() -> Vec<(&'static str, String)> {
    let (_, r, _) = ming_signal(0);
    let peak = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let units = "input V, sensor V (10 um/V) as in examples/ming2018-stage.json";
    vec![
        ("ming2018-stage.json", ming_stage_json()),
        (
            "open-loop.json",
            config(
                &format!(
                    "000 Tables 2-3, column Without: u = r/k, k the secant gain of the stage's initial loading curve at the 1 Hz sine's peak (5 V = 50 um); {units}"
                ),
                ControllerSpec::OpenLoop {
                    gain: GainSpec::Value(ming_calibration_gain(peak)),
                    compensator: None,
                },
            ),
        ),
        (
            "ff.json",
            config(
                &format!(
                    "000 Tables 2-3, column FF: v = r/G(1), then the inverse multiplicative feedforward of eq 6 with the model's Table 1 P-I; {units}"
                ),
                ControllerSpec::OpenLoop {
                    gain: GainSpec::ModelDcGain,
                    compensator: Some(CompensatorSpec::InverseMultiplicative {}),
                },
            ),
        ),
        (
            "mpc.json",
            config(
                &format!(
                    "000 Tables 2-3, column MPC: eqs 17-24, Np = 4, Nc = 3, Q0 = 1, R0 = 0.1 (section 4.2); {units}"
                ),
                ming_mpc(false, None, false),
            ),
        ),
        (
            "mpc-i.json",
            config(
                &format!(
                    "000 section 4.1, Fig. 9: MPC with integral error compensation (eqs 28-29), Np = 4, Nc = 3, Ki = 595 1/s, Q0 = 1, R0 = 0.1; {units}"
                ),
                ming_mpc(false, Some(MING2018_FIG9_KI), false),
            ),
        ),
        (
            "ff-mpc-i.json",
            config(
                &format!(
                    "000 Tables 2-3, column FF+MPC+I (the proposed controller): eq 6 FF, eqs 17-24 MPC, eqs 28-29 integral; Np = 4, Nc = 3, Ki = 350 1/s, Q0 = 1, R0 = 0.1 (section 4.2); {units}"
                ),
                ming_mpc(false, Some(ming2018::KI), true),
            ),
        ),
        (
            "mpc-constrained.json",
            config(
                &format!(
                    "000 eq 25: the MPC of mpc.json with u in [0, 10] V and du in [-0.1, 0.1] V per sample (the reproduction's bounds; 000 gives none), exact active-set QP; {units}"
                ),
                ming_mpc(true, None, false),
            ),
        ),
        (
            "ff-mpc-i-constrained.json",
            config(
                &format!(
                    "000 eq 25: the proposed controller of ff-mpc-i.json with u in [0, 10] V and du in [-0.1, 0.1] V per sample on the MPC's manipulated variable, exact active-set QP; {units}"
                ),
                ming_mpc(true, Some(ming2018::KI), true),
            ),
        ),
    ]
}

// ---------------------------------------------------------------- 001 (Yang 2014)

/// The reproduction's stage hysteresis: 000's Table 1 shape scaled to 0-150 V, 75 µm.
fn yang_hysteresis() -> PrandtlIshlinskii {
    let table1 = PrandtlIshlinskii::ming2018_table1();
    let scale_v = 30.0;
    let loading_at = |u: f64| -> f64 {
        table1
            .thresholds()
            .iter()
            .zip(table1.weights())
            .map(|(r, q)| q * (u - r).max(0.0))
            .sum()
    };
    let w_scale = yang2014::STROKE_UM / (scale_v * loading_at(yang2014::V_MAX / scale_v));
    PrandtlIshlinskii::new(
        table1.thresholds().iter().map(|r| r * scale_v).collect(),
        // Written as the reproduction writes it, so the bits are the same.
        table1
            .weights()
            .iter()
            .map(|q| q * w_scale * scale_v / scale_v)
            .collect(),
    )
    .unwrap()
}

/// The reproduction's compensator: the modified P-I least-squares fit (001 §3.2) on a
/// multi-amplitude 1 Hz voltage run, decimated to 1 kHz; with its RMSE in %.
fn yang_hc() -> (ModifiedPrandtlIshlinskii, f64) {
    let ts_s = yang2014::TS_S;
    let pm_d = plants::yang2014_pm_discrete();
    let pm_dc = plants::yang2014_pm().dc_gain().unwrap();
    let per_cycle = (1.0 / ts_s).round() as usize;
    let v: Vec<f64> = [150.0, 112.5, 75.0, 37.5]
        .iter()
        .flat_map(|&a| {
            (0..per_cycle).map(move |k| {
                0.5 * a * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / per_cycle as f64).cos())
            })
        })
        .collect();
    let mut stage = HammersteinPlant::new(Some(yang_hysteresis()), pm_d);
    let mut y = Vec::with_capacity(v.len());
    for &vk in &v {
        y.push(stage.measure() / pm_dc);
        stage.apply(vk);
    }
    let (yd, vd): (Vec<f64>, Vec<f64>) =
        y.iter().zip(&v).step_by(20).map(|(a, b)| (*a, *b)).unzip();
    let y_max = yd.iter().copied().fold(0.0, f64::max);
    let thresholds = uniform_thresholds(yang2014::N_OPERATORS, y_max).unwrap();
    let fit = mpi_least_squares(&yd, &vd, &thresholds).unwrap();
    (fit.model, fit.rmse_pct_of_range)
}

fn yang_stage_json() -> String {
    let h = yang_hysteresis();
    let pm = plants::yang2014_pm();
    let file = json!({
        "format": "piezolab.model/1",
        "sample_rate_hz": 20000.0,
        "input": {"unit": "V", "min": 0.0, "max": yang2014::V_MAX},
        "output": {"unit": "um"},
        "hysteresis": {"kind": "prandtl_ishlinskii", "thresholds": h.thresholds(), "weights": h.weights()},
        "dynamics": {"kind": "continuous_transfer_function", "num": pm.num(), "den": pm.den()},
    });
    Model::from_json(&file.to_string()).unwrap().to_json()
}

fn yang_pi(v: yang2014::Variant, hc: &ModifiedPrandtlIshlinskii) -> ControllerSpec {
    use yang2014::Variant;
    let (kp, ki) = v.gains();
    let with_hc = !matches!(v, Variant::Pi);
    let with_is = matches!(v, Variant::PiHcIs | Variant::PiHcIsSp);
    ControllerSpec::Pi {
        kp,
        ki,
        compensator: with_hc.then(|| CompensatorSpec::DirectInverse {
            cubic: hc.a1(),
            linear: hc.a2(),
            thresholds: hc.thresholds().to_vec(),
            weights: hc.weights().to_vec(),
        }),
        shaper: with_is.then_some(ShaperSpec::FromModel {
            fractional_delay: Some(DelaySpec::Interpolate),
        }),
        smith_predictor: matches!(v, Variant::PiHcIsSp).then_some(true),
        input_range_rails: false,
    }
}

/// File name and description of each of 001's controllers.
fn yang_names(v: yang2014::Variant) -> (&'static str, &'static str) {
    use yang2014::Variant;
    match v {
        Variant::Pi => (
            "pi.json",
            "001 Table 1, column PI: Kp = 0.7, Ki = 1000 1/s, discrete C(z) = Kp + Ki Ts z/(z-1); output in V",
        ),
        Variant::PiHc => (
            "pi-hc.json",
            "001 Table 1, column PI+HC: Kp = 0.7, Ki = 1000 1/s; direct inverse of eq 3 (a1, a2, p_i: the reproduction's least-squares fit, 10 thresholds by eq 18); PI output in um",
        ),
        Variant::PiHcHigh => (
            "pi-hc-high-gain.json",
            "001 Table 1, column PI+HC with Kp = 1.2, Ki = 3500 1/s (the high-gain pair that overshoots); direct inverse as in pi-hc.json",
        ),
        Variant::PiHcIs => (
            "pi-hc-is.json",
            "001 Table 1, column PI+HC+IS: Kp = 1.2, Ki = 3500 1/s; direct inverse as in pi-hc.json; ZV shaper (eq 5) from the model's least-damped mode (1878.4 Hz, zeta 0.0426), delay interpolated",
        ),
        Variant::PiHcIsSp => (
            "pi-hc-is-sp.json",
            "001 Table 1, column PI+HC+IS+SP: pi-hc-is.json with the Smith predictor of eq 10 (P_m = the model's dynamics)",
        ),
    }
}

fn yang_examples() -> Vec<(&'static str, String)> {
    let (hc, _) = yang_hc();
    let mut out = vec![("yang2014-stage.json", yang_stage_json())];
    for v in yang2014::VARIANTS {
        let (name, description) = yang_names(v);
        out.push((name, config(description, yang_pi(v, &hc))));
    }
    out
}

fn generated() -> Vec<(&'static str, String)> {
    let mut all = ming_examples();
    all.extend(yang_examples());
    all
}

#[test]
fn example_files_are_what_the_reproductions_generate() {
    let write = std::env::var_os("PIEZOLAB_WRITE_EXAMPLES").is_some();
    let readme = read_example("README.md");
    for (name, text) in generated() {
        let text = text + "\n";
        let path = examples_dir().join(name);
        if write {
            std::fs::write(&path, &text).unwrap();
        }
        assert_eq!(
            read_example(name),
            text,
            "{name} differs from what the code generates; rewrite it with PIEZOLAB_WRITE_EXAMPLES=1"
        );
        assert!(
            readme.contains(&format!("`{name}`")),
            "README.md lacks {name}"
        );
    }
    // Every JSON file in examples/ is generated here.
    let names: Vec<&str> = generated().iter().map(|(n, _)| *n).collect();
    for entry in std::fs::read_dir(examples_dir()).unwrap() {
        let file = entry.unwrap().file_name().into_string().unwrap();
        if file.ends_with(".json") {
            assert!(names.contains(&file.as_str()), "{file} is not generated");
        }
    }
}

#[test]
fn the_stage_files_hold_the_reproductions_models() {
    let ming_model = Model::from_json(&read_example("ming2018-stage.json")).unwrap();
    assert_eq!(ming_model.dynamics(), &plants::ming2018_repaired());
    assert_eq!(ming_model.dynamics().ts_s(), ming2018::TS_S);
    let yang_model = Model::from_json(&read_example("yang2014-stage.json")).unwrap();
    // The file's P_m(s), discretised by the model reader, is the reproduction's plant to the bit.
    assert_eq!(yang_model.dynamics(), &plants::yang2014_pm_discrete());
    assert_eq!(yang_model.dynamics().ts_s(), yang2014::TS_S);
    // The compensator fit here is the reproduction's: same RMSE to the last bits.
    let (_, rmse_pct) = yang_hc();
    assert!(
        close(rmse_pct, yang().hc_fit_rmse_pct),
        "{rmse_pct} vs {}",
        yang().hc_fit_rmse_pct
    );
}

fn stage(model: &Model) -> (HammersteinPlant, InputRange) {
    let h = match model.hysteresis() {
        Some(HysteresisModel::Classical(h)) => h.clone(),
        other => panic!("the example stages have a classical P-I, not {other:?}"),
    };
    let (lo, hi) = model.input_range();
    (
        HammersteinPlant::new(Some(h), model.dynamics().clone()),
        InputRange::new(lo, hi).unwrap(),
    )
}

fn build(name: &str, model: &Model) -> ConfiguredController {
    ControllerConfig::from_json(&read_example(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .build(model)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Runs an example controller on the example stage; tracking in µm and the QP fallbacks.
fn ming_run(name: &str, model: &Model, signal: usize) -> (Tracking, u64) {
    let (_, r, per_period) = ming_signal(signal);
    let (mut plant, range) = stage(model);
    let mut c = build(name, model);
    let trace = run_closed_loop(&mut plant, &mut c, &r, range, model.dynamics().ts_s()).unwrap();
    let t = trace.tracking(per_period);
    let um = ming2018::UM_PER_V;
    (
        Tracking {
            rmse: t.rmse * um,
            maxe: t.maxe * um,
            reference_range: t.reference_range * um,
        },
        c.qp_fallbacks(),
    )
}

#[test]
fn ming2018_examples_reproduce_tables_2_and_3() {
    let model = Model::from_json(&read_example("ming2018-stage.json")).unwrap();
    let m = ming();
    let check = |name: &str, signal: usize, want: &Tracking, got: &Tracking| {
        assert!(
            close(got.rmse, want.rmse) && close(got.maxe, want.maxe),
            "{name} on {}: RMSE {} vs {}, MAXE {} vs {}",
            m.signals[signal].signal.label(),
            got.rmse,
            want.rmse,
            got.maxe,
            want.maxe
        );
    };
    // The open loop's calibration is that of the 1 Hz sine only.
    let (t, _) = ming_run("open-loop.json", &model, 0);
    check("open-loop.json", 0, &m.signals[0].unconstrained[0], &t);
    for (i, s) in m.signals.iter().enumerate() {
        for (name, want) in [
            ("ff.json", &s.unconstrained[1]),
            ("mpc.json", &s.unconstrained[2]),
            ("ff-mpc-i.json", &s.unconstrained[3]),
        ] {
            check(name, i, want, &ming_run(name, &model, i).0);
        }
        let (mpc_c, f1) = ming_run("mpc-constrained.json", &model, i);
        let (prop_c, f2) = ming_run("ff-mpc-i-constrained.json", &model, i);
        check("mpc-constrained.json", i, &s.constrained[0], &mpc_c);
        check("ff-mpc-i-constrained.json", i, &s.constrained[1], &prop_c);
        assert_eq!(f1 + f2, s.qp_fallbacks, "{}", s.signal.label());
    }
}

#[test]
fn ming2018_mpc_i_example_tracks_better_than_the_mpc_alone() {
    // 000 §4.1 (Fig. 9): on the hysteretic stage the integral term reduces the error
    // of the linear MPC. The reproduction does not run this pair, so the check is the
    // paper's claim on the 1 Hz sine (simulated: 0.0152 against 0.0161 um RMSE).
    let model = Model::from_json(&read_example("ming2018-stage.json")).unwrap();
    let c = build("mpc-i.json", &model);
    let ConfiguredController::Mpc(l) = &c else {
        panic!("mpc-i.json builds an {}", c.kind())
    };
    assert_eq!(
        l.integral().map(|i| i.config().ki()),
        Some(MING2018_FIG9_KI)
    );
    assert!(l.compensator().is_none());
    let (with_i, _) = ming_run("mpc-i.json", &model, 0);
    let (without, _) = ming_run("mpc.json", &model, 0);
    assert!(
        with_i.rmse < without.rmse,
        "MPC+I {} um vs MPC {} um",
        with_i.rmse,
        without.rmse
    );
}

#[test]
fn yang2014_examples_reproduce_the_step_and_sine_tests() {
    let model = Model::from_json(&read_example("yang2014-stage.json")).unwrap();
    let ts_s = model.dynamics().ts_s();
    let y = yang();
    for v in yang2014::VARIANTS {
        let (name, _) = yang_names(v);
        let want = y.variants.iter().find(|r| r.variant == v).unwrap();
        let run = |r: &[f64]| -> Vec<f64> {
            let (mut plant, range) = stage(&model);
            let mut c = build(name, &model);
            run_closed_loop(&mut plant, &mut c, r, range, ts_s)
                .unwrap()
                .y
        };
        // Step: 0 -> 10 um from rest, 50 ms.
        let n_step = (0.05 / ts_s).round() as usize;
        let out = run(&vec![yang2014::STEP_UM; n_step]);
        let m = step_metrics(ts_s, &out, 0.0, 0.0, Some(yang2014::STEP_UM)).unwrap();
        let got = [
            m.rise_time_s.unwrap() * 1e3,
            m.settling_time_s.unwrap() * 1e3,
            m.n_v,
            m.overshoot_pct,
        ];
        let s = want.step;
        let expect = [s.rise_ms, s.settling_ms, s.n_v, s.overshoot_pct];
        for (g, e) in got.iter().zip(expect) {
            assert!(close(*g, e), "{name} step: {got:?} vs {expect:?}");
        }
        // Sine tests at 10, 50 and 100 Hz: J_m, J_e and k* of eqs 21-23.
        for (i, f) in [10.0_f64, 50.0, 100.0].into_iter().enumerate() {
            let period = 1.0 / f;
            let t_ss = (5.0 * period).max(0.02);
            let n = ((t_ss + 2.0 * period) / ts_s).round() as usize + 1;
            let r: Vec<f64> = (0..n)
                .map(|k| {
                    yang2014::SINE_AMP_UM
                        * (1.0 - (2.0 * std::f64::consts::PI * f * k as f64 * ts_s).cos())
                })
                .collect();
            let d = delay_shifted_errors(&run(&r), &r, ts_s, period, t_ss).unwrap();
            let (jm, je, k) = want.sine[i];
            assert!(
                close(d.j_m, jm) && close(d.j_e, je) && d.k_star == k,
                "{name} at {f} Hz: ({}, {}, {}) vs ({jm}, {je}, {k})",
                d.j_m,
                d.j_e,
                d.k_star
            );
        }
    }
}

#[test]
fn yang2014_shaper_from_the_model_is_eq20() {
    // 001 eq 20 prints A1 = 0.5334, A2 = 0.4666, t2 = 2.6641e-4 s.
    let model = Model::from_json(&read_example("yang2014-stage.json")).unwrap();
    let c = build("pi-hc-is-sp.json", &model);
    let ConfiguredController::Pi(l) = &c else {
        panic!("pi-hc-is-sp.json builds an {}", c.kind())
    };
    let d = l.shaper().unwrap().design();
    assert!((d.a1() - 0.5334).abs() < 5e-5, "{}", d.a1());
    assert!((d.a2() - 0.4666).abs() < 5e-5, "{}", d.a2());
    assert!((d.t2_s() - 2.6641e-4).abs() < 5e-8, "{}", d.t2_s());
    assert_eq!(
        (d.a1(), d.a2(), d.t2_s()),
        yang().shaper,
        "the reproduction's design, to the bit"
    );
    assert!(l.smith().is_some() && l.compensator().is_some());
}
