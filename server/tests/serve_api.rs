//! The lab server over real HTTP and WebSocket on loopback, with a real SQLite file:
//! every endpoint's happy path, its bad inputs (each answered with the documented
//! status and a message naming the field, and leaving the database unchanged), runs
//! with their recordings, live frames and comparison tables, share links and tokens.

mod common;

use common::{Lab, example};
use futures_util::StreamExt;
use serde_json::{Value, json};

const REFERENCE: &str = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966";

fn field(v: &Value) -> &str {
    v["field"].as_str().unwrap_or("")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stages_are_created_listed_paged_renamed_and_deleted() {
    let lab = Lab::start(false).await;
    for i in 0..5 {
        let (s, v) = lab
            .post(
                "/api/stages",
                &json!({"name": format!("stage {i}"), "description": "P-753"}),
            )
            .await;
        assert_eq!(s, 201, "{v}");
    }
    let (s, page) = lab.get("/api/stages?limit=2&offset=3").await;
    assert_eq!(s, 200);
    assert_eq!(page["total"], 5);
    let names: Vec<&str> = page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["stage 3", "stage 4"]);
    let id = page["items"][0]["id"].as_i64().unwrap();
    let r = lab
        .http
        .put(lab.url(&format!("/api/stages/{id}")))
        .json(&json!({"name": "renamed"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let (s, v) = lab.get(&format!("/api/stages/{id}")).await;
    assert_eq!((s, v["name"].as_str()), (200, Some("renamed")));
    let r = lab
        .http
        .delete(lab.url(&format!("/api/stages/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (s, v) = lab.get(&format!("/api/stages/{id}")).await;
    assert_eq!(s, 404, "{v}");
    assert!(v["error"].as_str().unwrap().contains("no stage"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_name_the_field_and_change_nothing() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let before = lab.totals().await;

    // Stages: empty name, taken name, unknown key, not JSON, bad paging.
    let (s, v) = lab.post("/api/stages", &json!({"name": "  "})).await;
    assert_eq!((s, field(&v)), (422, "name"), "{v}");
    let (s, v) = lab.post("/api/stages", &json!({"name": "bench"})).await;
    assert_eq!((s, field(&v)), (409, "name"), "{v}");
    let (s, v) = lab
        .post("/api/stages", &json!({"name": "x", "colour": 1}))
        .await;
    assert_eq!(s, 400, "{v}");
    assert!(v["error"].as_str().unwrap().contains("colour"), "{v}");
    let (s, v) = lab.post_raw("/api/stages", b"{\"name\": ".to_vec()).await;
    assert_eq!((s, field(&v)), (400, "name"), "{v}");
    let (s, v) = lab.post_raw("/api/stages", b"nonsense".to_vec()).await;
    assert_eq!((s, field(&v)), (400, "body"), "{v}");
    let (s, v) = lab.get("/api/stages?limit=0").await;
    assert_eq!((s, field(&v)), (400, "limit"), "{v}");
    assert_eq!(v["allowed"], "1 <= limit <= 500");

    // Models: an unknown hysteresis kind.
    let mut m = example("ming2018-stage");
    m["hysteresis"]["kind"] = json!("thermal");
    let (s, v) = lab
        .post("/api/models", &json!({"name": "m", "model": m}))
        .await;
    assert_eq!((s, field(&v)), (422, "model.hysteresis.kind"), "{v}");
    assert!(v["error"].as_str().unwrap().contains("thermal"), "{v}");

    // Controller gains: NaN (not JSON), NaN as text, Np < Nc, R0 < 0, Np = 10000.
    let nan = br#"{"name": "c", "config": {"format": "piezolab.controller/1", "controller": {"kind": "mpc", "np": 4, "nc": 3, "q0": NaN, "r0": 0.1}}}"#;
    let (s, v) = lab.post_raw("/api/configs", nan.to_vec()).await;
    assert_eq!(s, 400, "{v}");
    assert_eq!(field(&v), "config.controller.q0", "{v}");
    let with = |key: &str, value: Value| {
        let mut c = example("mpc-i");
        c["controller"][key] = value;
        json!({"name": "c", "config": c})
    };
    // (Inside the tagged `controller` the reader knows the object, not the key.)
    let (s, v) = lab.post("/api/configs", &with("q0", json!("NaN"))).await;
    assert_eq!(s, 422, "{v}");
    assert!(field(&v).starts_with("config.controller"), "{v}");
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("\"NaN\", expected f64"),
        "{v}"
    );
    let (s, v) = lab.post("/api/configs", &with("nc", json!(5))).await;
    assert_eq!((s, field(&v)), (422, "config.nc"), "{v}");
    assert!(v["allowed"].as_str().unwrap().contains("np"), "{v}");
    let (s, v) = lab.post("/api/configs", &with("r0", json!(-0.1))).await;
    assert_eq!(s, 422, "{v}");
    assert!(field(&v).ends_with("r0"), "{v}");
    let (s, v) = lab.post("/api/configs", &with("np", json!(10000))).await;
    assert_eq!((s, field(&v)), (422, "config.np"), "{v}");
    assert!(v["allowed"].as_str().unwrap().contains("np <="), "{v}");

    // Runs: bad duration, bad reference, missing model, unknown backend.
    let run = |patch: Value| {
        let mut r = json!({"stage_id": stage, "model_id": model, "config_id": config,
                           "reference": REFERENCE, "duration_s": 0.2});
        for (k, v) in patch.as_object().unwrap() {
            r[k] = v.clone();
        }
        r
    };
    let (s, v) = lab
        .post("/api/runs", &run(json!({"duration_s": -1.0})))
        .await;
    assert_eq!((s, field(&v)), (422, "duration_s"), "{v}");
    let (s, v) = lab
        .post("/api/runs", &run(json!({"reference": "sine:amp_um=1"})))
        .await;
    assert_eq!((s, field(&v)), (422, "reference"), "{v}");
    let (s, v) = lab.post("/api/runs", &run(json!({"model_id": 999}))).await;
    assert_eq!((s, field(&v)), (422, "model_id"), "{v}");
    let (s, v) = lab
        .post("/api/runs", &run(json!({"backend": "tcp://x"})))
        .await;
    assert_eq!((s, field(&v)), (422, "backend"), "{v}");
    let (s, v) = lab
        .post("/api/runs", &run(json!({"extra_physics": "warp:speed=9"})))
        .await;
    assert_eq!((s, field(&v)), (422, "extra_physics"), "{v}");

    // Uploads: malformed CSV, no mapping, oversized.
    let (s, v) = lab
        .post_raw(
            "/api/recordings?name=r&format=csv&time=t&input=u&output=y",
            b"t,u,y\n0,1,2\n0.001,x,3\n0.002,1,2\n".to_vec(),
        )
        .await;
    assert_eq!(s, 422, "{v}");
    assert!(v["error"].as_str().unwrap().contains("line 3"), "{v}");
    let (s, v) = lab
        .post_raw(
            "/api/recordings?name=r&format=csv&input=u&output=y",
            b"u,y\n".to_vec(),
        )
        .await;
    assert_eq!((s, field(&v)), (422, "time"), "{v}");
    let big = vec![b'1'; server::serve::UPLOAD_LIMIT_BYTES + 1];
    let (s, v) = lab
        .post_raw(
            "/api/recordings?name=r&format=csv&time=t&input=u&output=y",
            big,
        )
        .await;
    assert_eq!((s, field(&v)), (413, "body"), "{v}");
    let (s, v) = lab
        .post_raw(
            "/api/stages",
            vec![b' '; server::serve::JSON_LIMIT_BYTES + 1],
        )
        .await;
    assert_eq!(s, 413, "{v}");

    // Unknown things: 404 with a JSON body.
    let (s, v) = lab.get("/api/runs/12345").await;
    assert_eq!(s, 404, "{v}");
    let (s, v) = lab.get("/api/nothing").await;
    assert_eq!(s, 404, "{v}");

    assert_eq!(
        lab.totals().await,
        before,
        "a refused request changed the database"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulated_run_is_recorded_streamed_compared_and_shared() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "ff-mpc-i").await;
    let (s, c2) = lab
        .post(
            "/api/configs",
            &json!({"name": "mpc", "config": example("mpc")}),
        )
        .await;
    assert_eq!(s, 201, "{c2}");
    let start = |config_id: i64, duration_s: f64| {
        json!({"stage_id": stage, "model_id": model, "config_id": config_id,
               "reference": REFERENCE, "duration_s": duration_s})
    };
    let (s, run) = lab.post("/api/runs", &start(config, 1.0)).await;
    assert_eq!(s, 201, "{run}");
    let id = run["id"].as_i64().unwrap();
    assert_eq!(run["status"], "running");
    assert_eq!(run["sample_rate_hz"], 5000.0);

    // A second run on the same stage while the first goes on: 409.
    let (s, v) = lab.post("/api/runs", &start(config, 1.0)).await;
    assert_eq!((s, field(&v)), (409, "stage_id"), "{v}");

    // Live frames: numbered from 0, buckets of the run, an end frame last.
    let ws = lab.base.replace("http://", "ws://") + &format!("/api/runs/{id}/live");
    let (mut socket, _) = tokio_tungstenite::connect_async(ws)
        .await
        .expect("ws connects");
    let mut seqs = Vec::new();
    let mut buckets = 0usize;
    let mut end = None;
    while let Some(msg) = socket.next().await {
        let msg = msg.unwrap();
        if !msg.is_binary() {
            continue;
        }
        let frame = api::live::decode(&msg.into_data()).expect("frames decode");
        seqs.push(frame.seq());
        assert_eq!(frame.run_id(), id);
        match frame {
            api::live::LiveFrame::Buckets { buckets: b, .. } => {
                for x in &b {
                    assert!(x.y.min <= x.y.mean && x.y.mean <= x.y.max);
                }
                buckets += b.len();
            }
            api::live::LiveFrame::End { status, .. } => {
                end = Some(status);
                break;
            }
            api::live::LiveFrame::Status { .. } => {}
        }
    }
    assert_eq!(end.as_deref(), Some("completed"));
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
    // 50 samples per bucket; the client joined a little after the start.
    assert!(
        buckets > 60 && buckets <= 5000 / 50 + 10,
        "{buckets} buckets"
    );

    let run = lab.wait_run(id).await;
    assert_eq!(run["status"], "completed", "{run}");
    let n = run["samples"].as_i64().unwrap();
    assert!(n >= 5000, "{run}");
    let m = &run["metrics"];
    assert!(m["rmse_um"].as_f64().unwrap() < 0.05, "{run}");
    assert!(m["j_m_um"].as_f64().is_some(), "{run}");

    // The recording, three ways.
    let csv = lab
        .http
        .get(lab.url(&format!("/api/runs/{id}/recording?format=csv")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,r,u,y"));
    assert_eq!(lines.count() as i64, n);
    let (s, json_rec) = lab
        .get(&format!("/api/runs/{id}/recording?format=json"))
        .await;
    assert_eq!(s, 200);
    assert!(json_rec.to_string().contains("\"y\""));
    let mat = lab
        .http
        .get(lab.url(&format!("/api/runs/{id}/recording?format=mat")))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let back = server::recording::mat::read(
        &mat,
        &server::recording::Mapping::time_column("t", "u", "y"),
    )
    .expect("the .mat reads back");
    assert_eq!(back.len() as i64, n);
    // Plots: PNG of the asked size, SVG with the title; a wrong kind names the allowed ones.
    let png = lab
        .http
        .get(lab.url(&format!(
            "/api/runs/{id}/plot/trace.png?width=640&height=360"
        )))
        .send()
        .await
        .unwrap();
    assert_eq!(png.status(), 200);
    assert_eq!(png.headers()["content-type"], "image/png");
    let png = png.bytes().await.unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // IHDR: width and height, big-endian, at bytes 16..24.
    assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 640);
    assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 360);
    for kind in ["error", "hysteresis"] {
        let svg = lab
            .http
            .get(lab.url(&format!("/api/runs/{id}/plot/{kind}.svg")))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains(&format!("run {id}")),
            "{kind}"
        );
    }
    let (s, v) = lab.get(&format!("/api/runs/{id}/plot/bode.svg")).await;
    assert_eq!((s, field(&v)), (404, "plot"), "{v}");
    let (s, v) = lab
        .get(&format!("/api/runs/{id}/plot/trace.png?width=50"))
        .await;
    assert_eq!(s, 422, "{v}");
    assert!(v["error"].as_str().unwrap().contains("width"), "{v}");
    let bode = lab
        .http
        .get(lab.url(&format!("/api/models/{model}/bode?format=svg")))
        .send()
        .await
        .unwrap();
    assert_eq!(bode.status(), 200);
    assert!(bode.text().await.unwrap().contains("Bode"));

    let (s, report) = lab.get(&format!("/api/runs/{id}/report")).await;
    assert_eq!(
        (s, report["format"].as_str()),
        (200, Some("piezolab.run-report/1"))
    );

    // A second run (MPC alone), then the comparison table.
    let (s, run2) = lab
        .post("/api/runs", &start(c2["id"].as_i64().unwrap(), 1.0))
        .await;
    assert_eq!(s, 201, "{run2}");
    let id2 = run2["id"].as_i64().unwrap();
    assert_eq!(lab.wait_run(id2).await["status"], "completed");
    let (s, table) = lab.get(&format!("/api/comparison?runs={id},{id2}")).await;
    assert_eq!(s, 200, "{table}");
    let rmse = table["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["key"] == "rmse_um")
        .unwrap();
    // FF+MPC+I tracks better than MPC alone (000 Table 2's order).
    assert_eq!(rmse["best"], 0, "{table}");
    let md = lab
        .http
        .get(lab.url(&format!("/api/comparison?runs={id},{id2}&format=md")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(md.contains("| RMSE") && md.contains("**"), "{md}");
    let csv = lab
        .http
        .get(lab.url(&format!("/api/comparison?runs={id},{id2}&format=csv")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(csv.starts_with("metric,"), "{csv}");
    let (s, v) = lab.get(&format!("/api/comparison?runs={id},x")).await;
    assert_eq!((s, field(&v)), (400, "runs"), "{v}");

    // Share the comparison; read it with the token alone; revoke it.
    let (s, share) = lab
        .post(
            "/api/shares",
            &json!({"kind": "comparison", "run_ids": [id, id2]}),
        )
        .await;
    assert_eq!(s, 201, "{share}");
    let token = share["token"].as_str().unwrap().to_owned();
    assert_eq!(token.len(), 32, "128 bits as hex");
    let (s, view) = lab.get(&format!("/api/share/{token}")).await;
    assert_eq!(s, 200, "{view}");
    assert_eq!(view["runs"].as_array().unwrap().len(), 2);
    let page = lab
        .http
        .get(lab.url(&format!("/share/{token}")))
        .send()
        .await
        .unwrap();
    assert_eq!(page.status(), 200);
    let html = page.text().await.unwrap();
    assert!(
        html.contains("Comparison of runs") && html.contains("<b>"),
        "{html}"
    );
    let (s, list) = lab.get("/api/shares").await;
    assert_eq!(s, 200);
    assert!(
        list[0]["token"].is_null(),
        "tokens are shown only at creation"
    );
    let share_id = share["id"].as_i64().unwrap();
    let r = lab
        .http
        .delete(lab.url(&format!("/api/shares/{share_id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (s, _) = lab.get(&format!("/api/share/{token}")).await;
    assert_eq!(s, 404);

    // Runs cannot be deleted while running, can afterwards.
    let r = lab
        .http
        .delete(lab.url(&format!("/api/runs/{id2}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_and_estop_end_a_run_and_keep_its_samples() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    for (cmd, status) in [("stop", "stopped"), ("estop", "aborted")] {
        let (s, run) = lab
            .post(
                "/api/runs",
                &json!({"stage_id": stage, "model_id": model, "config_id": config,
                        "reference": REFERENCE, "duration_s": 60.0}),
            )
            .await;
        assert_eq!(s, 201, "{run}");
        let id = run["id"].as_i64().unwrap();
        tokio::time::sleep(std::time::Duration::from_millis(400)).await;
        let (s, ended) = lab.post(&format!("/api/runs/{id}/{cmd}"), &json!({})).await;
        assert_eq!(s, 200, "{ended}");
        assert_eq!(ended["status"], status, "{ended}");
        assert!(ended["samples"].as_i64().unwrap() > 500, "{ended}");
        let (s, v) = lab.post(&format!("/api/runs/{id}/stop"), &json!({})).await;
        assert_eq!(s, 409, "{v}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gains_change_during_a_run_and_the_change_is_logged() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let (s, run) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": REFERENCE, "duration_s": 60.0}),
        )
        .await;
    assert_eq!(s, 201, "{run}");
    let id = run["id"].as_i64().unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let mut higher = example("mpc-i");
    higher["controller"]["integral"]["ki"] = json!(800.0);
    let (s, v) = lab
        .post(
            &format!("/api/runs/{id}/config"),
            &json!({"config": higher}),
        )
        .await;
    assert_eq!(s, 200, "{v}");
    // Refused gains change nothing and the run goes on.
    let mut bad = example("mpc-i");
    bad["controller"]["nc"] = json!(9);
    let (s, v) = lab
        .post(&format!("/api/runs/{id}/config"), &json!({"config": bad}))
        .await;
    assert_eq!((s, field(&v)), (422, "config.nc"), "{v}");
    let (s, v) = lab
        .post(&format!("/api/runs/{id}/config"), &json!({}))
        .await;
    assert_eq!((s, field(&v)), (422, "config_id"), "{v}");
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let (s, ended) = lab.post(&format!("/api/runs/{id}/stop"), &json!({})).await;
    assert_eq!(
        (s, ended["status"].as_str()),
        (200, Some("stopped")),
        "{ended}"
    );
    let (s, events) = lab.get(&format!("/api/runs/{id}/events")).await;
    assert_eq!(s, 200);
    let kinds: Vec<&str> = events
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["swap", "stop"]);
    assert_eq!(events[0]["detail"]["controller"]["integral"]["ki"], 800.0);
    let (s, v) = lab
        .post(
            &format!("/api/runs/{id}/config"),
            &json!({"config_id": config}),
        )
        .await;
    assert_eq!(s, 409, "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recordings_upload_and_download_as_csv_json_and_mat() {
    let lab = Lab::start(false).await;
    let csv = "t,u,y\n0,0,0\n0.0002,1.5,0.1\n0.0004,3,0.4\n";
    let (s, rec) = lab
        .post_raw(
            "/api/recordings?name=sweep&format=csv&time=t&input=u&output=y",
            csv.as_bytes().to_vec(),
        )
        .await;
    assert_eq!(s, 201, "{rec}");
    assert_eq!(rec["n_samples"], 3);
    assert_eq!(rec["sample_rate_hz"], 5000.0);
    let id = rec["id"].as_i64().unwrap();
    let text = lab
        .http
        .get(lab.url(&format!("/api/recordings/{id}/data?format=csv")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(text, "t,u,y\n0.0,0.0,0.0\n0.0002,1.5,0.1\n0.0004,3.0,0.4\n");
    let mat = lab
        .http
        .get(lab.url(&format!("/api/recordings/{id}/data?format=mat")))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    // The .mat goes back in as an upload and comes out the same.
    let (s, rec2) = lab
        .post_raw(
            "/api/recordings?name=again&format=mat&time=t&input=u&output=y",
            mat.to_vec(),
        )
        .await;
    assert_eq!(s, 201, "{rec2}");
    let (s, j) = lab
        .get(&format!("/api/recordings/{}/data?format=json", rec2["id"]))
        .await;
    assert_eq!(s, 200);
    assert!(j.to_string().contains("1.5"), "{j}");
    let (s, page) = lab.get("/api/recordings").await;
    assert_eq!((s, page["total"].as_i64()), (200, Some(2)));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn off_loopback_changes_need_an_api_token_and_a_share_token_is_not_one() {
    let lab = Lab::start(true).await;
    let (s, status) = lab.get("/api/status").await;
    assert_eq!((s, status["token_required"].as_bool()), (200, Some(true)));
    let (s, v) = lab.post("/api/stages", &json!({"name": "bench"})).await;
    assert_eq!((s, field(&v)), (401, "Authorization"), "{v}");
    let (s, _) = lab.get("/api/stages").await;
    assert_eq!(s, 401);

    let pool = server::serve::db::open(lab.dir.path()).await.unwrap();
    let (_, token) = server::serve::auth::create_api_token(&pool, "test")
        .await
        .unwrap();
    let auth = |r: reqwest::RequestBuilder, t: &str| r.bearer_auth(t);
    let post =
        |path: &str, body: Value, t: &str| auth(lab.http.post(lab.url(path)).json(&body), t).send();
    let r = post("/api/stages", json!({"name": "bench"}), &token)
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let stage = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let r = post(
        "/api/models",
        json!({"name": "m", "model": example("ming2018-stage")}),
        &token,
    )
    .await
    .unwrap();
    let model = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let r = post(
        "/api/configs",
        json!({"name": "c", "config": example("mpc-i")}),
        &token,
    )
    .await
    .unwrap();
    let config = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    let run = json!({"stage_id": stage, "model_id": model, "config_id": config,
                     "reference": REFERENCE, "duration_s": 0.2});
    let r = post("/api/runs", run.clone(), &token).await.unwrap();
    assert_eq!(r.status(), 201);
    let id = r.json::<Value>().await.unwrap()["id"].as_i64().unwrap();
    for _ in 0..100 {
        let r = auth(lab.http.get(lab.url(&format!("/api/runs/{id}"))), &token)
            .send()
            .await
            .unwrap();
        if r.json::<Value>().await.unwrap()["status"] != "running" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    let r = post("/api/shares", json!({"kind": "run", "run_id": id}), &token)
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let share = r.json::<Value>().await.unwrap()["token"]
        .as_str()
        .unwrap()
        .to_owned();

    // The share token reads the shared run, without an API token ...
    let (s, view) = lab.get(&format!("/api/share/{share}")).await;
    assert_eq!(s, 200, "{view}");
    let page = lab
        .http
        .get(lab.url(&format!("/share/{share}")))
        .send()
        .await
        .unwrap();
    assert_eq!(page.status(), 200);
    // ... and moves nothing.
    let r = post("/api/runs", run, &share).await.unwrap();
    assert_eq!(r.status(), 401);
    let r = lab
        .http
        .get(lab.url("/api/runs"))
        .bearer_auth(&share)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
    // Where a header cannot be set (a browser's WebSocket), the query carries the token.
    let r = lab
        .http
        .get(lab.url(&format!("/api/runs/{id}?access_token={token}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let r = lab
        .http
        .get(lab.url(&format!("/api/runs/{id}?access_token={share}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_describes_every_endpoint() {
    let lab = Lab::start(false).await;
    let (s, doc) = lab.get("/api/openapi.json").await;
    assert_eq!(s, 200);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    for p in [
        "/api/stages",
        "/api/stages/{id}",
        "/api/models",
        "/api/configs/{id}",
        "/api/runs",
        "/api/runs/{id}/stop",
        "/api/runs/{id}/estop",
        "/api/runs/{id}/recording",
        "/api/runs/{id}/live",
        "/api/comparison",
        "/api/recordings",
        "/api/shares",
        "/api/share/{token}",
    ] {
        assert!(paths.contains_key(p), "{p} is missing");
    }
    assert!(doc["components"]["schemas"]["RunIn"].is_object());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_identification_job_fits_a_stored_recording_and_stores_the_model() {
    let lab = Lab::start(false).await;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/real-piezo-5khz/recording.csv");
    let bytes = std::fs::read(&path).unwrap();
    let (s, rec) = lab
        .post_raw(
            "/api/recordings?name=real&format=csv&time=t&input=u&output=y",
            bytes.clone(),
        )
        .await;
    assert_eq!(s, 201, "{rec}");
    let rid = rec["id"].as_i64().unwrap();
    let before = lab.totals().await;
    for (patch, status, f) in [
        (json!({"operators": 0}), 422, "operators"),
        (json!({"recording_id": 999}), 422, "recording_id"),
        (json!({"input": "volts"}), 422, "input"),
        (json!({"output_offset": "sometimes"}), 422, "output_offset"),
        (json!({"weights": "wiggly"}), 422, "weights"),
        (json!({"weights": "plain", "nonneg": true}), 422, "nonneg"),
        (json!({"fit_from_s": 9.0, "fit_to_s": 1.0}), 422, "fit_to_s"),
        (json!({"colour": 1}), 400, ""),
    ] {
        let mut body = json!({"kind": "identify_hysteresis", "recording_id": rid, "name": "pi"});
        for (k, v) in patch.as_object().unwrap() {
            body[k] = v.clone();
        }
        let (s, v) = lab.post("/api/jobs", &body).await;
        assert_eq!(s, status, "{patch}: {v}");
        if !f.is_empty() {
            assert_eq!(field(&v), f, "{v}");
        }
    }
    assert_eq!(lab.totals().await, before);

    let (s, job) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "identify_hysteresis", "recording_id": rid, "name": "real P-I",
                    "operators": 10, "output_offset": "fit",
                    "fit_from_s": 3.2572, "fit_to_s": 6.2572}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let id = job["id"].as_i64().unwrap();
    let mut job = job;
    for _ in 0..300 {
        let (_, j) = lab.get(&format!("/api/jobs/{id}")).await;
        job = j;
        if job["status"] == "done" || job["status"] == "failed" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!(job["status"], "done", "{job}");
    assert_eq!(job["progress"], 1.0);
    let result = &job["result"];
    // The same procedure as `piezolab identify hysteresis`, in-process: same numbers.
    let mapping = server::recording::Mapping::time_column("t", "u", "y");
    let local = server::recording::csv::read(&bytes, &mapping).unwrap();
    let (u, y) = (local.values("u").unwrap(), local.values("y").unwrap());
    let k = |t: f64| ((t - local.t0_s()) * local.sample_rate_hz()).round() as usize;
    let req = server::identify::HysteresisRequest {
        operators: 10,
        window: k(3.2572)..k(6.2572),
        output_offset: server::identify::OutputOffset::Fit,
        weights: server::identify::WeightsChoice::Auto,
        base: None,
        input_min: None,
        input_max: None,
        input_unit: "V".into(),
        output_unit: "um".into(),
    };
    let o = server::identify::identify_hysteresis(&local, u, y, &req).unwrap();
    assert_eq!(result["fit_rmse_pct"].as_f64().unwrap(), o.fit_rmse_pct);
    // The job's figures carry the conditioning, the weights method and its reason.
    assert_eq!(result["cond"].as_f64().unwrap(), o.cond);
    assert_eq!(result["weights_method"], o.weights_method.name());
    assert!(!result["weights_reason"].as_str().unwrap().is_empty());
    assert!(result["warnings"].is_array() && result["start_source"].is_string());
    let v = result["validation_rmse_pct"].as_f64().unwrap();
    assert_eq!(Some(v), o.validation_rmse_pct);
    // The published figure of issue 3: 0.84 % of range on the held-out cycles (< 1 %).
    assert!(v < 1.0, "{v}");
    let (s, model) = lab
        .get(&format!("/api/models/{}", result["model_id"]))
        .await;
    assert_eq!(s, 200, "{model}");
    assert_eq!(model["provenance"]["recording_id"], rid);
    assert_eq!(model["model"]["hysteresis"]["kind"], "prandtl_ishlinskii");
    let svg = lab
        .http
        .get(lab.url(&format!(
            "/api/recordings/{rid}/hysteresis?model_id={}",
            result["model_id"]
        )))
        .send()
        .await
        .unwrap();
    assert_eq!(svg.status(), 200);
    let svg = svg.text().await.unwrap();
    assert!(
        svg.contains("measured") && svg.contains("model") && svg.contains("u (V)"),
        "{svg:.300}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_noise_run_measures_the_closed_loop_bandwidth() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("P-753", "yang2014-stage", "pi-hc").await;
    let (s, run) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": "noise:band_hz=3000,rms_um=0.5,seed=1,offset_um=10", "duration_s": 2.0}),
        )
        .await;
    assert_eq!(s, 201, "{run}");
    let id = run["id"].as_i64().unwrap();
    let run = lab.wait_run(id).await;
    let b = run["metrics"]["bandwidth_hz"].as_f64().unwrap();
    // `piezolab reproduce yang2014` measures 91.42 Hz for 001's PI+HC (Kp 0.7,
    // Ki 1000) by the same procedure on a 4 s record, and its linear closed loop has
    // 93.45 Hz (001 §4.3 publishes 102 Hz); 8192-sample segments resolve 2.4 Hz bins.
    assert!((b - 91.42).abs() < 2.5, "{b} Hz");
    assert!((b - 93.45).abs() < 0.05 * 93.45, "{b} Hz");
    let (s, table) = lab.get(&format!("/api/comparison?runs={id}")).await;
    assert_eq!(s, 200);
    assert!(
        table["rows"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["key"] == "bandwidth_hz"),
        "{table}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_graceful_shutdown_stops_the_run_and_keeps_every_sample() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let (s, run) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": REFERENCE, "duration_s": 60.0}),
        )
        .await;
    assert_eq!(s, 201, "{run}");
    let id = run["id"].as_i64().unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    let dir = lab.shutdown().await;
    let lab = Lab::start_in(dir, false).await;
    let (s, run) = lab.get(&format!("/api/runs/{id}")).await;
    assert_eq!(s, 200);
    assert_eq!(run["status"], "stopped", "{run}");
    let n = run["samples"].as_i64().unwrap();
    assert!(n > 1000, "{run}");
    let csv = lab
        .http
        .get(lab.url(&format!("/api/runs/{id}/recording")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(csv.lines().count() as i64, n + 1);
    // The ramp to the safe output is in the recording: the last command is 0 V.
    let last = csv.lines().last().unwrap();
    assert_eq!(last.split(',').nth(2), Some("0.0"), "{last}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn models_configs_and_recordings_are_replaced_listed_and_deleted() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc").await;
    // A configuration's gains are replaced, validated like a new one.
    let mut c = example("mpc");
    c["controller"]["np"] = json!(6);
    let r = lab
        .http
        .put(lab.url(&format!("/api/configs/{config}")))
        .json(&json!({"name": "mpc np 6", "config": c}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let (_, got) = lab.get(&format!("/api/configs/{config}")).await;
    assert_eq!(got["config"]["controller"]["np"], 6);
    assert_eq!(got["kind"], "mpc");
    c["controller"]["np"] = json!(0);
    let r = lab
        .http
        .put(lab.url(&format!("/api/configs/{config}")))
        .json(&json!({"name": "bad", "config": c}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 422);
    let (_, got) = lab.get(&format!("/api/configs/{config}")).await;
    assert_eq!(got["name"], "mpc np 6", "a refused update changes nothing");
    // Lists filter and page.
    let (s, runs) = lab
        .get(&format!("/api/runs?stage_id={stage}&status=running"))
        .await;
    assert_eq!((s, runs["total"].as_i64()), (200, Some(0)));
    let (s, v) = lab.get("/api/runs?stage_id=abc").await;
    assert_eq!(s, 400, "{v}");
    let (s, jobs) = lab.get("/api/jobs").await;
    assert_eq!((s, jobs["total"].as_i64()), (200, Some(0)));
    // A stage with runs cannot be deleted; models and configs can (runs keep their copies).
    let (s, run) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": REFERENCE, "duration_s": 0.1}),
        )
        .await;
    assert_eq!(s, 201, "{run}");
    let run_id = run["id"].as_i64().unwrap();
    lab.wait_run(run_id).await;
    let delete = |path: String| lab.http.delete(lab.url(&path)).send();
    assert_eq!(
        delete(format!("/api/stages/{stage}"))
            .await
            .unwrap()
            .status(),
        409
    );
    assert_eq!(
        delete(format!("/api/models/{model}"))
            .await
            .unwrap()
            .status(),
        204
    );
    assert_eq!(
        delete(format!("/api/configs/{config}"))
            .await
            .unwrap()
            .status(),
        204
    );
    assert_eq!(
        delete(format!("/api/models/{model}"))
            .await
            .unwrap()
            .status(),
        404
    );
    let (s, run) = lab.get(&format!("/api/runs/{run_id}")).await;
    assert_eq!(s, 200);
    assert!(
        run["model_id"].is_null() && run["config_id"].is_null(),
        "{run}"
    );
    let (s, rec) = lab
        .post_raw(
            "/api/recordings?name=r&format=csv&sample_rate_hz=5000&input=u&output=y",
            b"u,y\n0,0\n1,0.5\n2,1.5\n".to_vec(),
        )
        .await;
    assert_eq!(s, 201, "{rec}");
    let path = format!("/api/recordings/{}", rec["id"]);
    let (s, got) = lab.get(&path).await;
    assert_eq!((s, got["n_samples"].as_i64()), (200, Some(3)));
    assert_eq!(delete(path.clone()).await.unwrap().status(), 204);
    assert_eq!(lab.get(&path).await.0, 404);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_new_database_holds_the_papers_simulated_stages_once() {
    let dir = tempfile::tempdir().unwrap();
    let pool = server::serve::db::open(dir.path()).await.unwrap();
    assert!(server::serve::db::seed(&pool).await.unwrap());
    assert!(!server::serve::db::seed(&pool).await.unwrap(), "only once");
    drop(pool);
    let lab = common::Lab::start_in(dir, false).await;
    let (_, models) = lab.get("/api/models").await;
    assert_eq!(models["total"], 2);
    let rates: Vec<f64> = models["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["sample_rate_hz"].as_f64().unwrap())
        .collect();
    assert_eq!(rates, [5000.0, 20000.0]);
    let (_, stages) = lab.get("/api/stages").await;
    assert_eq!(stages["total"], 2);
    let (s, v) = lab
        .post(
            "/api/configs/validate",
            &json!({"name": "x", "config": example("ff-mpc-i")}),
        )
        .await;
    assert_eq!((s, v["kind"].as_str()), (200, Some("mpc")), "{v}");
    let mut bad = example("ff-mpc-i");
    bad["controller"]["nc"] = json!(6);
    let (s, v) = lab
        .post(
            "/api/configs/validate",
            &json!({"name": "x", "config": bad}),
        )
        .await;
    assert_eq!((s, field(&v)), (422, "config.nc"), "{v}");
    let (_, configs) = lab.get("/api/configs").await;
    assert_eq!(configs["total"], 0, "validation stores nothing");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dynamics_job_recovers_a_known_first_order_system() {
    let lab = Lab::start(false).await;
    // y(k+1) = 0.9 y(k) + 0.1 u(k), driven by white noise (xorshift, fixed seed).
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut csv = String::from("u,y\n");
    let mut y = 0.0f64;
    for _ in 0..65_536 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let u = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        csv.push_str(&format!("{u},{y}\n"));
        y = 0.9 * y + 0.1 * u;
    }
    let (s, rec) = lab
        .post_raw(
            "/api/recordings?name=noise&format=csv&sample_rate_hz=5000&input=u&output=y",
            csv.into_bytes(),
        )
        .await;
    assert_eq!(s, 201, "{rec}");
    let (s, v) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "identify_dynamics", "recording_id": rec["id"], "name": "g", "order": 0}),
        )
        .await;
    assert_eq!((s, field(&v)), (422, "order"), "{v}");
    let (s, job) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "identify_dynamics", "recording_id": rec["id"], "name": "first order",
                    "order": 1, "relative_degree": 1, "delay_samples": 0}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let id = job["id"].as_i64().unwrap();
    let mut job = job;
    for _ in 0..300 {
        job = lab.get(&format!("/api/jobs/{id}")).await.1;
        if job["status"] == "done" || job["status"] == "failed" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!(job["status"], "done", "{job}");
    let (_, model) = lab
        .get(&format!("/api/models/{}", job["result"]["model_id"]))
        .await;
    let d = &model["model"]["dynamics"];
    let pole = d["a"][0][0].as_f64().unwrap();
    let gain = d["b"][0].as_f64().unwrap() * d["c"][0].as_f64().unwrap();
    assert!((pole - 0.9).abs() < 1e-3, "pole {pole}");
    assert!((gain - 0.1).abs() < 1e-3, "b·c {gain}");
    assert!(
        job["result"]["min_coherence"].as_f64().unwrap() > 0.99,
        "{job}"
    );
    let svg = lab
        .http
        .get(lab.url(&format!(
            "/api/recordings/{}/bode?model_id={}",
            rec["id"], job["result"]["model_id"]
        )))
        .send()
        .await
        .unwrap();
    assert_eq!(svg.status(), 200);
    let svg = svg.text().await.unwrap();
    assert!(
        svg.contains("measured (H1") && svg.contains("model (linear part)"),
        "{svg:.300}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stored_recording_can_be_the_reference() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "ff-mpc-i").await;
    // A 0.5 s ramp from 0.5 to 4.5 V (000's sensor reads volts), sampled at the model's 5 kHz.
    let mut csv = String::from("r,y\n");
    for k in 0..2500 {
        csv.push_str(&format!("{},0\n", 0.5 + 4.0 * k as f64 / 2500.0));
    }
    let path = |rate: &str| {
        format!("/api/recordings?name=ramp&format=csv&sample_rate_hz={rate}&input=r&output=y")
    };
    let (s, rec) = lab.post_raw(&path("5000"), csv.clone().into_bytes()).await;
    assert_eq!(s, 201, "{rec}");
    let (_, slow) = lab.post_raw(&path("1000"), csv.clone().into_bytes()).await;
    let run = |reference: String, duration_s: f64| {
        json!({"stage_id": stage, "model_id": model, "config_id": config,
               "reference": reference, "duration_s": duration_s})
    };
    for (reference, why) in [
        ("recording:999".to_owned(), "no recording"),
        (format!("recording:{}:nope", rec["id"]), "no column `nope`"),
        (format!("recording:{}", slow["id"]), "1000 Hz"),
        ("recording:x".to_owned(), "not allowed"),
    ] {
        let (s, v) = lab.post("/api/runs", &run(reference.clone(), 1.0)).await;
        assert_eq!((s, field(&v)), (422, "reference"), "{reference}: {v}");
        assert!(
            v["error"].as_str().unwrap().contains(why),
            "{reference}: {v}"
        );
    }
    // Longer than the recording: the run follows the recording to its end.
    let (s, started) = lab
        .post("/api/runs", &run(format!("recording:{}", rec["id"]), 5.0))
        .await;
    assert_eq!(s, 201, "{started}");
    let done = lab.wait_run(started["id"].as_i64().unwrap()).await;
    assert_eq!(done["status"], "completed", "{done}");
    assert_eq!(done["reference"], format!("recording:{}:r", rec["id"]));
    let tracked = done["samples"].as_i64().unwrap();
    assert!((2500..2600).contains(&tracked), "{done}");
    assert!(
        done["metrics"]["rmse_um"].as_f64().unwrap() < 0.05,
        "{done}"
    );
    assert!(
        done["metrics"]["j_m_um"].is_null(),
        "no periodic metrics for a recorded reference"
    );
}

/// Starts a run of `config` on `stage` with `model` following [`REFERENCE`].
async fn post_run(
    lab: &Lab,
    (stage, model, config): (i64, i64, i64),
    duration_s: f64,
) -> (u16, Value) {
    let body = json!({"stage_id": stage, "model_id": model, "config_id": config,
                      "reference": REFERENCE, "duration_s": duration_s});
    lab.post("/api/runs", &body).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_machine_check_runs_as_a_job_and_never_beside_a_run() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;

    // Bad requests name the field and store no job.
    let (_, before) = lab.get("/api/jobs").await;
    for (body, field) in [
        (
            json!({"kind": "check_machine", "seconds": 120.0}),
            "seconds",
        ),
        (json!({"kind": "check_machine", "rate_hz": 0.0}), "rate_hz"),
    ] {
        let (s, v) = lab.post("/api/jobs", &body).await;
        assert_eq!(s, 422, "{v}");
        assert_eq!(v["field"], field, "{v}");
    }
    let (_, after) = lab.get("/api/jobs").await;
    assert_eq!(before["total"], after["total"]);

    // Not while a run goes on: the probe would take its CPU.
    let (s, run) = post_run(&lab, (stage, model, config), 60.0).await;
    assert_eq!(s, 201, "{run}");
    let run_id = run["id"].as_i64().unwrap();
    let (s, v) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "check_machine", "seconds": 1.0}),
        )
        .await;
    assert_eq!(s, 409, "{v}");
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains(&format!("runs {run_id}")),
        "{v}"
    );
    let (s, _) = lab
        .post(&format!("/api/runs/{run_id}/stop"), &json!({}))
        .await;
    assert_eq!(s, 200);

    // A 1 Hz rate (a 1 s period) no 0.5 s spin can miss: the check passes anywhere.
    let (s, job) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "check_machine", "seconds": 2.0, "rate_hz": 1.0}),
        )
        .await;
    assert_eq!(s, 202, "{job}");
    let job_id = job["id"].as_i64().unwrap();
    // No run starts while it goes on, and no second check.
    let (s, v) = post_run(&lab, (stage, model, config), 1.0).await;
    assert_eq!(s, 409, "{v}");
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains(&format!("job {job_id}")),
        "{v}"
    );
    let (s, _) = lab
        .post(
            "/api/jobs",
            &json!({"kind": "check_machine", "seconds": 1.0}),
        )
        .await;
    assert_eq!(s, 409);

    let done = loop {
        let (s, j) = lab.get(&format!("/api/jobs/{job_id}")).await;
        assert_eq!(s, 200);
        if j["status"] == "done" || j["status"] == "failed" {
            break j;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    };
    assert_eq!(done["status"], "done", "{done}");
    let r = &done["result"];
    assert_eq!(r["holds_rate"], true, "{r}");
    assert_eq!(r["period_us"], 1e6);
    // Two windows of 0.5 s spinning; the longest gap bounds the counts.
    let spun = r["probe"]["spun_s"].as_f64().unwrap();
    assert!((0.95..=2.5).contains(&spun), "{spun}");
    let longest_us = r["probe"]["max_gap_ns"].as_f64().unwrap() / 1000.0;
    for g in r["gaps"].as_array().unwrap() {
        let over = g["over_us"].as_f64().unwrap();
        assert_eq!(g["count"].as_u64().unwrap() > 0, longest_us > over, "{g}");
    }
    assert!(
        r["verdict"]
            .as_str()
            .unwrap()
            .starts_with("no gap longer than")
    );

    // Once it has ended, runs start again.
    let (s, run) = post_run(&lab, (stage, model, config), 0.2).await;
    assert_eq!(s, 201, "{run}");
    lab.wait_run(run["id"].as_i64().unwrap()).await;
}
