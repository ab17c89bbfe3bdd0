//! How the mismatch finder scales with the recording's length: 16 s, 64 s and 160 s
//! at 5 kHz (80 000 to 800 000 samples), every candidate, on all cores; with
//! `PIEZOLAB_BENCH_LONG=1` also the goal's 10 minutes at 20 kHz (12 M samples).
//! One timed run per length (a criterion sample of ten would take most of an hour at
//! the longest), printed with the process's peak resident memory.
//!
//! The recording is the `diagnose` bench's: 000's stage model with a hidden 3-sample
//! delay and 3 % creep (τ = 2 s) under a multi-sine with ±0.05 V of broadband
//! command, 10 nm of noise and 16-bit quantisation; at 20 kHz the same discrete model
//! runs at four times the rate (its modes four times higher), which leaves the finder's
//! work per sample as it is.

use std::time::Instant;

use control::diagnose::{DiagnoseOptions, diagnose};
use control::model::{ExtensionSpec, Model, ModelFile};

fn model_at(fs_hz: f64) -> Model {
    let mut file: ModelFile =
        serde_json::from_str(include_str!("../../examples/ming2018-stage.json")).unwrap();
    file.sample_rate_hz = fs_hz;
    Model::new(file).unwrap()
}

fn recording(model: &Model, seconds: f64) -> (Vec<f64>, Vec<f64>) {
    let ts_s = 1.0 / model.sample_rate_hz();
    let n = (seconds / ts_s) as usize;
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let u: Vec<f64> = (0..n)
        .map(|k| {
            let t = k as f64 * ts_s;
            let m: f64 = [0.3, 1.1, 2.3, 4.7]
                .iter()
                .map(|f| (2.0 * std::f64::consts::PI * f * t).sin())
                .sum::<f64>()
                / 4.0;
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let r = (s >> 11) as f64 / (1u64 << 53) as f64;
            5.0 + 4.0 * m + 0.05 * (2.0 * r - 1.0)
        })
        .collect();
    let truth = model
        .with_extra(&[
            ExtensionSpec::InputDelay { samples: 3 },
            ExtensionSpec::Creep {
                tau_s: 2.0,
                gain: 0.03,
            },
            ExtensionSpec::SensorNoise {
                rms: 0.001,
                seed: 5,
            },
        ])
        .unwrap();
    let lsb = 10.0 / 65536.0;
    let y = truth
        .simulate(&u)
        .unwrap()
        .iter()
        .map(|v| (v / lsb).round() * lsb)
        .collect();
    (u, y)
}

/// Peak resident set size of this process, MB (Linux `VmHWM`).
fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let mut cases = vec![(5000.0, 16.0), (5000.0, 64.0), (5000.0, 160.0)];
    if std::env::var_os("PIEZOLAB_BENCH_LONG").is_some() {
        cases.push((20_000.0, 600.0));
    }
    for (fs_hz, seconds) in cases {
        let model = model_at(fs_hz);
        let (u, y) = recording(&model, seconds);
        let start = Instant::now();
        let d = diagnose(
            &model,
            1.0 / fs_hz,
            &u,
            &y,
            DiagnoseOptions::default(),
            &mut |_| {},
        )
        .unwrap();
        let names: Vec<_> = d.findings.iter().map(|f| f.effect).collect();
        println!(
            "diagnose_long/{seconds}s_{}khz: {:.2} s for {} samples, peak RSS {:.0} MB, findings {names:?}",
            fs_hz / 1000.0,
            start.elapsed().as_secs_f64(),
            u.len(),
            peak_rss_mb()
        );
    }
}
