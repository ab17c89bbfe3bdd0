//! The mismatch finder through the REST API, on a real server over loopback: a
//! recording of 000's stage with a concealed creep (τ = 2 s, 3 %) and 10 nm of sensor
//! noise, made here with `Model::with_extra` and uploaded as CSV, diagnosed against
//! the stage's published model as a job. The report must name the creep first and
//! validate against docs/diagnosis.schema.json, its plots must be images, and
//! accepting it must store a model that carries the creep (the plots are kept as PNG in
//! `target/diagnosis-plots/`). Bad requests are refused
//! up front naming the field, and change nothing stored.

mod common;
#[path = "../../tests/support/creep_recording.rs"]
mod creep_recording;

use std::time::Duration;

use common::{Lab, example};
use control::model::Model;
use creep_recording::{FS_HZ, creep};
use serde_json::{Value, json};

fn recording(truth: &Model, seconds: f64) -> Vec<u8> {
    creep_recording::csv(truth, seconds)
}

fn field(v: &Value) -> &str {
    v["field"].as_str().unwrap_or("")
}

async fn upload(lab: &Lab, name: &str, csv: Vec<u8>) -> i64 {
    let (s, rec) = lab
        .post_raw(
            &format!(
                "/api/recordings?name={name}&format=csv&time=t&input=u&output=y&output_unit=V"
            ),
            csv,
        )
        .await;
    assert_eq!(s, 201, "{rec}");
    rec["id"].as_i64().unwrap()
}

async fn store_model(lab: &Lab, name: &str, model: Value) -> i64 {
    let (s, m) = lab
        .post("/api/models", &json!({"name": name, "model": model}))
        .await;
    assert_eq!(s, 201, "{m}");
    m["id"].as_i64().unwrap()
}

/// Polls job `id` until it is done or failed, checking its progress never goes back.
async fn wait_job(lab: &Lab, id: i64) -> Value {
    let mut last = 0.0;
    for _ in 0..1200 {
        let (s, job) = lab.get(&format!("/api/jobs/{id}")).await;
        assert_eq!(s, 200, "{job}");
        let p = job["progress"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&p) && p >= last, "{last} -> {p}");
        last = p;
        if job["status"] == "done" || job["status"] == "failed" {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("job {id} did not end within two minutes");
}

/// (models, recordings, diagnoses) totals.
async fn counts(lab: &Lab) -> (i64, i64, i64) {
    let total = |v: Value| v["total"].as_i64().unwrap();
    (
        total(lab.get("/api/models").await.1),
        total(lab.get("/api/recordings").await.1),
        total(lab.get("/api/diagnoses").await.1),
    )
}

async fn image(lab: &Lab, path: &str) -> (u16, String, Vec<u8>) {
    let r = lab.http.get(lab.url(path)).send().await.unwrap();
    let status = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned())
        .unwrap_or_default();
    (status, ct, r.bytes().await.unwrap().to_vec())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_diagnosis_job_names_a_hidden_creep_plots_it_and_accepts_the_augmented_model() {
    let lab = Lab::start(false).await;
    let stage = example("ming2018-stage");
    let base = Model::from_json(&stage.to_string()).unwrap();
    let truth = base.with_extra(&[creep()]).unwrap();
    let rid = upload(&lab, "creeping", recording(&truth, 8.0)).await;
    let mid = store_model(&lab, "000 stage", stage.clone()).await;

    let (s, job) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "diagnose", "model_id": mid, "recording_id": rid, "input": "u", "output": "y"}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    assert_eq!(job["kind"], "diagnose");
    let job = wait_job(&lab, job["id"].as_i64().unwrap()).await;
    assert_eq!(job["status"], "done", "{job}");
    assert_eq!(job["progress"], 1.0);
    let did = job["result"]["diagnosis_id"].as_i64().unwrap();
    assert_eq!(job["result"]["effects"][0], "creep", "{job}");

    // The stored diagnosis: the report first names the creep, near its true values.
    let (s, d) = lab.get(&format!("/api/diagnoses/{did}")).await;
    assert_eq!(s, 200, "{d}");
    assert_eq!(
        (d["model_id"].as_i64(), d["recording_id"].as_i64()),
        (Some(mid), Some(rid))
    );
    assert!(d["run_id"].is_null());
    let report = &d["report"];
    assert_eq!(report["mismatch"], true);
    assert_eq!(report["samples"], 40000);
    let first = &report["findings"][0];
    assert_eq!(first["effect"], "creep", "{report}");
    let tau = first["parameters"]["tau_s"].as_f64().unwrap();
    assert!((tau - 2.0).abs() < 0.2, "{first}");
    assert_eq!(first["extension"]["kind"], "creep");
    assert!(report["rmse_after_um"].as_f64() < report["rmse_before_um"].as_f64());
    let schema: Value = serde_json::from_str(include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/diagnosis.schema.json"
    )))
    .unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let errors: Vec<String> = validator
        .iter_errors(report)
        .map(|e| e.to_string())
        .collect();
    assert!(errors.is_empty(), "{errors:?}");
    // The augmented model is the model with the findings' extensions appended.
    let ext = d["augmented_model"]["extensions"].as_array().unwrap();
    assert_eq!(ext[0]["kind"], "creep", "{ext:?}");

    // Listed, with its verdict.
    let (s, page) = lab.get("/api/diagnoses?limit=10&offset=0").await;
    assert_eq!(s, 200, "{page}");
    assert_eq!(page["total"], 1);
    assert_eq!(page["items"][0]["id"], did);
    assert_eq!(page["items"][0]["effects"][0], "creep");

    // The plots: SVG by default, PNG on request.
    for kind in ["residual", "overlay", "bode"] {
        let (s, ct, body) = image(&lab, &format!("/api/diagnoses/{did}/plot/{kind}.svg")).await;
        assert_eq!((s, ct.as_str()), (200, "image/svg+xml"), "{kind}");
        let svg = String::from_utf8(body).unwrap();
        assert!(svg.starts_with("<svg"), "{kind}");
        match kind {
            "residual" => assert!(svg.contains("with the findings, RMS"), "{kind}"),
            "overlay" => assert!(svg.contains("measured") && svg.contains("model as given")),
            _ => assert!(svg.contains("magnitude (dB)") && svg.contains("with the findings")),
        }
        let (s, ct, body) = image(
            &lab,
            &format!("/api/diagnoses/{did}/plot/{kind}.svg?format=png"),
        )
        .await;
        assert_eq!((s, ct.as_str()), (200, "image/png"), "{kind}");
        assert!(body.starts_with(b"\x89PNG"));
        // Kept for a look, as the dashboard test keeps its screenshots.
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/diagnosis-plots");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(format!("{kind}.png")), &body).unwrap();
    }
    let (s, _, _) = image(&lab, &format!("/api/diagnoses/{did}/plot/spectrum.svg")).await;
    assert_eq!(s, 404);
    let (s, _, _) = image(&lab, &format!("/api/diagnoses/{did}/plot/residual.gif")).await;
    assert_eq!(s, 400);

    // Accept: a new model carrying the creep, with its provenance.
    let before = counts(&lab).await;
    let (s, v) = lab
        .post(
            &format!("/api/diagnoses/{did}/accept"),
            &json!({"name": " "}),
        )
        .await;
    assert_eq!((s, field(&v)), (422, "name"), "{v}");
    let (s, v) = lab
        .post("/api/diagnoses/999/accept", &json!({"name": "x"}))
        .await;
    assert_eq!(s, 404, "{v}");
    assert_eq!(counts(&lab).await, before);
    let (s, m) = lab
        .post(
            &format!("/api/diagnoses/{did}/accept"),
            &json!({"name": "000 stage with creep"}),
        )
        .await;
    assert_eq!(s, 201, "{m}");
    let kinds: Vec<&str> = m["model"]["extensions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert!(kinds.contains(&"creep"), "{kinds:?}");
    let p = &m["provenance"];
    assert_eq!(
        (
            p["diagnosis_id"].as_i64(),
            p["base_model_id"].as_i64(),
            p["recording_id"].as_i64()
        ),
        (Some(did), Some(mid), Some(rid)),
        "{p}"
    );
    assert_eq!(p["added"][0], "creep");
    let (s, _) = lab.get(&format!("/api/models/{}", m["id"])).await;
    assert_eq!(s, 200);

    // The accepted model is faithful: diagnosing it finds nothing, and that
    // diagnosis cannot be accepted.
    let (s, job) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "diagnose", "model_id": m["id"], "recording_id": rid}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let job = wait_job(&lab, job["id"].as_i64().unwrap()).await;
    assert_eq!(job["status"], "done", "{job}");
    assert_eq!(job["result"]["mismatch"], false, "{job}");
    let faithful = job["result"]["diagnosis_id"].as_i64().unwrap();
    let before = counts(&lab).await;
    let (s, v) = lab
        .post(
            &format!("/api/diagnoses/{faithful}/accept"),
            &json!({"name": "x"}),
        )
        .await;
    assert_eq!(s, 409, "{v}");
    assert!(v["error"].as_str().unwrap().contains("no mismatch"), "{v}");
    assert_eq!(counts(&lab).await, before);

    // Deleting a diagnosis keeps the model accepted from it.
    let r = lab
        .http
        .delete(lab.url(&format!("/api/diagnoses/{did}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (s, _) = lab.get(&format!("/api/diagnoses/{did}")).await;
    assert_eq!(s, 404);
    let (s, _) = lab.get(&format!("/api/models/{}", m["id"])).await;
    assert_eq!(s, 200);
}

/// A hidden 600 Hz mode (ζ 0.02) under the multi-sine with ±0.1 V of broadband
/// command: found as `unmodeled_resonance` with its band, which the Bode plot shades.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hidden_resonance_is_shaded_in_its_band_on_the_bode_plot() {
    let lab = Lab::start(false).await;
    let stage = example("ming2018-stage");
    let base = Model::from_json(&stage.to_string()).unwrap();
    let truth = base
        .with_extra(&[control::model::ExtensionSpec::UnmodeledResonance {
            freq_hz: 600.0,
            zeta: 0.02,
            gain: 0.005,
        }])
        .unwrap();
    let u = creep_recording::with_noise(creep_recording::excitation(8.0), 0.1);
    let rid = upload(&lab, "ringing", creep_recording::csv_of(&truth, &u)).await;
    let mid = store_model(&lab, "000 stage", stage).await;
    let (s, job) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "diagnose", "model_id": mid, "recording_id": rid}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let job = wait_job(&lab, job["id"].as_i64().unwrap()).await;
    assert_eq!(job["status"], "done", "{job}");
    assert_eq!(job["result"]["effects"][0], "unmodeled_resonance", "{job}");
    let did = job["result"]["diagnosis_id"].as_i64().unwrap();
    let (_, d) = lab.get(&format!("/api/diagnoses/{did}")).await;
    let band = &d["report"]["findings"][0]["band_hz"];
    let (lo, hi) = (band[0].as_f64().unwrap(), band[1].as_f64().unwrap());
    assert!(lo < 600.0 && 600.0 < hi, "{band}");
    let (s, ct, body) = image(&lab, &format!("/api/diagnoses/{did}/plot/bode.svg")).await;
    assert_eq!((s, ct.as_str()), (200, "image/svg+xml"));
    let svg = String::from_utf8(body).unwrap();
    assert!(svg.contains("unmodeled_resonance band"), "no shaded band");
    let (_, _, png) = image(&lab, &format!("/api/diagnoses/{did}/plot/bode.png")).await;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/diagnosis-plots");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("bode-resonance.png"), png).unwrap();
    // The OpenAPI document lists the diagnosis endpoints.
    let (_, doc) = lab.get("/api/openapi.json").await;
    for p in [
        "/api/diagnoses",
        "/api/diagnoses/{id}",
        "/api/diagnoses/{id}/accept",
        "/api/diagnoses/{id}/plot/{file}",
    ] {
        assert!(doc["paths"][p].is_object(), "{p} is missing");
    }
    assert!(doc["components"]["schemas"]["DiagnosisOut"].is_object());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_diagnosis_requests_name_the_field_and_store_nothing() {
    let lab = Lab::start(false).await;
    let stage = example("ming2018-stage");
    let base = Model::from_json(&stage.to_string()).unwrap();
    let rid = upload(
        &lab,
        "creeping",
        recording(&base.with_extra(&[creep()]).unwrap(), 2.5),
    )
    .await;
    let short = upload(&lab, "short", recording(&base, 1.0)).await;
    let mid = store_model(&lab, "000 stage", stage).await;
    let fast = store_model(&lab, "001 stage", example("yang2014-stage")).await;
    let (_, jobs) = lab.get("/api/jobs").await;
    let jobs_before = jobs["total"].as_i64().unwrap();
    let before = counts(&lab).await;

    let ask = |patch: Value| {
        let mut body = json!({"kind": "diagnose", "model_id": mid, "recording_id": rid});
        for (k, v) in patch.as_object().unwrap() {
            body[k] = v.clone();
        }
        body
    };
    for (patch, status, f, words) in [
        (
            json!({"model_id": 999}),
            422,
            "model_id",
            "no model with id 999",
        ),
        (
            json!({"recording_id": 999}),
            422,
            "recording_id",
            "no recording with id 999",
        ),
        (
            json!({"recording_id": null}),
            422,
            "recording_id",
            "exactly one",
        ),
        (json!({"run_id": 1}), 422, "recording_id", "exactly one"),
        (
            json!({"recording_id": null, "run_id": 7}),
            422,
            "run_id",
            "no run with id 7",
        ),
        (json!({"input": "volts"}), 422, "input", "no column `volts`"),
        (json!({"output": "x"}), 422, "output", "no column `x`"),
        (
            json!({"model_id": fast}),
            422,
            "recording_id",
            "5000 Hz; the model at 20000 Hz",
        ),
        (json!({"colour": 1}), 400, "body", "unknown field `colour`"),
    ] {
        let (s, v) = lab.post("/api/jobs", &ask(patch.clone())).await;
        assert_eq!(s, status, "{patch}: {v}");
        assert_eq!(field(&v), f, "{patch}: {v}");
        assert!(v["error"].as_str().unwrap().contains(words), "{patch}: {v}");
    }
    let (_, v) = lab.post("/api/jobs", &ask(json!({"model_id": fast}))).await;
    assert!(v["allowed"].as_str().unwrap().contains("20000 Hz"), "{v}");
    let (_, jobs) = lab.get("/api/jobs").await;
    assert_eq!(
        jobs["total"].as_i64().unwrap(),
        jobs_before,
        "a refused job is stored"
    );
    assert_eq!(counts(&lab).await, before);

    // Too short to judge on held-out blocks: accepted, then failed with the reason.
    let (s, job) = lab
        .post("/api/jobs", &ask(json!({"recording_id": short})))
        .await;
    assert_eq!(s, 202, "{job}");
    let job = wait_job(&lab, job["id"].as_i64().unwrap()).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert!(
        job["error"].as_str().unwrap().contains("at least 2 blocks"),
        "{job}"
    );
    assert!(job["result"].is_null());
    assert_eq!(counts(&lab).await, before, "a failed diagnosis is stored");

    // A flat output: failed, with the finder's message.
    let flat: String = std::iter::once("t,u,y\n".to_owned())
        .chain((0..12_500).map(|k| {
            format!(
                "{},{},1.0\n",
                k as f64 / FS_HZ,
                5.0 + (k as f64 * 1e-3).sin()
            )
        }))
        .collect();
    let flat = upload(&lab, "flat", flat.into_bytes()).await;
    let (s, job) = lab
        .post("/api/jobs", &ask(json!({"recording_id": flat})))
        .await;
    assert_eq!(s, 202, "{job}");
    let job = wait_job(&lab, job["id"].as_i64().unwrap()).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert!(job["error"].as_str().unwrap().contains("flat"), "{job}");
    assert_eq!(counts(&lab).await.2, 0);

    // Unknown diagnoses.
    let (s, _) = lab.get("/api/diagnoses/5").await;
    assert_eq!(s, 404);
    let (s, _) = lab.get("/api/diagnoses/5/plot/residual.svg").await;
    assert_eq!(s, 404);
    let r = lab
        .http
        .delete(lab.url("/api/diagnoses/5"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    let (s, v) = lab.get("/api/diagnoses?limit=0").await;
    assert_eq!((s, field(&v)), (400, "limit"), "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_finished_runs_recording_can_be_diagnosed() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let (s, run) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": "sine:amp_um=2.5,offset_um=2.5,freq_hz=2,phase_rad=-1.5707963267948966",
                    "duration_s": 2.2, "extra_physics": "gain_error:factor=1.05"}),
        )
        .await;
    assert_eq!(s, 201, "{run}");
    let run_id = run["id"].as_i64().unwrap();
    let (s, v) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "diagnose", "model_id": model, "run_id": run_id}),
        )
        .await;
    assert_eq!((s, field(&v)), (409, "run_id"), "{v}");
    lab.wait_run(run_id).await;
    let (s, job) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "diagnose", "model_id": model, "run_id": run_id}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let job = wait_job(&lab, job["id"].as_i64().unwrap()).await;
    assert_eq!(job["status"], "done", "{job}");
    let did = job["result"]["diagnosis_id"].as_i64().unwrap();
    let (s, d) = lab.get(&format!("/api/diagnoses/{did}")).await;
    assert_eq!(s, 200, "{d}");
    assert_eq!(d["run_id"].as_i64(), Some(run_id));
    assert!(d["recording_id"].is_null());
    let (s, ct, _) = image(&lab, &format!("/api/diagnoses/{did}/plot/overlay.svg")).await;
    assert_eq!((s, ct.as_str()), (200, "image/svg+xml"));
}

/// A tune job on a model with a found 3-sample delay (as "Accept and retune" starts
/// it): 000's MPC+I is retuned there, the pick is stored as a new configuration with a
/// longer horizon, and the report says it tracks better within the margins. Bad
/// requests are refused up front naming the field, and store nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tune_job_stores_the_retuned_controller_and_its_report() {
    let lab = Lab::start(false).await;
    let delayed = Model::from_json(&example("ming2018-stage").to_string())
        .unwrap()
        .with_extra(&[control::model::ExtensionSpec::InputDelay { samples: 3 }])
        .unwrap();
    let model = store_model(
        &lab,
        "delayed",
        serde_json::from_str(&delayed.to_json()).unwrap(),
    )
    .await;
    let open = json!({"name": "ol", "config": example("open-loop")});
    let (_, open) = lab.post("/api/configs", &open).await;
    let (s, config) = lab
        .post(
            "/api/configs",
            &json!({"name": "mpc-i", "config": example("mpc-i")}),
        )
        .await;
    assert_eq!(s, 201, "{config}");
    let request = |over: Value| {
        let mut r = json!({"kind": "tune", "model_id": model, "config_id": config["id"],
                           "references": ["sine:amp_um=2,freq_hz=10,offset_um=5",
                                          "sine:amp_um=2,freq_hz=20,offset_um=5"]});
        for (k, v) in over.as_object().unwrap() {
            r[k] = v.clone();
        }
        r
    };
    let before = lab.totals().await;
    for (over, named) in [
        (json!({"config_id": 999}), "config_id"),
        (json!({"config_id": open["id"]}), "config_id"),
        (json!({"model_id": 999}), "model_id"),
        (json!({"min_gm_db": 200}), "min_gm_db"),
        (json!({"references": ["bogus:x=1"]}), "references"),
        (json!({"duration_s": -1}), "config_id"),
    ] {
        let (s, v) = lab.post("/api/jobs", &request(over.clone())).await;
        assert_eq!((s, field(&v)), (422, named), "{over}: {v}");
    }
    assert_eq!(lab.totals().await, before);

    let (s, job) = lab.post("/api/jobs", &request(json!({}))).await;
    assert_eq!(s, 202, "{job}");
    let job = wait_job(&lab, job["id"].as_i64().unwrap()).await;
    assert_eq!(job["status"], "done", "{job}");
    let result = &job["result"];
    let report: api::tune::TuneReport = serde_json::from_value(result["report"].clone()).unwrap();
    let best = report.best.clone().unwrap();
    assert!(
        best.cost.unwrap() < 0.5 * report.base.cost.unwrap(),
        "{report:?}"
    );
    assert!(best.gm_db.unwrap() >= 6.0 && best.pm_deg.unwrap() >= 45.0);
    let id = result["config_id"].as_i64().unwrap();
    let (s, stored) = lab.get(&format!("/api/configs/{id}")).await;
    assert_eq!(s, 200, "{stored}");
    assert_eq!(stored["name"], "mpc-i (tuned)");
    let api::tune::TunedGains::Mpc { np, .. } = best.gains else {
        panic!("{best:?}")
    };
    assert_eq!(stored["config"]["controller"]["np"], np);
    assert!(np > 4);
}
