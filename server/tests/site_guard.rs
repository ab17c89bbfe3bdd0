//! The server on loopback, attacked as a web page the operator visits would attack it:
//! a cross-site POST (`no-cors`, `text/plain`) to start or e-stop a run, a foreign
//! WebSocket, a DNS-rebound `Host`, a reverse proxy in front of a token-less server.
//! Each refusal has its status and names the header, and leaves every row count as it
//! was; the same requests from the server's own origin, or from a script, pass.

mod common;

use common::Lab;
use serde_json::{Value, json};

const REFERENCE: &str = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966";

async fn answer(r: reqwest::Response) -> (u16, Value) {
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foreign_page_can_neither_start_nor_stop_a_run() {
    let lab = Lab::start(false).await;
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let before = lab.totals().await;
    let run = json!({"stage_id": stage, "model_id": model, "config_id": config,
                     "reference": REFERENCE, "duration_s": 30.0})
    .to_string();

    // What a `fetch(url, {mode: "no-cors", method: "POST", body})` from another site sends.
    let r = lab
        .http
        .post(lab.url("/api/runs"))
        .header("origin", "http://attacker.example")
        .header("content-type", "text/plain;charset=UTF-8")
        .body(run.clone())
        .send()
        .await
        .unwrap();
    let (s, v) = answer(r).await;
    assert_eq!((s, v["field"].as_str()), (403, Some("Origin")), "{v}");
    // Another port of this machine is another site, too.
    let other_port = "http://127.0.0.1:1";
    let r = lab
        .http
        .post(lab.url("/api/runs"))
        .header("origin", other_port)
        .header("content-type", "application/json")
        .body(run.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(answer(r).await.0, 403);
    // A script without Origin, but with a text body: not JSON, so 415.
    let r = lab
        .http
        .post(lab.url("/api/runs"))
        .header("content-type", "text/plain")
        .body(run.clone())
        .send()
        .await
        .unwrap();
    let (s, v) = answer(r).await;
    assert_eq!((s, v["field"].as_str()), (415, Some("Content-Type")), "{v}");
    assert_eq!(
        lab.totals().await,
        before,
        "a refused request stores nothing"
    );

    // The dashboard's own origin starts it.
    let own = lab.url("");
    let own = own.trim_end_matches('/');
    let r = lab
        .http
        .post(lab.url("/api/runs"))
        .header("origin", own)
        .header("content-type", "application/json")
        .body(run)
        .send()
        .await
        .unwrap();
    let (s, started) = answer(r).await;
    assert_eq!(s, 201, "{started}");
    let id = started["id"].as_i64().unwrap();

    // A foreign page can neither e-stop it, nor watch it.
    let r = lab
        .http
        .post(lab.url(&format!("/api/runs/{id}/estop")))
        .header("origin", "http://attacker.example")
        .send()
        .await
        .unwrap();
    assert_eq!(answer(r).await.0, 403);
    let ws = lab
        .url(&format!("/api/runs/{id}/live"))
        .replace("http://", "ws://");
    let mut req =
        tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(ws.as_str())
            .unwrap();
    req.headers_mut()
        .insert("origin", "http://attacker.example".parse().unwrap());
    match tokio_tungstenite::connect_async(req).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 403),
        other => panic!(
            "a foreign WebSocket was not refused: {:?}",
            other.map(|_| ())
        ),
    }
    let (s, v) = lab.get(&format!("/api/runs/{id}")).await;
    assert_eq!((s, v["status"].as_str()), (200, Some("running")), "{v}");
    let (s, v) = lab.post(&format!("/api/runs/{id}/stop"), &json!({})).await;
    assert_eq!((s, v["status"].as_str()), (200, Some("stopped")), "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rebound_host_and_a_proxy_are_refused() {
    let lab = Lab::start(false).await;
    let before = lab.totals().await;
    // DNS rebinding: the page's own name now points at 127.0.0.1.
    let r = lab
        .http
        .get(lab.url("/api/runs"))
        .header("host", "attacker.example:8080")
        .send()
        .await
        .unwrap();
    let (s, v) = answer(r).await;
    assert_eq!((s, v["field"].as_str()), (421, Some("Host")), "{v}");
    let r = lab
        .http
        .post(lab.url("/api/stages"))
        .header("host", "attacker.example")
        .json(&json!({"name": "rebound"}))
        .send()
        .await
        .unwrap();
    assert_eq!(answer(r).await.0, 421);
    // A reverse proxy in front of a server that needs no token.
    let r = lab
        .http
        .post(lab.url("/api/stages"))
        .header("x-forwarded-for", "192.0.2.7")
        .json(&json!({"name": "proxied"}))
        .send()
        .await
        .unwrap();
    let (s, v) = answer(r).await;
    assert_eq!((s, v["field"].as_str()), (403, Some("Forwarded")), "{v}");
    assert!(
        v["allowed"].as_str().unwrap().contains("--require-token"),
        "{v}"
    );
    assert_eq!(lab.totals().await, before);
    // `localhost` and the address itself are this server.
    let url = lab.url("/api/status").replace("127.0.0.1", "localhost");
    assert_eq!(lab.http.get(url).send().await.unwrap().status(), 200);
}
