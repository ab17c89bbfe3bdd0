//! `piezolab serve` as a process started outside the checkout: it takes its address
//! and data directory from `PIEZOLAB_ADDR` and `PIEZOLAB_DATA`, and serves the
//! dashboard's files from its own copy.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

/// `GET path` on `base` (`http://HOST:PORT`): the status and the body.
async fn get(base: &str, path: &str) -> (u16, Vec<u8>) {
    let r = reqwest::get(format!("{base}{path}")).await.unwrap();
    let status = r.status().as_u16();
    (status, r.bytes().await.unwrap().to_vec())
}

#[tokio::test]
async fn serve_reads_its_address_and_data_from_the_environment_and_serves_its_own_bundle() {
    let cwd = tempfile::tempdir().unwrap();
    let data = cwd.path().join("lab");
    let addr = Path::new("127.0.0.1:0");
    let (mut child, base) = spawn(
        cwd.path(),
        &[],
        &[("PIEZOLAB_ADDR", addr), ("PIEZOLAB_DATA", &data)],
    );
    assert!(base.starts_with("http://127.0.0.1:"), "{base}");
    assert!(data.join("piezolab.sqlite").exists());
    let (status, _) = get(&base, "/api/status").await;
    assert_eq!(status, 200);
    // No `static/` in the working directory: the page is the binary's copy.
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let index = std::fs::read(repo.join("static/index.html")).unwrap();
    assert_eq!(get(&base, "/index.html").await, (200, index.clone()));
    // A path of the dashboard's own routing gets its page too.
    assert_eq!(get(&base, "/runs/7").await, (200, index));
    let _ = child.kill();
    let _ = child.wait();
}

/// Starts `piezolab serve` in `cwd` with `args` and `env`; the child and its address.
fn spawn(cwd: &Path, args: &[&str], env: &[(&str, &Path)]) -> (std::process::Child, String) {
    let mut command = Command::new(env!("CARGO_BIN_EXE_piezolab"));
    command.current_dir(cwd).arg("serve").args(args);
    for (k, v) in env {
        command.env(k, v);
    }
    let mut child = command
        .env_remove("RUST_LOG")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_owned();
    (child, base)
}

#[tokio::test]
async fn a_config_file_sets_the_server_and_the_environment_overrides_it() {
    let cwd = tempfile::tempdir().unwrap();
    let from_file = cwd.path().join("from-file");
    let from_env = cwd.path().join("from-env");
    let config = cwd.path().join("piezolab.toml");
    std::fs::write(
        &config,
        format!(
            "addr = \"127.0.0.1:0\"\ndata = \"{}\"\nlog_format = \"json\"\njob_workers = 1\n\n\
             [[stage_limits]]\nstage = 1\nu_min_v = 0.0\nu_max_v = 8.0\nslew_v_per_s = 500.0\n",
            from_file.display()
        ),
    )
    .unwrap();
    let (mut child, base) = spawn(
        cwd.path(),
        &["--config", config.to_str().unwrap()],
        &[("PIEZOLAB_DATA", &from_env)],
    );
    assert!(from_env.join("piezolab.sqlite").exists());
    assert!(!from_file.exists());
    let r = reqwest::get(format!("{base}/api/stages/1")).await.unwrap();
    let stage: serde_json::Value = r.json().await.unwrap();
    assert_eq!(stage["limits"]["u_max_v"], 8.0, "{stage}");
    assert_eq!(stage["limits"]["slew_v_per_s"], 500.0, "{stage}");
    // Tokens in a path or a query never reach the log.
    reqwest::get(format!(
        "{base}/api/share/pls_secretpath?access_token=plt_secretquery"
    ))
    .await
    .unwrap();
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    // `log_format = "json"`: every log line an object; the request's names its route.
    let log = String::from_utf8(out.stderr).unwrap();
    let lines: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert!(
        lines
            .iter()
            .any(|l| l["fields"]["route"] == "/api/stages/{id}"
                && l["fields"]["status"] == 200
                && l["fields"]["method"] == "GET"),
        "{log}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l["fields"]["route"] == "/api/share/{token}"),
        "{log}"
    );
    assert!(
        !log.contains("secretpath") && !log.contains("secretquery"),
        "{log}"
    );
}

#[test]
fn a_config_file_with_an_unknown_key_is_refused_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("piezolab.toml");
    std::fs::write(
        &config,
        "addr = \"127.0.0.1:0\"\n\nallowed_host = [\"lab\"]\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .current_dir(dir.path())
        .args(["serve", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("allowed_host") && err.contains("line 3"),
        "{err}"
    );
    assert!(!dir.path().join("piezolab-data").exists());
}
