//! `piezolab tune` and `piezolab retune` as processes: the table, the controller file
//! with the pick and the report, the margins every listed candidate meets, and the
//! refusals that name what is wrong; and a short version of docs/retune.md's proof,
//! one process per step: diagnose a closed-loop run on a stage with a concealed
//! delay, retune, and track better on the same stage.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use api::diagnosis::DiagnosisReport;
use api::run::RunReport;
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

/// `piezolab run` of `controller` (built on `model`) on the simulated 000 stage with
/// `physics` (`--stage-model`: the stage is the nominal one whatever the controller's
/// model), recording to `out`; its report. The simulator reads its stage at every
/// tick however late the machine is, so a loaded machine changes no sample.
fn sim_run(
    model: &Path,
    controller: &Path,
    physics: &str,
    reference: &str,
    seconds: &str,
    out: &Path,
) -> RunReport {
    let stage = examples().join("ming2018-stage.json");
    let o = piezolab(&[
        "run",
        "--model",
        text(model),
        "--stage-model",
        text(&stage),
        "--extra-physics",
        physics,
        "--controller",
        text(controller),
        "--reference",
        reference,
        "--duration-s",
        seconds,
        "--out",
        text(out),
        "--json",
        "--max-overruns",
        "1000000000",
    ]);
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stderr)))
}

/// `diagnose` of `nominal` against the closed-loop recording `cs` in `d`: the
/// augmented model's path, the report's path and the report.
fn diagnose_cs(d: &Path, nominal: &Path, cs: &Path) -> (PathBuf, PathBuf, DiagnosisReport) {
    let (augmented, report) = (d.join("augmented.json"), d.join("diagnosis.json"));
    let o = piezolab(&[
        "diagnose",
        "--model",
        text(nominal),
        "--recording",
        text(cs),
        "--output-unit",
        "V",
        "--report",
        text(&report),
        "--out-model",
        text(&augmented),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let found = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    (augmented, report, found)
}

/// The proof's sequence, short (docs/retune.md has the whole table, over UDP): 000's
/// FF+MPC+I designed on the nominal model runs a stage that hides a 3-sample input delay; the finder names the delay from the
/// closed-loop run (the recording carries r); `retune` builds the controller on the
/// augmented model and tunes it there; on the same stage the 10 Hz sine's RMSE falls
/// by more than half. Observed: 0.0408 -> 0.0127 V.
#[test]
fn a_delay_found_in_a_closed_loop_run_is_retuned_away() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let physics = "input_delay:samples=3;sensor_noise:rms=0.001,seed=1";
    let nominal = examples().join("ming2018-stage.json");
    let ff_mpc_i = examples().join("ff-mpc-i.json");
    let sine = "sine:amp_um=2.5,offset_um=2.5,freq_hz=10,phase_rad=-1.5707963267948966";
    let cs = d.join("cs.csv");
    sim_run(
        &nominal,
        &ff_mpc_i,
        physics,
        "cs:f_max_hz=0.9,scale=1",
        "4",
        &cs,
    );
    let before = sim_run(&nominal, &ff_mpc_i, physics, sine, "1", &d.join("b.csv"));
    let (augmented, report, found) = diagnose_cs(d, &nominal, &cs);
    assert!(
        found.findings.iter().any(|f| f.effect == "time_delay"),
        "{:?}",
        found.findings
    );
    let retuned = d.join("retuned.json");
    let o = piezolab(&[
        "retune",
        "--model",
        text(&augmented),
        "--controller",
        text(&ff_mpc_i),
        "--diagnosis",
        text(&report),
        "--reference",
        sine,
        "--out",
        text(&retuned),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let after = sim_run(&augmented, &retuned, physics, sine, "1", &d.join("a.csv"));
    let (b, a) = (before.tracking.unwrap().rmse, after.tracking.unwrap().rmse);
    assert!(a < 0.5 * b, "RMSE {b} -> {a}");
}

/// A closed-loop run of 000's FF+MPC+I on its own stage with only sensor noise: the
/// finder names nothing, and `retune` with that diagnosis writes the controller out
/// as it is and says so (a gain search on the nominal model has nothing new to work
/// from; docs/retune.md measured one 8-31 % worse on a stage with a hidden mode).
#[test]
fn a_retune_with_nothing_found_keeps_the_controller() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let physics = "sensor_noise:rms=0.001,seed=1";
    let nominal = examples().join("ming2018-stage.json");
    let ff_mpc_i = examples().join("ff-mpc-i.json");
    let cs = d.join("cs.csv");
    sim_run(
        &nominal,
        &ff_mpc_i,
        physics,
        "cs:f_max_hz=0.9,scale=1",
        "4",
        &cs,
    );
    let (augmented, report, found) = diagnose_cs(d, &nominal, &cs);
    assert!(
        found.findings.iter().all(|f| f.extension.is_none()),
        "{:?}",
        found.findings
    );
    let kept = d.join("kept.json");
    let o = piezolab(&[
        "retune",
        "--model",
        text(&augmented),
        "--controller",
        text(&ff_mpc_i),
        "--diagnosis",
        text(&report),
        "--out",
        text(&kept),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("kept as it is"), "{stdout}");
    assert_eq!(
        std::fs::read_to_string(&kept).unwrap(),
        std::fs::read_to_string(&ff_mpc_i).unwrap()
    );
}
