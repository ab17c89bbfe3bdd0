//! A `piezolab serve` process for the end-to-end tests, on a free loopback port, and
//! the example documents they store. Included by path (`#[path]`) by each test.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// A running `piezolab serve`; killed when dropped.
pub struct Server {
    /// The process.
    pub child: Child,
    /// `http://127.0.0.1:PORT`, read from the server's first line.
    pub base: String,
}

impl Server {
    /// Starts `piezolab serve` on `data`, in `data` as its working directory, serving
    /// the dashboard from `static_dir`, or its copy in the binary for `None`.
    pub fn start(data: &Path, static_dir: Option<&Path>) -> Self {
        let mut command = Command::new(env!("CARGO_BIN_EXE_piezolab"));
        // Its request log at `warn`, unless the test's environment asks for more.
        if std::env::var_os("RUST_LOG").is_none() {
            command.env("RUST_LOG", "warn");
        }
        command
            .current_dir(data)
            .args(["serve", "--addr", "127.0.0.1:0", "--data"])
            .arg(data);
        if let Some(dir) = static_dir {
            command.arg("--static").arg(dir);
        }
        let mut child = command
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("piezolab serve starts");
        let stdout = child.stdout.take().unwrap();
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line).unwrap();
        let base = line
            .split_whitespace()
            .find(|w| w.starts_with("http://"))
            .unwrap_or_else(|| panic!("no address in {line:?}"))
            .to_owned();
        Self { child, base }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// An example document of `examples/`, e.g. `ming2018-stage`.
pub fn example(name: &str) -> serde_json::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../examples/{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}
