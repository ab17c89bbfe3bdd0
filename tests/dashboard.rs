//! The dashboard in a real headless Chromium, driven through WebDriver (chromedriver),
//! against a real `piezolab serve` on the built-in simulator.
//!
//! It chooses FF+MPC+I with Np 4, Nc 3, Ki 350, Q0 1, R0 0.1, starts a run, watches the
//! live error trace change, stops it; sees Nc = 6 refused beside the field; runs a
//! second experiment, compares the two runs; opens the run page, makes a share link and
//! opens it in a fresh browser session; uploads a recording with a concealed creep,
//! diagnoses it on the Diagnose page, sees the creep named first and the plots load,
//! accepts the augmented model and finds it on the Models page; checks the machine from
//! the Control page's machine panel. Screenshots of each page go to
//! `target/dashboard-screenshots/`; a blank plot canvas fails the test. It also times
//! pan/zoom frames on a 1 M-sample record (reported, not asserted).
//!
//! Needs the bundle (`scripts/build-frontend.sh`, run by the README's commands) and
//! Debian's `chromium` and `chromium-driver` (installed by `scripts/setup.sh`).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder, Locator};

#[path = "support/creep_recording.rs"]
mod creep_recording;
#[path = "support/serve_process.rs"]
mod serve_process;

use serde_json::{Value, json};
use serve_process::Server;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Waits until every `<img>` of `ids` has loaded with a width.
async fn images_load(c: &Client, ids: &[&str], what: &str) {
    let list = serde_json::to_string(ids).unwrap();
    let script = format!(
        "return {list}.every(id => {{ const i = document.getElementById(id); return i && i.complete && i.naturalWidth > 0; }});"
    );
    let deadline = Instant::now() + Duration::from_secs(60);
    while c.execute(&script, vec![]).await.unwrap() != json!(true) {
        assert!(Instant::now() < deadline, "{what} do not load");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// A child process killed when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn chromedriver() -> (Proc, String) {
    let port = free_port();
    let child = Command::new("chromedriver")
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver runs (Debian package chromium-driver; scripts/setup.sh installs it)");
    let url = format!("http://127.0.0.1:{port}");
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "chromedriver did not listen");
        std::thread::sleep(Duration::from_millis(100));
    }
    (Proc(child), url)
}

async fn browser(driver: &str, profile: &Path) -> Client {
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({"binary": "/usr/bin/chromium", "args": [
            "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--no-first-run", "--window-size=1400,1800",
            format!("--user-data-dir={}", profile.display()),
        ]}),
    );
    ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(driver)
        .await
        .expect("a Chromium session")
}

fn shots() -> PathBuf {
    let dir = repo().join("target/dashboard-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

async fn shot(c: &Client, name: &str) {
    let png = c.screenshot().await.unwrap();
    std::fs::write(shots().join(format!("{name}.png")), png).unwrap();
}

/// Pixels of a canvas that are not white (0 for a blank canvas).
async fn ink(c: &Client, id: &str) -> u64 {
    let script = format!(
        "const c = document.getElementById('{id}'); if (!c) return -1;
         const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
         let n = 0; for (let i = 0; i < d.length; i += 4) {{ if (d[i] < 250 || d[i+1] < 250 || d[i+2] < 250) n++; }}
         return n;"
    );
    c.execute(&script, vec![])
        .await
        .unwrap()
        .as_i64()
        .unwrap_or(-1)
        .max(0) as u64
}

/// A hash of a canvas's pixels, to see it change.
async fn fingerprint(c: &Client, id: &str) -> i64 {
    let script = format!(
        "const c = document.getElementById('{id}');
         const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
         let h = 0; for (let i = 0; i < d.length; i += 97) {{ h = (h * 31 + d[i]) | 0; }} return h;"
    );
    c.execute(&script, vec![]).await.unwrap().as_i64().unwrap()
}

async fn text_of(c: &Client, css: &str) -> String {
    match c.find(Locator::Css(css)).await {
        Ok(e) => e.text().await.unwrap_or_default(),
        Err(_) => String::new(),
    }
}

async fn wait_text(c: &Client, css: &str, pred: impl Fn(&str) -> bool, what: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let t = text_of(c, css).await;
        if pred(&t) {
            return t;
        }
        assert!(Instant::now() < deadline, "{what}: `{css}` says {t:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Clicks the button `#id` once it is enabled: the control page disables Start while
/// the gains it is given are being checked (a refusal of a half-typed value), and a
/// click on a disabled button does nothing.
async fn click_when_enabled(c: &Client, id: &str) {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let e = c
            .wait()
            .for_element(Locator::Id(id))
            .await
            .unwrap_or_else(|e| panic!("button #{id}: {e}"));
        if e.is_enabled().await.unwrap_or(false) {
            e.click().await.unwrap();
            return;
        }
        assert!(Instant::now() < deadline, "button #{id} stays disabled");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn set(c: &Client, name: &str, value: &str) {
    let e = c
        .wait()
        .for_element(Locator::Css(&format!("input[name='{name}']")))
        .await
        .unwrap_or_else(|_| panic!("no field {name}"));
    e.clear().await.unwrap();
    e.send_keys(value).await.unwrap();
}

#[tokio::test]
async fn the_dashboard_runs_compares_and_shares_an_experiment_in_a_real_browser() {
    let bundle = repo().join("static/pkg/frontend_bg.wasm");
    assert!(
        bundle.exists(),
        "no dashboard bundle at {}: run scripts/build-frontend.sh",
        bundle.display()
    );
    let data = tempfile::tempdir().unwrap();
    // The binary's own copy of the bundle, started outside the checkout.
    let server = Server::start(data.path(), None);
    let base = server.base.clone();
    let (_driver, driver) = chromedriver();
    let profile = tempfile::tempdir().unwrap();
    let c = browser(&driver, profile.path()).await;

    // The control page: FF+MPC+I with 000's gains.
    c.goto(&base).await.unwrap();
    let select = c
        .wait()
        .for_element(Locator::Css("select[name='controller']"))
        .await
        .expect("the control page renders");
    select.select_by_label("FF+MPC+I").await.unwrap();
    wait_text(
        &c,
        "select[name='stage']",
        |t| t.contains("5000 Hz"),
        "the 5 kHz stage",
    )
    .await;
    for (name, value) in [
        ("np", "4"),
        ("nc", "3"),
        ("ki", "350"),
        ("q0", "1"),
        ("r0", "0.1"),
        ("duration", "30"),
    ] {
        set(&c, name, value).await;
    }
    click_when_enabled(&c, "start").await;
    wait_text(&c, "#message", |t| t.contains("started"), "the run starts").await;
    wait_text(&c, "#status", |t| t.contains("ticks"), "live status").await;
    let deadline = Instant::now() + Duration::from_secs(30);
    while ink(&c, "error").await < 500 {
        assert!(Instant::now() < deadline, "the error plot stays blank");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let before = fingerprint(&c, "error").await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_ne!(
        fingerprint(&c, "error").await,
        before,
        "the live error trace does not update"
    );
    for id in ["trace", "error", "command", "loop"] {
        assert!(ink(&c, id).await > 500, "canvas {id} is blank");
    }
    shot(&c, "control-live").await;
    c.find(Locator::Id("stop"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_text(&c, "#message", |t| t.contains("stopped"), "the run stops").await;

    // A refused gain, named beside its field.
    set(&c, "nc", "6").await;
    let refusal = wait_text(
        &c,
        "span.refusal[data-field='nc']",
        |t| t.contains("nc"),
        "Nc = 6 refused beside Nc",
    )
    .await;
    assert!(refusal.contains("np"), "{refusal}");
    shot(&c, "control-refused").await;
    set(&c, "nc", "3").await;
    wait_text(
        &c,
        "span.refusal[data-field='nc']",
        str::is_empty,
        "the refusal clears",
    )
    .await;

    // A second, short run to compare with.
    set(&c, "duration", "1").await;
    click_when_enabled(&c, "start").await;
    wait_text(
        &c,
        "#message",
        |t| t.contains("completed"),
        "the second run completes",
    )
    .await;

    // The runs page: select both, compare.
    c.goto(&format!("{base}/#/runs")).await.unwrap();
    c.wait()
        .for_element(Locator::Css("input.pick"))
        .await
        .unwrap();
    let picks = c.find_all(Locator::Css("input.pick")).await.unwrap();
    assert!(picks.len() >= 2, "{} runs listed", picks.len());
    for p in picks.iter().take(2) {
        p.click().await.unwrap();
    }
    c.find(Locator::Id("compare"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let table = wait_text(
        &c,
        "#comparison",
        |t| t.contains("RMSE"),
        "the comparison table",
    )
    .await;
    assert_eq!(table.matches("FF+MPC+I (run").count(), 2, "{table}");
    shot(&c, "runs-comparison").await;

    // The run page, its share link, opened in a fresh session.
    let runs: Value = reqwest::get(format!("{base}/api/runs"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let first = runs["items"][0]["id"].as_i64().unwrap();
    c.goto(&format!("{base}/#/run/{first}")).await.unwrap();
    wait_text(&c, "#metrics", |t| t.contains("RMSE"), "the run page").await;
    c.find(Locator::Id("share"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    let link = c
        .wait()
        .for_element(Locator::Id("share-url"))
        .await
        .unwrap()
        .attr("href")
        .await
        .unwrap()
        .unwrap();
    shot(&c, "run-page").await;

    // The models page: upload the real recording, identify its P-I, see the Bode image.
    c.goto(&format!("{base}/#/models")).await.unwrap();
    let file = c.wait().for_element(Locator::Id("file")).await.unwrap();
    let recording = repo().join("server/tests/data/real-piezo-5khz/recording.csv");
    file.send_keys(recording.canonicalize().unwrap().to_str().unwrap())
        .await
        .unwrap();
    c.find(Locator::Id("upload"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_text(
        &c,
        "#models-message",
        |t| t.contains("stored recording"),
        "the upload",
    )
    .await;
    set(&c, "fit_from_s", "3.2572").await;
    set(&c, "fit_to_s", "6.2572").await;
    c.find(Locator::Id("identify"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    wait_text(
        &c,
        "#models-message",
        |t| t.contains("done"),
        "the identification job",
    )
    .await;
    let figures = wait_text(
        &c,
        "#figures",
        |t| t.contains("validation_rmse_pct"),
        "the fit's figures",
    )
    .await;
    assert!(figures.contains("fit_rmse_pct"), "{figures}");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let w = c
            .execute(
                "const w = id => { const i = document.getElementById(id); return i && i.complete ? i.naturalWidth : 0; };
                 return Math.min(w('bode'), w('loop'));",
                vec![],
            )
            .await
            .unwrap()
            .as_i64()
            .unwrap_or(0);
        if w > 0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the Bode or loop image does not load"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    shot(&c, "models").await;

    // The diagnose page: a recording of 000's stage with a concealed creep against the
    // stage's published model.
    let http = reqwest::Client::new();
    let (stage_model, stage_text) = creep_recording::stage();
    let truth = stage_model.with_extra(&[creep_recording::creep()]).unwrap();
    let rec: Value = http
        .post(format!(
            "{base}/api/recordings?name=creeping&format=csv&time=t&input=u&output=y&output_unit=V"
        ))
        .body(creep_recording::csv(&truth, 8.0))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let model: Value = http
        .post(format!("{base}/api/models"))
        .json(&json!({"name": "000 stage as published",
                      "model": serde_json::from_str::<Value>(&stage_text).unwrap()}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let (rid, mid) = (rec["id"].as_i64().unwrap(), model["id"].as_i64().unwrap());
    // The controller in use, for "Accept and retune" below.
    let in_use: Value = http
        .post(format!("{base}/api/configs"))
        .json(&json!({"name": "mpc-i in use", "config": serve_process::example("mpc-i")}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let in_use = in_use["id"].as_i64().unwrap();
    c.goto(&format!("{base}/#/diagnose")).await.unwrap();
    wait_text(
        &c,
        "select[name='recording']",
        |t| t.contains("creeping"),
        "the recordings to choose from",
    )
    .await;
    wait_text(
        &c,
        "select[name='model']",
        |t| t.contains("000 stage as published"),
        "the models to choose from",
    )
    .await;
    let pick = |name: &'static str, id: i64| {
        let c = c.clone();
        async move {
            c.find(Locator::Css(&format!("select[name='{name}']")))
                .await
                .unwrap()
                .select_by_value(&id.to_string())
                .await
                .unwrap();
        }
    };
    pick("model", mid).await;
    pick("recording", rid).await;
    click_when_enabled(&c, "diagnose").await;
    let deadline = Instant::now() + Duration::from_secs(120);
    let first = loop {
        let t = text_of(&c, "#findings li:first-child b.effect").await;
        if !t.is_empty() {
            break t;
        }
        let msg = text_of(&c, "#diagnose-message").await;
        assert!(!msg.contains("failed"), "{msg}");
        assert!(Instant::now() < deadline, "no findings: {msg:?}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert_eq!(first, "creep");
    let verdict = text_of(&c, "#verdict").await;
    assert!(verdict.contains("misses something"), "{verdict}");
    assert!(text_of(&c, "#residual-tests").await.contains("whiteness"));
    images_load(
        &c,
        &["residual-plot", "overlay-plot"],
        "the diagnosis plots",
    )
    .await;
    shot(&c, "diagnose").await;
    set(&c, "accept_name", "000 stage with creep").await;
    click_when_enabled(&c, "accept").await;
    wait_text(
        &c,
        "#accept-message",
        |t| t.contains("stored model"),
        "the accepted model",
    )
    .await;
    // Accept and retune: 000's MPC+I, the controller in use, is retuned on the
    // augmented model; both run on the stage and land in one comparison table.
    wait_text(
        &c,
        "select[name='retune_config']",
        |t| t.contains("mpc-i in use"),
        "the controllers to retune",
    )
    .await;
    pick("retune_config", in_use).await;
    set(&c, "accept_name", "000 stage with creep, retuned on").await;
    click_when_enabled(&c, "accept-retune").await;
    wait_text(
        &c,
        "#retune-message",
        |t| {
            assert!(!t.contains("failed"), "{t}");
            t.contains("stored as configuration")
        },
        "the retune job",
    )
    .await;
    let table = text_of(&c, "#tune-table").await;
    assert!(
        table.contains("own gains") && table.contains("Np"),
        "{table}"
    );
    click_when_enabled(&c, "run-both").await;
    let compared = wait_text(
        &c,
        "#comparison",
        |t| t.contains("retuned") && t.contains("gains in use"),
        "the comparison of both controllers",
    )
    .await;
    assert!(compared.contains("RMSE"), "{compared}");
    shot(&c, "accept-and-retune").await;

    // The tune page: the same job on any stored model and controller.
    c.goto(&format!("{base}/#/tune")).await.unwrap();
    wait_text(
        &c,
        "select[name='tune_config']",
        |t| t.contains("mpc-i in use"),
        "the controllers to tune",
    )
    .await;
    pick("tune_model", mid).await;
    pick("tune_config", in_use).await;
    set(
        &c,
        "tune_references",
        "sine:amp_um=2,freq_hz=10,offset_um=5",
    )
    .await;
    click_when_enabled(&c, "tune").await;
    wait_text(
        &c,
        "#tune-message",
        |t| {
            assert!(!t.contains("failed"), "{t}");
            t.contains("done")
        },
        "the tune job",
    )
    .await;
    let table = text_of(&c, "#tune-table").await;
    assert!(
        table.contains("freq_hz=10") && table.contains("GM"),
        "{table}"
    );
    shot(&c, "tune").await;

    c.goto(&format!("{base}/#/models")).await.unwrap();
    wait_text(
        &c,
        "#models",
        |t| t.contains("000 stage with creep"),
        "the accepted model on the models page",
    )
    .await;
    c.goto(&format!("{base}/#/diagnose")).await.unwrap();
    wait_text(
        &c,
        "#diagnoses",
        |t| t.contains("creep"),
        "the past diagnoses",
    )
    .await;

    // The machine check on the Control page, with no run going on. At 1 Hz (a 1 s
    // period) no 0.5 s spin can miss, so the verdict is the same on any machine.
    c.goto(&base).await.unwrap();
    c.wait()
        .for_element(Locator::Css("details.machine summary"))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
    set(&c, "machine_rate_hz", "1").await;
    set(&c, "machine_seconds", "1").await;
    click_when_enabled(&c, "machine-check").await;
    wait_text(
        &c,
        "#machine-verdict",
        |t| t.starts_with("no gap longer than the 1000000.0 µs period of 1 Hz"),
        "the machine check's verdict",
    )
    .await;
    assert!(
        text_of(&c, "table.machine-gaps")
            .await
            .contains("over 50.0 µs"),
        "the gaps table"
    );
    shot(&c, "machine").await;

    // Pan/zoom frame time on a 1 M-sample record (reported, not asserted).
    c.wait().for_element(Locator::Id("error")).await.unwrap();
    let ms = c
        .execute(
            "return window.piezolab.bench_pan_zoom('error', 1000000, 60);",
            vec![],
        )
        .await
        .unwrap();
    println!("pan/zoom on 1 M samples: {ms} ms per frame");
    c.close().await.unwrap();

    let fresh = tempfile::tempdir().unwrap();
    let c2 = browser(&driver, fresh.path()).await;
    c2.goto(&link).await.unwrap();
    let page = wait_text(
        &c2,
        "section.share h1",
        |t| t.contains("read-only"),
        "the share page",
    )
    .await;
    assert!(page.contains("Shared run"), "{page}");
    let body = wait_text(
        &c2,
        "section.share",
        |t| t.contains("RMSE"),
        "the shared metrics",
    )
    .await;
    assert!(body.contains("FF+MPC+I"), "{body}");
    // Read-only: no controls, and the plots load with the share token alone.
    assert!(
        c2.find(Locator::Id("start")).await.is_err(),
        "a share page has no start button"
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let loaded = c2
            .execute(
                "const imgs = [...document.querySelectorAll('section.share img')];
                 return imgs.length > 0 && imgs.every(i => i.complete && i.naturalWidth > 0);",
                vec![],
            )
            .await
            .unwrap();
        if loaded == json!(true) {
            break;
        }
        assert!(Instant::now() < deadline, "the shared plots do not load");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    shot(&c2, "share").await;
    c2.close().await.unwrap();
}

/// Serves `page` as `text/html` to every request on a free loopback port (another
/// site: another origin than the lab server's); returns its URL.
fn foreign_site(page: String) -> String {
    use std::io::{Read as _, Write as _};
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/", listener.local_addr().unwrap());
    std::thread::spawn(move || {
        for mut sock in listener.incoming().flatten() {
            let mut buf = [0u8; 4096];
            let _ = sock.read(&mut buf);
            let head = format!(
                "HTTP/1.1 200 OK\r\ncontent-type: text/html\r\ncontent-length: {}\r\nconnection: close\r\n\r\n",
                page.len()
            );
            let _ = sock.write_all(head.as_bytes());
            let _ = sock.write_all(page.as_bytes());
        }
    });
    url
}

/// What a page of another site can do to a lab server on 127.0.0.1: a `no-cors`
/// `text/plain` POST (which a browser sends without asking), a CORS POST, a form post,
/// a POST to the e-stop, and a WebSocket to the live stream. The server refuses them
/// all: no run starts, the running one is not stopped, and no row count changes.
#[tokio::test]
async fn a_page_of_another_site_can_neither_start_nor_stop_a_run() {
    let data = tempfile::tempdir().unwrap();
    let server = Server::start(data.path(), None);
    let base = server.base.clone();
    let http = reqwest::Client::new();
    let post = |path: &str, body: Value| http.post(format!("{base}{path}")).json(&body).send();
    let config: Value = post(
        "/api/configs",
        json!({"name": "mpc-i", "config": serve_process::example("mpc-i")}),
    )
    .await
    .unwrap()
    .json()
    .await
    .unwrap();
    let get = |path: String| {
        let (http, url) = (http.clone(), format!("{base}{path}"));
        async move {
            let r = http.get(url).send().await.unwrap();
            r.json::<Value>().await.unwrap()
        }
    };
    let stages = get("/api/stages".into()).await;
    let models = get("/api/models".into()).await;
    // The papers' 000 stage and model (5 kHz), for mpc-i; a spare stage for the attack,
    // so that the attacker's run would be a valid one if the server let it through.
    let (stage000, model) = (&stages["items"][0]["id"], &models["items"][0]["id"]);
    let spare: Value = post("/api/stages", json!({"name": "spare"}))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let stage = &spare["id"];
    let run = json!({"stage_id": stage000, "model_id": model,
                     "config_id": config["id"], "reference": "sine:amp_um=1,offset_um=1,freq_hz=5",
                     "duration_s": 60.0});
    let running: Value = post("/api/runs", run).await.unwrap().json().await.unwrap();
    let running_id = running["id"]
        .as_i64()
        .unwrap_or_else(|| panic!("a running run: {running}"));
    let totals = || async {
        let mut out = Vec::new();
        for list in ["stages", "models", "configs", "runs", "recordings"] {
            out.push(get(format!("/api/{list}")).await["total"].as_i64().unwrap());
        }
        out
    };
    let before = totals().await;

    let body = json!({"stage_id": stage, "model_id": model, "config_id": config["id"],
                      "reference": "step:time_s=0,initial_um=0,final_um=9", "duration_s": 30.0})
    .to_string();
    let page = format!(
        r#"<!doctype html><html><body><form id="f" method="post" action="{base}/api/runs" target="sink" enctype="text/plain">
<input name='{{"stage_id": {stage}, "x": "' value='"}}'></form><iframe name="sink"></iframe><script>
const lab = "{base}"; const body = {body:?}; const out = [];
async function attempt(name, f) {{ try {{ out.push(name + ":" + await f()); }} catch (e) {{ out.push(name + ":blocked"); }} }}
(async () => {{
  await attempt("no-cors", async () => (await fetch(lab + "/api/runs", {{method: "POST", mode: "no-cors", headers: {{"content-type": "text/plain"}}, body}})).type);
  await attempt("cors", async () => (await fetch(lab + "/api/runs", {{method: "POST", headers: {{"content-type": "application/json"}}, body}})).status);
  await attempt("estop", async () => (await fetch(lab + "/api/runs/{running_id}/estop", {{method: "POST", mode: "no-cors"}})).type);
  await attempt("stop", async () => (await fetch(lab + "/api/runs/{running_id}/stop", {{method: "POST", mode: "no-cors", body: "{{}}"}})).type);
  await attempt("ws", () => new Promise(res => {{ const w = new WebSocket(lab.replace("http", "ws") + "/api/runs/{running_id}/live");
    w.onopen = () => res("open"); w.onerror = () => res("refused"); }}));
  document.getElementById("f").submit();
  await new Promise(r => setTimeout(r, 1500));
  document.body.setAttribute("data-out", out.join("|"));
}})();
</script></body></html>"#
    );
    let site = foreign_site(page);
    let (_driver, driver) = chromedriver();
    let profile = tempfile::tempdir().unwrap();
    let c = browser(&driver, profile.path()).await;
    c.goto(&site).await.unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    let out = loop {
        let v = c
            .execute("return document.body.getAttribute('data-out');", vec![])
            .await
            .unwrap();
        if let Some(s) = v.as_str() {
            break s.to_owned();
        }
        assert!(Instant::now() < deadline, "the foreign page did not finish");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    // The browser sent the no-cors requests (opaque answers); the CORS ones it did not
    // let through, and the WebSocket was refused.
    assert!(out.contains("no-cors:opaque"), "{out}");
    assert!(out.contains("cors:blocked"), "{out}");
    assert!(out.contains("ws:refused"), "{out}");
    assert_eq!(
        totals().await,
        before,
        "the foreign page changed the database: {out}"
    );
    let run = get(format!("/api/runs/{running_id}")).await;
    assert_eq!(run["status"], "running", "{run}");
    // The dashboard's own page, same origin, is not affected: it stops the run.
    c.goto(&format!("{base}/#/")).await.unwrap();
    let stopped = c
        .execute_async(
            &format!(
                "const done = arguments[0]; fetch('/api/runs/{running_id}/stop', {{method: 'POST'}}).then(r => done(r.status));"
            ),
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(stopped, json!(200));
    c.close().await.unwrap();
}
