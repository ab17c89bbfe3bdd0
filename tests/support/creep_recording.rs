//! A recording of 000's stage with a concealed creep (τ = 2 s, 3 % of the hysteresis
//! output) and 0.001 V (10 nm) of sensor noise under a multi-sine, made with
//! `Model::with_extra` and `simulate`, as the CSV text (`t,u,y`) an upload sends: what
//! the diagnosis tests give the mismatch finder. Included by path (`#[path]`).

#![allow(dead_code)]

use control::model::{ExtensionSpec, Model};

/// 000's sample rate, Hz.
pub const FS_HZ: f64 = 5000.0;

/// The concealed effect.
pub fn creep() -> ExtensionSpec {
    ExtensionSpec::Creep {
        tau_s: 2.0,
        gain: 0.03,
    }
}

/// A multi-sine command (0.3, 1.1, 2.3 and 4.7 Hz) around mid-range of the 0-10 V stage.
pub fn excitation(seconds: f64) -> Vec<f64> {
    let n = (seconds * FS_HZ) as usize;
    let freqs = [0.3, 1.1, 2.3, 4.7];
    (0..n)
        .map(|k| {
            let t = k as f64 / FS_HZ;
            let s: f64 = freqs
                .iter()
                .map(|f| (2.0 * std::f64::consts::PI * f * t).sin())
                .sum::<f64>()
                / freqs.len() as f64;
            5.0 + 4.0 * s
        })
        .collect()
}

/// The CSV (`t,u,y`) of `truth` plus 0.001 V of sensor noise under `seconds` of the
/// multi-sine.
pub fn csv(truth: &Model, seconds: f64) -> Vec<u8> {
    csv_of(truth, &excitation(seconds))
}

/// The CSV (`t,u,y`) of `truth` plus 0.001 V of sensor noise under the command `u`.
pub fn csv_of(truth: &Model, u: &[f64]) -> Vec<u8> {
    let noisy = truth
        .with_extra(&[ExtensionSpec::SensorNoise {
            rms: 0.001,
            seed: 1,
        }])
        .expect("noise is a valid extension");
    let y = noisy.simulate(u).expect("a finite command");
    let mut text = String::from("t,u,y\n");
    for (k, (u, y)) in u.iter().zip(&y).enumerate() {
        text.push_str(&format!("{},{u},{y}\n", k as f64 / FS_HZ));
    }
    text.into_bytes()
}

/// `u` plus ±`amp` of white noise (xorshift, fixed seed): broadband content.
pub fn with_noise(mut u: Vec<f64>, amp: f64) -> Vec<f64> {
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    for v in &mut u {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        *v += amp * (2.0 * ((s >> 11) as f64 / (1u64 << 53) as f64) - 1.0);
    }
    u
}

/// The example stage model `examples/ming2018-stage.json` and its text.
pub fn stage() -> (Model, String) {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/ming2018-stage.json"),
    )
    .expect("examples/ming2018-stage.json");
    (
        Model::from_json(&text).expect("the example model validates"),
        text,
    )
}
