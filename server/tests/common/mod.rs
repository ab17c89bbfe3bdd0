//! A lab server for the tests: in-process on a loopback port with a fresh data
//! directory, spoken to over real HTTP; plus the example documents.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use server::serve::{ServeConfig, bind};

/// A running server; stopped (runs stopped safely) when dropped.
pub struct Lab {
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    /// The data directory.
    pub dir: tempfile::TempDir,
    /// An HTTP client.
    pub http: reqwest::Client,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl Lab {
    /// Starts a server; `require_token` makes it behave as on a non-loopback address.
    pub async fn start(require_token: bool) -> Self {
        let dir = tempfile::tempdir().unwrap();
        Self::start_in(dir, require_token).await
    }

    /// Starts a server on an existing data directory.
    pub async fn start_in(dir: tempfile::TempDir, require_token: bool) -> Self {
        let config = ServeConfig {
            addr: "127.0.0.1:0".parse().unwrap(),
            data_dir: dir.path().to_owned(),
            bundle: server::serve::bundle::Bundle::Dir(dir.path().join("static")),
            require_token,
            allowed_hosts: Vec::new(),
            rt: realtime::RtRequest::default(),
            seed_examples: false,
            job_workers: None,
            stage_limits: Vec::new(),
        };
        let running = bind(&config).await.expect("the server binds");
        let base = format!("http://{}", running.addr);
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            running
                .serve(async {
                    let _ = rx.await;
                })
                .await
                .expect("the server runs");
        });
        Self {
            base,
            dir,
            http: reqwest::Client::new(),
            stop: Some(tx),
            task: Some(task),
        }
    }

    /// Stops the server (gracefully) and returns its data directory.
    pub async fn shutdown(mut self) -> tempfile::TempDir {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(task) = self.task.take() {
            task.await.unwrap();
        }
        let dir = tempfile::tempdir().unwrap();
        std::mem::replace(&mut self.dir, dir)
    }

    /// The URL of `path`.
    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    /// GET `path` → (status, JSON body or Null).
    pub async fn get(&self, path: &str) -> (u16, Value) {
        let r = self.http.get(self.url(path)).send().await.unwrap();
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(Value::Null))
    }

    /// POST JSON to `path` → (status, JSON body).
    pub async fn post(&self, path: &str, body: &Value) -> (u16, Value) {
        let r = self
            .http
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(Value::Null))
    }

    /// POST raw bytes to `path` → (status, JSON body).
    pub async fn post_raw(&self, path: &str, body: Vec<u8>) -> (u16, Value) {
        let r = self
            .http
            .post(self.url(path))
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(Value::Null))
    }

    /// The `total` of each list: what a failed request must leave unchanged.
    pub async fn totals(&self) -> Vec<i64> {
        let mut out = Vec::new();
        for list in ["stages", "models", "configs", "runs", "recordings"] {
            let (s, v) = self.get(&format!("/api/{list}")).await;
            assert_eq!(s, 200, "{list}: {v}");
            out.push(v["total"].as_i64().unwrap());
        }
        out
    }

    /// Creates a stage, the example model and config; returns their ids.
    pub async fn setup(&self, stage: &str, model: &str, config: &str) -> (i64, i64, i64) {
        let (s, st) = self.post("/api/stages", &json!({"name": stage})).await;
        assert_eq!(s, 201, "{st}");
        let (s, m) = self
            .post(
                "/api/models",
                &json!({"name": model, "stage_id": st["id"], "model": example(model)}),
            )
            .await;
        assert_eq!(s, 201, "{m}");
        let (s, c) = self
            .post(
                "/api/configs",
                &json!({"name": config, "config": example(config)}),
            )
            .await;
        assert_eq!(s, 201, "{c}");
        (
            st["id"].as_i64().unwrap(),
            m["id"].as_i64().unwrap(),
            c["id"].as_i64().unwrap(),
        )
    }

    /// The `u` column (the commands written to the backend) of run `id`'s recording.
    pub async fn commands(&self, id: i64) -> Vec<f64> {
        let r = self
            .http
            .get(self.url(&format!("/api/runs/{id}/recording?format=json")))
            .send()
            .await
            .unwrap();
        let rec: Value = r.json().await.unwrap();
        rec["columns"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == "u")
            .expect("a u column")["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    }

    /// Polls run `id` until it is no longer running.
    pub async fn wait_run(&self, id: i64) -> Value {
        for _ in 0..600 {
            let (s, run) = self.get(&format!("/api/runs/{id}")).await;
            assert_eq!(s, 200);
            if run["status"] != "running" {
                return run;
            }
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
        panic!("run {id} did not end within a minute");
    }
}

impl Drop for Lab {
    fn drop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
    }
}

/// The examples folder.
pub fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// An example document, e.g. `ming2018-stage` or `mpc-i`.
pub fn example(name: &str) -> Value {
    let text = std::fs::read_to_string(examples().join(format!("{name}.json"))).unwrap();
    serde_json::from_str(&text).unwrap()
}
