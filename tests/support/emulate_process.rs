//! A `piezolab emulate` process for the end-to-end tests, on a free loopback port,
//! recording what it applied (`--record`), with its output lines kept as they come;
//! and the reading of a record file. Included by path (`#[path]`) by each test.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A running `piezolab emulate`; killed when dropped.
pub struct Emulator {
    /// The process.
    pub child: Child,
    /// Where it listens, read from its `listening on ADDR` line.
    pub addr: SocketAddr,
    /// The `--record` file.
    pub record: PathBuf,
    /// Every line it printed after `listening on`, as they come.
    lines: Arc<Mutex<Vec<String>>>,
}

impl Emulator {
    /// Starts `piezolab emulate --listen 127.0.0.1:0 --model MODEL --record RECORD`.
    pub fn start(model: &Path, record: &Path) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_piezolab"))
            .args(["emulate", "--listen", "127.0.0.1:0", "--model"])
            .arg(model)
            .arg("--record")
            .arg(record)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("piezolab emulate starts");
        let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
        let addr = loop {
            let mut line = String::new();
            assert!(
                stdout.read_line(&mut line).expect("read") > 0,
                "emulate exited before listening"
            );
            if let Some(a) = line.trim().strip_prefix("listening on ") {
                break a.parse().expect("an address");
            }
        };
        let lines = Arc::new(Mutex::new(Vec::new()));
        let keep = Arc::clone(&lines);
        // Drained on a thread, so that the emulator never blocks on a full pipe.
        std::thread::spawn(move || {
            for line in stdout.lines().map_while(Result::ok) {
                keep.lock().unwrap().push(line);
            }
        });
        Self {
            child,
            addr,
            record: record.to_owned(),
            lines,
        }
    }

    /// The first line printed so far that contains `needle`, waiting up to `timeout`.
    pub fn wait_for_line(&self, needle: &str, timeout: Duration) -> Option<String> {
        let t0 = Instant::now();
        loop {
            let found = self.lines().into_iter().find(|l| l.contains(needle));
            if found.is_some() || t0.elapsed() > timeout {
                return found;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Every line printed so far.
    pub fn lines(&self) -> Vec<String> {
        self.lines.lock().unwrap().clone()
    }

    /// Whether the process is still running.
    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One row of a `--record` file: `t` (s since START, the emulator's clock),
/// `u_applied` (V), `y`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// Seconds since START.
    pub t: f64,
    /// The output applied, V.
    pub u: f64,
    /// The reading after it.
    pub y: f64,
}

/// The rows of a `--record` file written so far (a last line still being written is
/// left out).
pub fn record_rows(path: &Path) -> Vec<Applied> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines = text.lines();
    if let Some(header) = lines.next() {
        assert_eq!(header, "t,u_applied,y");
    }
    lines
        .map_while(|l| {
            let v: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (v.len() == 3).then(|| Applied {
                t: v[0],
                u: v[1],
                y: v[2],
            })
        })
        .collect()
}

/// The record's rows once `done` holds for them, polling up to `timeout`; the last
/// rows read if it never does.
pub fn wait_for_rows(
    path: &Path,
    timeout: Duration,
    done: impl Fn(&[Applied]) -> bool,
) -> Vec<Applied> {
    let t0 = Instant::now();
    loop {
        let rows = record_rows(path);
        if done(&rows) || t0.elapsed() > timeout {
            return rows;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
