//! The diagnose page (`#/diagnose`, `#/diagnosis/ID`): pick a stored model and a
//! recording, run the mismatch finder as a job with a progress bar, and read its
//! report: the verdict in plain words, the held-out RMSE before and after with the
//! sensor noise, the ranked findings, the residual tests, the residual and
//! before/after plots (and the Bode plot when a finding has a band); accept the
//! augmented model as a new model, or accept it and retune a controller on it, then
//! run both controllers and compare them. Past diagnoses are listed and can be opened.

use leptos::prelude::*;
use serde_json::{Value, json};

use super::net;
use super::tune::{RunBoth, TuneTable, items, picker, tune_job};
use super::widgets::text_field;

/// A number with four significant decimals, or a dash.
fn num(v: &Value) -> String {
    match v.as_f64() {
        Some(x) if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e5) => format!("{x:.3e}"),
        Some(x) => format!("{x:.4}"),
        None => "—".to_owned(),
    }
}

/// `[a, b]` pairs as `a–b` with a unit.
fn intervals(v: &Value, unit: &str) -> String {
    let list: Vec<String> = v
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| format!("{}–{} {unit}", num(&p[0]), num(&p[1])))
        .collect();
    if list.is_empty() {
        "—".to_owned()
    } else {
        list.join(", ")
    }
}

fn pass(v: &Value) -> &'static str {
    match v.as_bool() {
        Some(true) => "pass",
        Some(false) => "fail",
        None => "—",
    }
}

/// The verdict of a report, in plain words.
fn verdict(r: &Value) -> String {
    let unit = r["unit"].as_str().unwrap_or("");
    if r["mismatch"].as_bool() == Some(true) {
        let names: Vec<String> = r["findings"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|f| f["effect"].as_str().map(|e| e.replace('_', " ")))
            .collect();
        format!(
            "The model misses something: {}. With the findings added, the held-out RMSE falls from {} to {} {unit} (sensor noise {} {unit}).",
            names.join(", then "),
            num(&r["rmse_before_um"]),
            num(&r["rmse_after_um"]),
            num(&r["noise_rms_um"])
        )
    } else {
        format!(
            "No significant mismatch: the residual ({} {unit} RMS on held-out samples) is at the sensor's noise ({} {unit}) or no candidate explains a tenth of it, and it is white.",
            num(&r["rmse_before_um"]),
            num(&r["noise_rms_um"])
        )
    }
}

/// One diagnosis (`GET /api/diagnoses/{id}`) with its plots and the accept button.
#[component]
fn Report(d: Value) -> impl IntoView {
    let id = d["id"].as_i64().unwrap_or(0);
    let r = d["report"].clone();
    let unit = r["unit"].as_str().unwrap_or("").to_owned();
    let findings = r["findings"].as_array().cloned().unwrap_or_default();
    let rejected = r["rejected"].as_array().cloned().unwrap_or_default();
    let acceptable = findings.iter().any(|f| !f["extension"].is_null());
    let has_band = findings.iter().any(|f| !f["band_hz"].is_null());
    let accept_name = RwSignal::new(format!(
        "model {} with diagnosis {id}",
        d["model_id"]
            .as_i64()
            .map_or("?".to_owned(), |m| m.to_string())
    ));
    let accepted = RwSignal::new(String::new());
    let accept = move |_| {
        let body = json!({"name": accept_name.get_untracked()});
        leptos::task::spawn_local(async move {
            match net::post(&format!("/api/diagnoses/{id}/accept"), &body).await {
                Ok(a) if a.ok() => accepted.set(format!(
                    "stored model {}: {}",
                    a.body["id"],
                    a.body["name"].as_str().unwrap_or("")
                )),
                Ok(a) => accepted.set(a.error()),
                Err(e) => accepted.set(e),
            }
        });
    };
    let retune = retune_panel(id, accept_name, acceptable, r["noise_rms_um"].as_f64());
    let residual = residual_tables(&r, &unit);
    let plot = |kind: &str| format!("/api/diagnoses/{id}/plot/{kind}.svg");
    view! {
        <section class="live" id="report">
            <h2>{format!("Diagnosis {id}: model {} against {}", d["model_id"],
                match (d["recording_id"].as_i64(), d["run_id"].as_i64()) {
                    (Some(r), _) => format!("recording {r}"),
                    (None, Some(run)) => format!("run {run}"),
                    _ => "a deleted recording".to_owned(),
                })}</h2>
            <p id="verdict">{verdict(&r)}</p>
            <table id="rmse">
                <tr><th>"held-out RMSE, model as given"</th><td>{format!("{} {unit}", num(&r["rmse_before_um"]))}</td></tr>
                <tr><th>"held-out RMSE, with the findings"</th><td>{format!("{} {unit}", num(&r["rmse_after_um"]))}</td></tr>
                <tr><th>"sensor noise (estimated)"</th><td>{format!("{} {unit}", num(&r["noise_rms_um"]))}</td></tr>
            </table>
            <h2>"Findings, most important first"</h2>
            {findings_list(findings)}
            {(!rejected.is_empty()).then(|| view! {
                <h2>"Fitted but not named"</h2>
                <ul id="rejected">
                    {rejected.into_iter().map(|r| view! {
                        <li>{r["reason"].as_str().unwrap_or("").to_owned()}</li>
                    }).collect_view()}
                </ul>
            })}
            <div class="buttons">
                <input name="accept_name" prop:value=move || accept_name.get() on:input=move |ev| accept_name.set(event_target_value(&ev))/>
                <button id="accept" disabled={!acceptable} on:click=accept>"Accept: save the augmented model"</button>
                <span id="accept-message">{move || accepted.get()}</span>
            </div>
            {retune}
            {residual}
            <img id="residual-plot" class="plot" alt="residual before and after, the findings' windows shaded" src=plot("residual")/>
            <img id="overlay-plot" class="plot" alt="measured, model and augmented model" src=plot("overlay")/>
            {has_band.then(|| view! { <img id="bode-plot" class="plot" alt="Bode: model and augmented model, the findings' bands shaded" src=plot("bode")/> })}
        </section>
    }
}

/// The list of findings with their parameters, windows, band and cut.
fn findings_list(findings: Vec<Value>) -> impl IntoView {
    view! {
        <ol id="findings">
            {findings.into_iter().map(|f| {
                let spread = &f["uncertainty"];
                let params: Vec<String> = f["parameters"].as_object().into_iter().flatten()
                    .map(|(k, v)| match spread.get(k) {
                        Some(s) if s.is_number() => format!("{k} = {} ± {}", num(v), num(s)),
                        _ => format!("{k} = {}", num(v)),
                    }).collect();
                view! {
                    <li>
                        <b class="effect">{f["effect"].as_str().unwrap_or("").to_owned()}</b>": "
                        {f["explanation"].as_str().unwrap_or("").to_owned()}
                        <div class="hint">{format!("parameters: {}; windows: {}; band: {}; held-out RMSE {} → {}",
                            if params.is_empty() { "—".to_owned() } else { params.join(", ") },
                            intervals(&f["time_windows_s"], "s"),
                            if f["band_hz"].is_null() { "—".to_owned() } else { format!("{}–{} Hz", num(&f["band_hz"][0]), num(&f["band_hz"][1])) },
                            num(&f["rmse_before_um"]), num(&f["rmse_after_um"]))}</div>
                    </li>
                }
            }).collect_view()}
        </ol>
    }
}

/// The residual tests and the motion phases of the model as given and with the findings.
fn residual_tables(r: &Value, unit: &str) -> impl IntoView + use<> {
    let before = r["residual_before"].clone();
    let after = r["residual_after"].clone();
    let (b, a) = (before.clone(), after.clone());
    let tests_row = move |label: &'static str, f: fn(&Value) -> String| {
        view! { <tr><th>{label}</th><td>{f(&b)}</td><td>{f(&a)}</td></tr> }
    };
    let rows = vec![
        tests_row("RMSE, whole recording", |t| num(&t["rmse_um"])),
        tests_row("whiteness (lags 1-25)", |t| {
            format!(
                "{} (max {} at lag {})",
                pass(&t["whiteness"]["passed"]),
                num(&t["whiteness"]["max_abs"]),
                t["whiteness"]["at_lag"]
            )
        }),
        tests_row("correlation with the input", |t| {
            pass(&t["input_correlation"]["passed"]).to_owned()
        }),
        tests_row("bands over the noise floor", |t| {
            intervals(&t["excess_bands_hz"], "Hz")
        }),
        tests_row("trend (per s)", |t| num(&t["trend_um_per_s"])),
    ];
    let phases: Vec<(String, String, String, String)> = before["motion"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|m| {
            let phase = m["phase"].as_str().unwrap_or("").to_owned();
            let after_rms = after["motion"]
                .as_array()
                .into_iter()
                .flatten()
                .find(|a| a["phase"] == m["phase"])
                .map_or("—".to_owned(), |a| num(&a["rmse_um"]));
            (
                phase,
                format!("{:.0} %", m["fraction"].as_f64().unwrap_or(0.0) * 100.0),
                num(&m["rmse_um"]),
                after_rms,
            )
        })
        .collect();
    view! {
        <h2>"Residual tests"</h2>
        <table id="residual-tests">
            <tr><th></th><th>"model as given"</th><th>"with the findings"</th></tr>
            {rows}
        </table>
        <table id="motion">
            <tr><th>"motion phase"</th><th>"share"</th><th>{format!("RMS as given ({unit})")}</th><th>{format!("RMS with the findings ({unit})")}</th></tr>
            {phases.into_iter().map(|(p, f, b, a)| view! { <tr><td>{p}</td><td>{f}</td><td>{b}</td><td>{a}</td></tr> }).collect_view()}
        </table>
    }
}

/// "Accept and retune": stores the augmented model (named `name`), tunes the chosen
/// controller on it as a job (with the diagnosis's estimate of the sensor's `noise` in
/// the simulations), shows the table, and offers to run both controllers.
fn retune_panel(
    id: i64,
    name: RwSignal<String>,
    acceptable: bool,
    noise: Option<f64>,
) -> impl IntoView {
    let configs = RwSignal::new(Vec::<Value>::new());
    let config_id = RwSignal::new(None::<i64>);
    let progress = RwSignal::new(None::<f64>);
    let message = RwSignal::new(String::new());
    // (accepted model, old configuration, the job's result)
    let done = RwSignal::new(None::<(i64, i64, Value)>);
    leptos::task::spawn_local(async move {
        let c = items("/api/configs?limit=500").await;
        config_id.set(c.last().and_then(|v| v["id"].as_i64()));
        configs.set(c);
    });
    let go = move |_| {
        let Some(cid) = config_id.get_untracked() else {
            message.set("choose the controller in use first".into());
            return;
        };
        let body = json!({"name": name.get_untracked()});
        done.set(None);
        leptos::task::spawn_local(async move {
            let model = match net::post(&format!("/api/diagnoses/{id}/accept"), &body).await {
                Ok(a) if a.ok() => a.body["id"].as_i64().unwrap_or(0),
                Ok(a) => return message.set(a.error()),
                Err(e) => return message.set(e),
            };
            let job = json!({"kind": "tune", "model_id": model, "config_id": cid,
                             "sensor_noise_rms": noise, "keep_own": true});
            if let Some(r) = tune_job(job, progress, message).await {
                done.set(Some((model, cid, r)));
            }
        });
    };
    view! {
        <div class="buttons">
            {picker("retune_config", "controller in use", configs, config_id)}
            <button id="accept-retune" disabled={!acceptable} on:click=go>"Accept and retune"</button>
            {move || progress.get().map(|p| view! { <progress id="retune-progress" max="1" value=p.to_string()></progress> })}
            <span id="retune-message">{move || message.get()}</span>
        </div>
        {move || done.get().map(|(model, old, r)| {
            let reference = r["report"]["references"][0].as_str().unwrap_or("").to_owned();
            view! {
                <TuneTable report=r["report"].clone()/>
                {r["config_id"].as_i64().map(|new| view! { <RunBoth model=model old=old new=new reference=reference/> })}
            }
        })}
    }
}

/// Starts the diagnose job `body` and follows it; when it is done, opens the
/// diagnosis at its own address, so that it can be reopened.
async fn run_diagnosis(body: Value, message: RwSignal<String>, progress: RwSignal<Option<f64>>) {
    let job = match net::post("/api/jobs", &body).await {
        Ok(a) if a.ok() => a.body,
        Ok(a) => return message.set(a.error()),
        Err(e) => return message.set(e),
    };
    let id = job["id"].as_i64().unwrap_or(0);
    message.set(format!("job {id}: trying the candidate effects"));
    progress.set(Some(0.0));
    match net::follow_job(id, 150, |p| progress.set(p)).await {
        Ok(r) => {
            let did = r["diagnosis_id"].as_i64().unwrap_or(0);
            message.set(format!("job {id} done: diagnosis {did}"));
            if let Some(w) = web_sys::window() {
                let _ = w.location().set_hash(&format!("/diagnosis/{did}"));
            }
        }
        Err(e) => {
            progress.set(None);
            message.set(e);
        }
    }
}

/// A `<select name=name>` over the stored `items`, choosing `chosen` by id; `label`
/// names each.
fn choice(
    name: &'static str,
    items: RwSignal<Vec<Value>>,
    chosen: RwSignal<Option<i64>>,
    label: fn(&Value) -> String,
) -> impl IntoView {
    view! {
        <label class="field wide"><span>{name}</span>
            <select name=name on:change=move |ev| chosen.set(event_target_value(&ev).parse().ok())>
                {move || items.get().into_iter().map(|m| {
                    let id = m["id"].as_i64().unwrap_or(0);
                    view! { <option value=id.to_string() selected=move || chosen.get() == Some(id)>{label(&m)}</option> }
                }).collect_view()}
            </select></label>
    }
}

/// One row of the past diagnoses' table.
fn past_row(p: Value) -> impl IntoView {
    let id = p["id"].as_i64().unwrap_or(0);
    let effects: Vec<String> = p["effects"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|e| e.as_str().map(str::to_owned))
        .collect();
    let data = match (p["recording_id"].as_i64(), p["run_id"].as_i64()) {
        (Some(r), _) => format!("recording {r}"),
        (None, Some(run)) => format!("run {run}"),
        _ => "deleted".to_owned(),
    };
    view! { <tr>
        <td><a href=format!("#/diagnosis/{id}")>{id}</a></td>
        <td>{p["model_id"].to_string()}</td><td>{data}</td>
        <td>{if effects.is_empty() { "no mismatch".to_owned() } else { effects.join(", ") }}</td>
        <td>{format!("{} → {} {}", num(&p["rmse_before_um"]), num(&p["rmse_after_um"]), p["unit"].as_str().unwrap_or(""))}</td>
    </tr> }
}

/// The page; `open` is the diagnosis of `#/diagnosis/ID`.
#[component]
pub fn DiagnosePage(open: Option<i64>) -> impl IntoView {
    let models = RwSignal::new(Vec::<Value>::new());
    let recordings = RwSignal::new(Vec::<Value>::new());
    let past = RwSignal::new(Vec::<Value>::new());
    let model_id = RwSignal::new(None::<i64>);
    let recording_id = RwSignal::new(None::<i64>);
    let input_col = RwSignal::new("u".to_owned());
    let output_col = RwSignal::new("y".to_owned());
    let other_cols = RwSignal::new(String::new());
    let progress = RwSignal::new(None::<f64>);
    let message = RwSignal::new(String::new());
    let shown = RwSignal::new(None::<Value>);

    let last_id = |items: &[Value]| items.last().and_then(|m| m["id"].as_i64());
    leptos::task::spawn_local(async move {
        if let Ok(a) = net::get("/api/models?limit=500").await {
            let items = a.body["items"].as_array().cloned().unwrap_or_default();
            model_id.set(last_id(&items));
            models.set(items);
        }
        if let Ok(a) = net::get("/api/recordings?limit=500").await {
            let items = a.body["items"].as_array().cloned().unwrap_or_default();
            recording_id.set(last_id(&items));
            recordings.set(items);
        }
        if let Ok(a) = net::get("/api/diagnoses?limit=500").await {
            past.set(a.body["items"].as_array().cloned().unwrap_or_default());
        }
    });
    if let Some(id) = open {
        leptos::task::spawn_local(async move {
            match net::get(&format!("/api/diagnoses/{id}")).await {
                Ok(a) if a.ok() => shown.set(Some(a.body)),
                Ok(a) => message.set(a.error()),
                Err(e) => message.set(e),
            }
        });
    }

    let diagnose = move |_| {
        let (Some(mid), Some(rid)) = (model_id.get_untracked(), recording_id.get_untracked())
        else {
            message.set("choose a model and a recording first".into());
            return;
        };
        let others: Vec<String> = other_cols
            .get_untracked()
            .split(',')
            .map(|c| c.trim().to_owned())
            .filter(|c| !c.is_empty())
            .collect();
        let body = json!({"kind": "diagnose", "model_id": mid, "recording_id": rid,
                          "input": input_col.get_untracked(), "output": output_col.get_untracked(),
                          "other_inputs": others});
        shown.set(None);
        leptos::task::spawn_local(run_diagnosis(body, message, progress));
    };

    view! {
        <section class="panel">
            <h2>"Diagnose a model against a recording"</h2>
            <p class="hint">"Where do simulation and measurement differ, and which physics does the model lack? Effects are fitted on alternate 50 ms blocks and judged on the others."</p>
            {choice("model", models, model_id, |m| format!("{}: {} ({} Hz)", m["id"], m["name"].as_str().unwrap_or(""), m["sample_rate_hz"]))}
            {choice("recording", recordings, recording_id, |r| format!("{}: {} ({} samples, {} Hz)", r["id"], r["name"].as_str().unwrap_or(""), r["n_samples"], r["sample_rate_hz"]))}
            {text_field("diag_input", "input column", input_col)}
            {text_field("diag_output", "output column", output_col)}
            {text_field("diag_others", "other actuators' command columns (comma-separated, optional)", other_cols)}
            <div class="buttons"><button id="diagnose" on:click=diagnose>"Diagnose"</button>
                {move || progress.get().map(|p| view! { <progress id="diagnose-progress" max="1" value=p.to_string()></progress> })}
            </div>
            <p id="diagnose-message">{move || message.get()}</p>
            <h2>"Past diagnoses"</h2>
            <table id="diagnoses">
                <tr><th>"id"</th><th>"model"</th><th>"data"</th><th>"verdict"</th><th>"RMSE before → after"</th></tr>
                {move || past.get().into_iter().rev().map(past_row).collect_view()}
            </table>
        </section>
        {move || shown.get().map(|d| view! { <Report d=d/> })}
    }
}
