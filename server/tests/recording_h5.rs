//! HDF5 recordings: a real run on the lab server over real HTTP on loopback, downloaded
//! as `format=h5` (directly and through a share link) and written by `piezolab export`,
//! read back with libhdf5 here and with h5py in Python, each value compared bit for bit
//! with the CSV download; and `piezolab simulate` writing and reading `.h5` files.

mod common;

use std::process::Command;

use common::{Lab, example};
use hdf5::types::VarLenUnicode;
use hdf5_metno as hdf5;
use serde_json::{Value, json};

const REFERENCE: &str = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966";

/// A run on the simulator that had its gains changed and was then stopped: its id.
async fn recorded_run(lab: &Lab) -> i64 {
    let (stage, model, config) = lab.setup("bench", "ming2018-stage", "mpc-i").await;
    let (s, c2) = lab
        .post(
            "/api/configs",
            &json!({"name": "mpc", "config": example("mpc")}),
        )
        .await;
    assert_eq!(s, 201, "{c2}");
    let (s, run) = lab
        .post(
            "/api/runs",
            &json!({"stage_id": stage, "model_id": model, "config_id": config,
                    "reference": REFERENCE, "duration_s": 30.0}),
        )
        .await;
    assert_eq!(s, 201, "{run}");
    let id = run["id"].as_i64().unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(400)).await;
    let (s, v) = lab
        .post(
            &format!("/api/runs/{id}/config"),
            &json!({"config_id": c2["id"]}),
        )
        .await;
    assert_eq!(s, 200, "{v}");
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let (s, v) = lab.post(&format!("/api/runs/{id}/stop"), &json!({})).await;
    assert_eq!(s, 200, "{v}");
    let run = lab.wait_run(id).await;
    assert_eq!(run["status"], "stopped", "{run}");
    id
}

async fn download(lab: &Lab, path: &str) -> reqwest::Response {
    let r = lab.http.get(lab.url(path)).send().await.unwrap();
    assert_eq!(r.status(), 200, "{path}");
    r
}

/// The CSV download's columns t, r, u, y, parsed exactly.
fn csv_columns(text: &str) -> [Vec<f64>; 4] {
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,r,u,y"));
    let mut cols: [Vec<f64>; 4] = Default::default();
    for line in lines {
        for (c, v) in line.split(',').enumerate() {
            cols[c].push(v.parse().unwrap());
        }
    }
    cols
}

fn text_attr(loc: &hdf5::Location, name: &str) -> String {
    let v: VarLenUnicode = loc.attr(name).unwrap().read_scalar().unwrap();
    v.as_str().to_owned()
}

fn json_attr(file: &hdf5::File, name: &str) -> Value {
    serde_json::from_str(&text_attr(file, name))
        .unwrap_or_else(|e| panic!("attribute `{name}` is not JSON: {e}"))
}

/// Checks an HDF5 file of run `id` against its CSV columns, its API row and events.
fn check_file(path: &std::path::Path, csv: &[Vec<f64>; 4], run: &Value, events: &Value) {
    let file = hdf5::File::open(path).unwrap();
    let model = example("ming2018-stage");
    let out_unit = model["output"]["unit"].as_str().unwrap();
    let in_unit = model["input"]["unit"].as_str().unwrap();
    for (c, (name, unit)) in [("t", "s"), ("r", out_unit), ("u", in_unit), ("y", out_unit)]
        .into_iter()
        .enumerate()
    {
        let ds = file.dataset(name).unwrap();
        assert_eq!(ds.dtype().unwrap().size(), 8, "{name} is float64");
        let values = ds.read_raw::<f64>().unwrap();
        assert_eq!(values.len(), csv[c].len(), "{name}");
        let same = values
            .iter()
            .zip(&csv[c])
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "dataset {name} differs from the CSV");
        assert_eq!(text_attr(&ds, "unit"), unit, "{name}");
    }
    assert_eq!(text_attr(&file, "format"), "piezolab.recording-h5/1");
    let fs: f64 = file.attr("sample_rate_hz").unwrap().read_scalar().unwrap();
    assert_eq!(fs, run["sample_rate_hz"].as_f64().unwrap());
    let run_id: i64 = file.attr("run_id").unwrap().read_scalar().unwrap();
    assert_eq!(run_id, run["id"].as_i64().unwrap());
    assert_eq!(json_attr(&file, "run")["status"], "stopped");
    assert_eq!(json_attr(&file, "model")["output"], model["output"]);
    assert_eq!(
        json_attr(&file, "controller")["controller"]["kind"],
        example("mpc-i")["controller"]["kind"]
    );
    let stage = json_attr(&file, "stage");
    assert_eq!(
        (stage["name"].as_str(), stage["id"].as_i64()),
        (Some("bench"), run["stage_id"].as_i64())
    );
    assert_eq!(&json_attr(&file, "events"), events);
    let kinds: Vec<&str> = events
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["swap", "stop"]);
    let metrics = file.group("metrics").unwrap();
    let mut names = metrics.attr_names().unwrap();
    names.sort();
    let mut expected: Vec<String> = run["metrics"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(_, v)| !v.is_null())
        .map(|(k, _)| k.clone())
        .collect();
    expected.sort();
    assert_eq!(names, expected);
    for name in &names {
        let want = &run["metrics"][name];
        let attr = metrics.attr(name).unwrap();
        if want.is_i64() {
            assert_eq!(
                attr.read_scalar::<i64>().unwrap(),
                want.as_i64().unwrap(),
                "{name}"
            );
        } else {
            let got = attr.read_scalar::<f64>().unwrap();
            assert_eq!(got.to_bits(), want.as_f64().unwrap().to_bits(), "{name}");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_downloads_as_hdf5_with_its_metadata_exactly_as_the_csv() {
    let lab = Lab::start(false).await;
    let id = recorded_run(&lab).await;
    let (_, run) = lab.get(&format!("/api/runs/{id}")).await;
    let (_, events) = lab.get(&format!("/api/runs/{id}/events")).await;
    let csv = download(&lab, &format!("/api/runs/{id}/recording?format=csv")).await;
    let csv = csv_columns(&csv.text().await.unwrap());
    assert_eq!(csv[0].len() as i64, run["samples"].as_i64().unwrap());

    let r = download(&lab, &format!("/api/runs/{id}/recording?format=h5")).await;
    assert_eq!(r.headers()["content-type"], "application/x-hdf5");
    assert_eq!(
        r.headers()["content-disposition"],
        format!("attachment; filename=\"run-{id}.h5\"")
    );
    let length: usize = r.headers()["content-length"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    let bytes = r.bytes().await.unwrap();
    assert_eq!(bytes.len(), length);
    assert_eq!(&bytes[..8], b"\x89HDF\r\n\x1a\n", "the HDF5 signature");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.h5");
    std::fs::write(&path, &bytes).unwrap();
    check_file(&path, &csv, &run, &events);

    // The file reads back as a recording: input u, output y, the file's units.
    let rec = server::recording::read_recording(
        &path,
        &server::recording::Mapping::time_column("t", "u", "y"),
    )
    .unwrap();
    assert_eq!(rec.values("y").unwrap(), &csv[3][..]);
    assert_eq!(rec.time_s(), csv[0]);

    // Through a share link, the same file; the built files are gone once sent.
    let (s, share) = lab
        .post("/api/shares", &json!({"kind": "run", "run_id": id}))
        .await;
    assert_eq!(s, 201, "{share}");
    let token = share["token"].as_str().unwrap();
    let shared = download(&lab, &format!("/api/share/{token}/recording?format=h5")).await;
    std::fs::write(&path, shared.bytes().await.unwrap()).unwrap();
    check_file(&path, &csv, &run, &events);
    let left: Vec<_> = std::fs::read_dir(lab.dir.path().join("exports"))
        .unwrap()
        .collect();
    assert!(left.is_empty(), "{left:?}");

    // A format that is none of them names the field and the allowed ones.
    let (s, v) = lab
        .get(&format!("/api/runs/{id}/recording?format=hdf"))
        .await;
    assert_eq!((s, v["field"].as_str()), (400, Some("format")), "{v}");
    assert_eq!(v["allowed"], "csv, json, mat, h5");
    let (s, v) = lab.get("/api/runs/9999/recording?format=h5").await;
    assert_eq!(s, 404, "{v}");
}

/// Reads `h5` with h5py and checks it against `csv` (Python's float() is exact): the
/// datasets, their dtype and units (the model's, given), and the JSON attributes.
const H5PY_CHECK: &str = r#"
import csv, json, sys
import h5py
h5, csv_path, input_unit, output_unit = sys.argv[1:5]
with open(csv_path) as f:
    rows = list(csv.reader(f))
assert rows[0] == ["t", "r", "u", "y"], rows[0]
cols = {name: [float(r[c]) for r in rows[1:]] for c, name in enumerate(rows[0])}
with h5py.File(h5, "r") as f:
    for name in ["t", "r", "u", "y"]:
        ds = f[name]
        assert ds.dtype == "float64", (name, ds.dtype)
        assert ds[:].tolist() == cols[name], name
    assert f["t"].attrs["unit"] == "s"
    assert f["u"].attrs["unit"] == input_unit, f["u"].attrs["unit"]
    assert f["y"].attrs["unit"] == f["r"].attrs["unit"] == output_unit, f["y"].attrs["unit"]
    model = json.loads(f.attrs["model"])
    assert model["input"]["unit"] == input_unit and model["output"]["unit"] == output_unit
    for key in ["run", "model", "controller", "stage", "events"]:
        json.loads(f.attrs[key])
    events = json.loads(f.attrs["events"])
    assert [e["kind"] for e in events] == ["swap", "stop"], events
    assert json.loads(f.attrs["controller"])["format"] == "piezolab.controller/1"
    assert json.loads(f.attrs["run"])["id"] == int(f.attrs["run_id"])
    assert float(f.attrs["sample_rate_hz"]) == 5000.0
    assert "rmse_um" in f["metrics"].attrs
print("h5py ok", len(cols["t"]))
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn h5py_reads_the_download_as_the_csv_and_its_attributes_as_json() {
    let lab = Lab::start(false).await;
    let id = recorded_run(&lab).await;
    let dir = tempfile::tempdir().unwrap();
    let (h5, csv) = (dir.path().join("run.h5"), dir.path().join("run.csv"));
    let r = download(&lab, &format!("/api/runs/{id}/recording?format=h5")).await;
    std::fs::write(&h5, r.bytes().await.unwrap()).unwrap();
    let r = download(&lab, &format!("/api/runs/{id}/recording?format=csv")).await;
    std::fs::write(&csv, r.bytes().await.unwrap()).unwrap();
    let model = example("ming2018-stage");
    let o = Command::new("python3")
        .args(["-c", H5PY_CHECK])
        .arg(&h5)
        .arg(&csv)
        .arg(model["input"]["unit"].as_str().unwrap())
        .arg(model["output"]["unit"].as_str().unwrap())
        .output()
        .expect("python3 runs (scripts/setup.sh installs h5py)");
    assert!(
        o.status.success(),
        "h5py check failed (h5py comes with scripts/setup.sh):\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("h5py ok"));
}

fn piezolab(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_piezolab"))
        .args(args)
        .output()
        .expect("the piezolab binary runs")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn piezolab_export_writes_each_format_from_the_lab_database() {
    let lab = Lab::start(false).await;
    let id = recorded_run(&lab).await;
    let (_, run) = lab.get(&format!("/api/runs/{id}")).await;
    let (_, events) = lab.get(&format!("/api/runs/{id}/events")).await;
    let data = lab.dir.path().to_str().unwrap().to_owned();
    let out = tempfile::tempdir().unwrap();
    let id_text = id.to_string();
    for format in ["csv", "json", "mat"] {
        let path = out.path().join(format!("run.{format}"));
        let o = piezolab(&[
            "export",
            "--run",
            &id_text,
            "--data",
            &data,
            "--out",
            path.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let served = download(&lab, &format!("/api/runs/{id}/recording?format={format}")).await;
        assert_eq!(
            std::fs::read(&path).unwrap(),
            served.bytes().await.unwrap(),
            "{format}: the file is the download"
        );
    }
    let csv = csv_columns(&std::fs::read_to_string(out.path().join("run.csv")).unwrap());
    let h5 = out.path().join("run.hdf5");
    let o = piezolab(&[
        "export",
        "--run",
        &id_text,
        "--format",
        "h5",
        "--data",
        &data,
        "--out",
        h5.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check_file(&h5, &csv, &run, &events);

    // Bad input: the option and the allowed values are named; no file is left.
    let bad = out.path().join("x.h5");
    let o = piezolab(&[
        "export",
        "--run",
        &id_text,
        "--format",
        "xlsx",
        "--data",
        &data,
        "--out",
        bad.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("option `--format`: `xlsx` is not allowed (allowed: csv, json, mat, h5)"),
        "{err}"
    );
    let o = piezolab(&[
        "export",
        "--run",
        "9999",
        "--data",
        &data,
        "--out",
        bad.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("no run with id 9999"),
        "{err}"
    );
    let o = piezolab(&[
        "export", "--run", &id_text, "--data", &data, "--out", "run.txt",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("option `--out`: extension `txt`"),
        "{err}"
    );
    let names: Vec<String> = std::fs::read_dir(out.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') || n == "x.h5")
        .collect();
    assert!(names.is_empty(), "{names:?}");
}

#[test]
fn simulate_writes_and_reads_h5_recordings() {
    let rec = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/real-piezo-5khz/recording.csv"
    );
    let model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/ming2018-stage.json"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_owned();
    let simulate = |input: &str, out: &str, unit: &str| {
        let o = piezolab(&[
            "simulate",
            "--model",
            model,
            "--input",
            input,
            "--out",
            out,
            "--input-unit",
            unit,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    simulate(rec, &path("sim.csv"), "mV");
    simulate(rec, &path("sim.h5"), "mV");
    // An .h5 input: the recording just written.
    simulate(&path("sim.h5"), &path("again.h5"), "mV");
    let mapping = server::recording::Mapping::time_column("t", "u", "y");
    let csv = server::recording::read_recording(path("sim.csv"), &mapping).unwrap();
    let h5 = server::recording::read_recording(path("sim.h5"), &mapping).unwrap();
    let again = server::recording::read_recording(path("again.h5"), &mapping).unwrap();
    assert!(
        h5.values("u") == csv.values("u"),
        "u differs from the CSV's"
    );
    assert!(
        h5.values("y") == csv.values("y"),
        "y differs from the CSV's"
    );
    assert!(again == h5, "simulating the .h5 gives another recording");
    // The units are the model's and the input option's.
    let declared = example("ming2018-stage");
    assert_eq!(h5.column("y").unwrap().unit(), declared["output"]["unit"]);
    assert_eq!(h5.column("u").unwrap().unit(), "mV");
    // The time column is the CSV's, value for value.
    let text = std::fs::read_to_string(path("sim.csv")).unwrap();
    let t: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    let file = hdf5::File::open(path("sim.h5")).unwrap();
    assert_eq!(file.dataset("t").unwrap().read_raw::<f64>().unwrap(), t);
}
