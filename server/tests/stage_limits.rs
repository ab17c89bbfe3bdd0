//! A stage's hard limits: set with `piezolab stage limits` (the binary, on the same
//! data directory as the running server), read by the API and never written by it,
//! and obeyed by every run: over random models, gains and references started through
//! the API, and the same controllers with their gains retuned on the model, no command
//! the backend is sent leaves the stage's range or moves faster than its slew limit.

mod common;

use std::process::Command;

use common::{Lab, example};
use control::controller_config::ControllerConfig;
use control::model::Model;
use control::tune::{TuneOptions, TuneReference, Tuner};
use proptest::prelude::*;
use serde_json::{Value, json};

/// `piezolab stage limits --data DIR --stage ID ARGS...`; its stdout.
fn stage_limits(lab: &Lab, stage: i64, args: &[&str]) -> Result<String, String> {
    let out = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(["stage", "limits", "--data"])
        .arg(lab.dir.path())
        .args(["--stage", &stage.to_string()])
        .args(args)
        .output()
        .expect("piezolab runs");
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn limits_are_set_on_the_lab_machine_and_only_read_by_the_api() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let (s, v) = lab.get(&format!("/api/stages/{stage}")).await;
    assert_eq!((s, &v["limits"]), (200, &Value::Null), "{v}");
    // A device run on a stage without hard limits is refused, naming the way out.
    let run = json!({"stage_id": stage, "model_id": model, "config_id": config,
                     "reference": "sine:amp_um=1,offset_um=1,freq_hz=5", "duration_s": 1.0,
                     "backend": "udp://127.0.0.1:9"});
    let before = lab.totals().await;
    let (s, v) = lab.post("/api/runs", &run).await;
    assert_eq!((s, v["field"].as_str()), (422, Some("stage_id")), "{v}");
    assert!(
        v["allowed"]
            .as_str()
            .unwrap()
            .contains("piezolab stage limits"),
        "{v}"
    );
    assert_eq!(lab.totals().await, before);

    let shown = stage_limits(
        &lab,
        stage,
        &[
            "--u-min",
            "-1",
            "--u-max",
            "6.5",
            "--slew-v-per-s",
            "2000",
            "--y-min",
            "-2",
            "--y-max",
            "12",
        ],
    )
    .expect("limits set");
    assert!(
        shown.contains("output [-1, 6.5] V, slew 2000 V/s"),
        "{shown}"
    );
    let (_, v) = lab.get(&format!("/api/stages/{stage}")).await;
    assert_eq!(
        v["limits"],
        json!({"u_min_v": -1.0, "u_max_v": 6.5, "slew_v_per_s": 2000.0, "safe_output_v": null,
               "y_min": -2.0, "y_max": 12.0}),
        "{v}"
    );
    // The API has no way to write them: an edit that names them is refused, and
    // the stage cannot be deleted from under them.
    let r = lab
        .http
        .put(lab.url(&format!("/api/stages/{stage}")))
        .json(&json!({"name": "bench", "limits": {"u_min_v": -100, "u_max_v": 100, "slew_v_per_s": 1e9}}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let r = lab
        .http
        .delete(lab.url(&format!("/api/stages/{stage}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 409);
    let (_, v) = lab.get(&format!("/api/stages/{stage}")).await;
    assert_eq!(v["limits"]["u_max_v"], 6.5, "{v}");

    // Bad limits are refused by the command, naming the option's field.
    let e = stage_limits(
        &lab,
        stage,
        &["--u-min", "3", "--u-max", "1", "--slew-v-per-s", "1"],
    )
    .expect_err("refused");
    assert!(e.contains("u_range_v"), "{e}");
    let e = stage_limits(
        &lab,
        999,
        &["--u-min", "0", "--u-max", "1", "--slew-v-per-s", "1"],
    )
    .expect_err("refused");
    assert!(e.contains("no stage with id 999"), "{e}");

    // A run asks the model's full 0..10 V; the stage allows 0..6.5 V at 2000 V/s.
    let (s, started) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": "step:time_s=0.02,initial_um=0,final_um=9.5", "duration_s": 0.3}),
        )
        .await;
    assert_eq!(s, 201, "{started}");
    let id = started["id"].as_i64().unwrap();
    lab.wait_run(id).await;
    let u = lab.commands(id).await;
    let top = u.iter().copied().fold(f64::MIN, f64::max);
    assert!(
        (top - 6.5).abs() < 1e-12,
        "the step was clamped at the stage's 6.5 V, got {top}"
    );
    let step = 2000.0 / 5000.0;
    assert!(
        u.windows(2)
            .all(|w| (w[1] - w[0]).abs() <= step * (1.0 + 1e-12))
    );

    // A sensor range that the stage leaves ends the run, ramped to safe.
    stage_limits(
        &lab,
        stage,
        &[
            "--u-min",
            "0",
            "--u-max",
            "10",
            "--slew-v-per-s",
            "50000",
            "--y-min",
            "-1",
            "--y-max",
            "3",
        ],
    )
    .expect("limits set");
    let (s, started) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": "step:time_s=0.02,initial_um=0,final_um=5", "duration_s": 0.5}),
        )
        .await;
    assert_eq!(s, 201, "{started}");
    let id = started["id"].as_i64().unwrap();
    let ended = lab.wait_run(id).await;
    assert_eq!(ended["status"], "aborted", "{ended}");
    assert!(
        ended["end_reason"]
            .as_str()
            .unwrap()
            .contains("sensor read outside"),
        "{ended}"
    );
    assert_eq!(lab.commands(id).await.last(), Some(&0.0));
    stage_limits(&lab, stage, &["--clear"]).expect("cleared");
    let (_, v) = lab.get(&format!("/api/stages/{stage}")).await;
    assert_eq!(v["limits"], Value::Null, "{v}");
}

/// One random run: the model's input range, the controller's gains and the reference.
#[derive(Debug, Clone)]
struct Case {
    model_min: f64,
    model_max: f64,
    config: Value,
    reference: String,
}

fn case() -> impl Strategy<Value = Case> {
    let gains = prop_oneof![
        (
            2usize..12,
            1usize..4,
            0.1f64..10.0,
            0.001f64..1.0,
            0.0f64..2000.0
        )
            .prop_map(|(np, nc, q0, r0, ki)| {
                let mut c = json!({"kind": "mpc", "np": np, "nc": nc.min(np), "q0": q0, "r0": r0});
                if ki > 1.0 {
                    c["integral"] = json!({"ki": ki});
                }
                c
            }),
        (0.01f64..5.0, 10.0f64..5000.0)
            .prop_map(|(kp, ki)| json!({"kind": "pi", "kp": kp, "ki": ki})),
        (0.1f64..20.0).prop_map(|gain| json!({"kind": "open_loop", "gain": gain})),
    ];
    let reference = prop_oneof![
        (0.5f64..40.0, 1.0f64..80.0)
            .prop_map(|(amp, f)| format!("sine:amp_um={amp},offset_um=0,freq_hz={f}")),
        (-30.0f64..30.0).prop_map(|v| format!("step:time_s=0.01,initial_um=0,final_um={v}")),
        (0.5f64..30.0)
            .prop_map(|rms| format!("noise:band_hz=1000,rms_um={rms},seed=3,offset_um=0")),
    ];
    (-40.0f64..0.0, 5.0f64..150.0, gains, reference).prop_map(
        |(model_min, model_max, controller, reference)| Case {
            model_min,
            model_max,
            config: json!({"format": "piezolab.controller/1", "controller": controller}),
            reference,
        },
    )
}

/// `config` with its gains tuned on `model` (`piezolab tune`'s search, on a 0.2 s
/// sine over the middle of the input range; margins 6 dB and 45°), or `None` when it
/// has no gains or no candidate meets the margins. The tuner knows only the model's
/// range, never the stage's: the limits must hold whatever it picks.
fn tuned(model: &Value, config: &Value) -> Option<Value> {
    let model = Model::from_json(&model.to_string()).ok()?;
    let base = ControllerConfig::from_json(&config.to_string()).ok()?;
    let fs = model.sample_rate_hz();
    let (lo, hi) = model.input_range();
    let r: Vec<f64> = (0..(0.2 * fs) as usize)
        .map(|k| 0.5 * (lo + hi) + 0.3 * (hi - lo) * (60.0 * k as f64 / fs).sin())
        .collect();
    let options = TuneOptions {
        max_rounds: 3,
        ..TuneOptions::default()
    };
    let refs = vec![TuneReference::new(r, (0.05 * fs) as usize)];
    let tuner = Tuner::new(&model, &base, refs, options).ok()?;
    let best = tuner.run(&mut |_| {}).best?;
    serde_json::to_value(tuner.file_of(&best.gains)).ok()
}

/// The stage's hard limits in this test.
const U_MIN: f64 = -0.5;
const U_MAX: f64 = 4.0;
const SLEW: f64 = 3000.0;

#[test]
fn no_run_leaves_the_stage_limits_whatever_model_gains_and_reference() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (lab, stage) = rt.block_on(async {
        let lab = Lab::start(false).await;
        let (s, st) = lab.post("/api/stages", &json!({"name": "bench"})).await;
        assert_eq!(s, 201);
        (lab, st["id"].as_i64().unwrap())
    });
    let limits = [
        "--u-min",
        &U_MIN.to_string(),
        "--u-max",
        &U_MAX.to_string(),
        "--slew-v-per-s",
        &SLEW.to_string(),
    ]
    .map(str::to_owned);
    let args: Vec<&str> = limits.iter().map(String::as_str).collect();
    stage_limits(&lab, stage, &args).expect("limits set");
    let step = SLEW / 5000.0;
    let ran = std::cell::Cell::new(0u32);
    let tuned_runs = std::cell::Cell::new(0u32);
    let config = ProptestConfig {
        cases: 24,
        failure_persistence: None,
        ..ProptestConfig::default()
    };
    proptest!(config, |(c in case())| {
        let mut model = example("ming2018-stage");
        model["input"]["min"] = json!(c.model_min);
        model["input"]["max"] = json!(c.model_max);
        let retuned = tuned(&model, &c.config);
        if retuned.is_some() {
            tuned_runs.set(tuned_runs.get() + 1);
        }
        let configs = std::iter::once(c.config.clone()).chain(retuned);
        let outcomes: Vec<Vec<f64>> = configs.filter_map(|config| rt.block_on(async {
            let (s, m) = lab.post("/api/models", &json!({"name": "m", "model": model})).await;
            if s != 201 { return None; }
            let (s, k) = lab.post("/api/configs", &json!({"name": "c", "config": config})).await;
            if s != 201 { return None; }
            let (s, run) = lab.post("/api/runs", &json!({
                "stage_id": stage, "model_id": m["id"], "config_id": k["id"],
                "reference": c.reference, "duration_s": 0.1})).await;
            if s != 201 { return None; }
            let id = run["id"].as_i64().unwrap();
            lab.wait_run(id).await;
            Some(lab.commands(id).await)
        })).collect();
        for u in outcomes {
            ran.set(ran.get() + 1);
            for (k, v) in u.iter().enumerate() {
                prop_assert!((U_MIN..=U_MAX).contains(v), "sample {k}: {v} V outside [{U_MIN}, {U_MAX}]");
            }
            for w in u.windows(2) {
                prop_assert!((w[1] - w[0]).abs() <= step * (1.0 + 1e-12), "a step of {} V", w[1] - w[0]);
            }
            // The first command moves at most one slew step from the safe output (0 V).
            prop_assert!(u[0].abs() <= step * (1.0 + 1e-12));
        }
    });
    let ran = ran.get();
    assert!(ran >= 12, "only {ran} of the random runs were accepted");
    let tuned_runs = tuned_runs.get();
    assert!(
        tuned_runs >= 4,
        "only {tuned_runs} of 24 random controllers were retuned"
    );
    drop(lab);
}
