//! `piezolab tune` and `piezolab retune` as processes: the table, the controller file
//! with the pick and the report, the margins every listed candidate meets, and the
//! refusals that name what is wrong.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use api::tune::{TuneReport, TunedGains};
use control::controller_config::ControllerConfig;
use control::model::{ExtensionSpec, Model};

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn piezolab(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(args)
        .output()
        .expect("the piezolab binary runs")
}

fn text(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// 000's stage with a 3-sample input delay, as `diagnose --out-model` would write it.
fn delayed_stage(dir: &Path) -> PathBuf {
    let nominal = std::fs::read_to_string(examples().join("ming2018-stage.json")).unwrap();
    let model = Model::from_json(&nominal)
        .unwrap()
        .with_extra(&[ExtensionSpec::InputDelay { samples: 3 }])
        .unwrap();
    let path = dir.join("stage-delayed.json");
    std::fs::write(&path, model.to_json()).unwrap();
    path
}

/// Tuning 000's MPC+I on the delayed stage writes a controller with a longer horizon
/// whose report says it tracks better than the file's gains, within GM ≥ 6 dB and
/// PM ≥ 45° for every listed candidate.
#[test]
fn tune_writes_the_pick_the_table_and_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let model = delayed_stage(dir.path());
    let (out, report) = (dir.path().join("c2.json"), dir.path().join("r.json"));
    let controller = examples().join("mpc-i.json");
    let o = piezolab(&[
        "tune",
        "--model",
        text(&model),
        "--controller",
        text(&controller),
        "--reference",
        "sine:amp_um=2,freq_hz=10,offset_um=5",
        "--reference",
        "sine:amp_um=2,freq_hz=20,offset_um=5",
        "--out",
        text(&out),
        "--report",
        text(&report),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains("own ") && stdout.contains("GM dB"),
        "{stdout}"
    );
    let r: TuneReport = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let best = r.best.clone().unwrap();
    assert!(best.cost.unwrap() < 0.5 * r.base.cost.unwrap(), "{r:?}");
    for c in &r.ranked {
        assert!(c.eligible && c.gm_db.unwrap() >= 6.0 && c.pm_deg.unwrap() >= 45.0);
    }
    let tuned = ControllerConfig::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let file = serde_json::to_value(tuned.file()).unwrap();
    let TunedGains::Mpc { np, .. } = best.gains else {
        panic!("{best:?}")
    };
    assert!(np > 4);
    assert_eq!(file["controller"]["np"], np);
    assert!(file["controller"]["integral"]["ki"].is_number());
}

/// `retune` with its default references (1, 10 and 20 Hz sines inside the model's
/// output) on 001's stage and PI+HC+IS+SP says how much lower the retuned RMSE is.
#[test]
fn retune_uses_default_references_and_says_what_it_gained() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c2.json");
    let o = piezolab(&[
        "retune",
        "--model",
        text(&examples().join("yang2014-stage.json")),
        "--controller",
        text(&examples().join("pi-hc-is-sp.json")),
        "--out",
        text(&out),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("freq_hz=20"), "{stdout}");
    assert!(stdout.contains("retuned"), "{stdout}");
    ControllerConfig::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
}

/// An open loop has no gains, and margins nothing can meet leave no pick: both are
/// refused with the reason, and no controller file is written.
#[test]
fn tune_refuses_what_it_cannot_tune() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c2.json");
    let model = examples().join("ming2018-stage.json");
    for (controller, extra, says) in [
        ("open-loop.json", "6", "controller.kind"),
        ("mpc-i.json", "60", "no candidate has GM >= 60 dB"),
    ] {
        let o = piezolab(&[
            "tune",
            "--model",
            text(&model),
            "--controller",
            text(&examples().join(controller)),
            "--min-gm-db",
            extra,
            "--reference",
            "sine:amp_um=2,freq_hz=10,offset_um=5",
            "--out",
            text(&out),
        ]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && stderr.contains(says), "{stderr}");
        assert!(!out.exists());
    }
}
