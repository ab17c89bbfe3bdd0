//! The models page: upload a recording (CSV with a column mapping, or `.mat`),
//! identify a model from it as a job with a progress bar, and see the result: its
//! figures of merit, the Bode diagram and the hysteresis loop measured versus model. The identified model
//! is stored with its provenance; the stored models are listed with where they came from.

use leptos::prelude::*;
use serde_json::{Value, json};
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::JsFuture;

use super::net;
use super::widgets::text_field;

/// Sends the chosen file as the body of `url`.
async fn upload(url: &str, file: web_sys::File) -> Result<net::Answer, String> {
    let opts = web_sys::RequestInit::new();
    opts.set_method("POST");
    opts.set_body(&file);
    let req = web_sys::Request::new_with_str_and_init(url, &opts).map_err(|e| format!("{e:?}"))?;
    let window = web_sys::window().ok_or("no window")?;
    let resp: web_sys::Response = JsFuture::from(window.fetch_with_request(&req))
        .await
        .map_err(|e| format!("{e:?}"))?
        .dyn_into()
        .map_err(|e| format!("{e:?}"))?;
    let text = JsFuture::from(resp.text().map_err(|e| format!("{e:?}"))?)
        .await
        .map_err(|e| format!("{e:?}"))?
        .as_string()
        .unwrap_or_default();
    Ok(net::Answer {
        status: resp.status(),
        body: serde_json::from_str(&text).unwrap_or(Value::Null),
    })
}

fn encode(s: &str) -> String {
    js_sys::encode_uri_component(s)
        .as_string()
        .unwrap_or_default()
}

/// The job result's figures as (name, value) rows, numbers as they are and strings
/// without quotes; the warnings are shown on their own, above the table.
fn figure_rows(result: &Value) -> Vec<(String, String)> {
    result
        .as_object()
        .map(|o| {
            o.iter()
                .filter(|(k, _)| !matches!(k.as_str(), "model_id" | "warnings"))
                .map(|(k, v)| {
                    let text = match v {
                        Value::String(s) => s.clone(),
                        Value::Null => "–".to_owned(),
                        other => other.to_string(),
                    };
                    (k.clone(), text)
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The job result's warnings (a fit that does not describe the recording, oscillating
/// weights, an ill-conditioned problem).
fn warning_lines(result: &Value) -> Vec<String> {
    result["warnings"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|w| w.as_str().map(str::to_owned))
                .collect()
        })
        .unwrap_or_default()
}

#[component]
pub fn ModelsPage() -> impl IntoView {
    let recordings = RwSignal::new(Vec::<Value>::new());
    let models = RwSignal::new(Vec::<Value>::new());
    let chosen = RwSignal::new(None::<i64>);
    let message = RwSignal::new(String::new());
    let time_col = RwSignal::new("t".to_owned());
    let rate = RwSignal::new(String::new());
    let input_col = RwSignal::new("u".to_owned());
    let output_col = RwSignal::new("y".to_owned());
    let output_unit = RwSignal::new("um".to_owned());
    let kind = RwSignal::new("identify_hysteresis".to_owned());
    let operators = RwSignal::new("10".to_owned());
    let offset = RwSignal::new("auto".to_owned());
    let weights = RwSignal::new("auto".to_owned());
    let order = RwSignal::new("6".to_owned());
    let method = RwSignal::new("frequency".to_owned());
    let others = RwSignal::new(String::new());
    let from_s = RwSignal::new(String::new());
    let to_s = RwSignal::new(String::new());
    let model_name = RwSignal::new("identified".to_owned());
    let progress = RwSignal::new(None::<f64>);
    let result = RwSignal::new(None::<(i64, Value)>);
    let file_ref = NodeRef::<leptos::html::Input>::new();

    let reload = move || {
        leptos::task::spawn_local(async move {
            if let Ok(a) = net::get("/api/recordings?limit=500").await {
                recordings.set(a.body["items"].as_array().cloned().unwrap_or_default());
            }
            if let Ok(a) = net::get("/api/models?limit=500").await {
                models.set(a.body["items"].as_array().cloned().unwrap_or_default());
            }
        });
    };
    reload();

    let send = move |_| {
        let Some(file) = file_ref
            .get_untracked()
            .and_then(|i| i.files())
            .and_then(|f| f.get(0))
        else {
            message.set("choose a file first".into());
            return;
        };
        let name = file.name();
        let format = if name.to_lowercase().ends_with(".mat") {
            "mat"
        } else {
            "csv"
        };
        let mut url = format!(
            "/api/recordings?name={}&format={format}&input={}&output={}&output_unit={}",
            encode(&name),
            encode(&input_col.get_untracked()),
            encode(&output_col.get_untracked()),
            encode(&output_unit.get_untracked())
        );
        if rate.get_untracked().trim().is_empty() {
            url.push_str(&format!("&time={}", encode(&time_col.get_untracked())));
        } else {
            url.push_str(&format!(
                "&sample_rate_hz={}",
                encode(rate.get_untracked().trim())
            ));
        }
        leptos::task::spawn_local(async move {
            match upload(&url, file).await {
                Ok(a) if a.ok() => {
                    chosen.set(a.body["id"].as_i64());
                    message.set(format!(
                        "stored recording {} ({} samples at {} Hz)",
                        a.body["id"], a.body["n_samples"], a.body["sample_rate_hz"]
                    ));
                    reload();
                }
                Ok(a) => message.set(a.error()),
                Err(e) => message.set(e),
            }
        });
    };

    let identify = move |_| {
        let Some(rid) = chosen.get_untracked() else {
            message.set("choose a recording first".into());
            return;
        };
        let num = |s: String| {
            serde_json::from_str::<Value>(s.trim())
                .ok()
                .filter(Value::is_number)
        };
        let mut body = json!({"kind": kind.get_untracked(), "recording_id": rid, "name": model_name.get_untracked(),
                              "input": input_col.get_untracked(), "output": output_col.get_untracked()});
        if let Some(v) = num(from_s.get_untracked()) {
            body["fit_from_s"] = v;
        }
        if let Some(v) = num(to_s.get_untracked()) {
            body["fit_to_s"] = v;
        }
        if kind.get_untracked() == "identify_hysteresis" {
            body["operators"] =
                num(operators.get_untracked()).unwrap_or(json!(operators.get_untracked()));
            body["output_offset"] = json!(offset.get_untracked());
            body["weights"] = json!(weights.get_untracked());
        } else {
            body["order"] = num(order.get_untracked()).unwrap_or(json!(order.get_untracked()));
            body["method"] = json!(method.get_untracked());
            body["other_inputs"] = json!(columns(&others.get_untracked()));
        }
        result.set(None);
        leptos::task::spawn_local(async move {
            let job = match net::post("/api/jobs", &body).await {
                Ok(a) if a.ok() => a.body,
                Ok(a) => return message.set(a.error()),
                Err(e) => return message.set(e),
            };
            let id = job["id"].as_i64().unwrap_or(0);
            progress.set(Some(0.0));
            match net::follow_job(id, 100, |p| progress.set(p)).await {
                Ok(r) => {
                    message.set(format!("job {id} done: model {} stored", r["model_id"]));
                    result.set(Some((rid, r)));
                    reload();
                }
                Err(e) => message.set(e),
            }
        });
    };

    view! {
        <section class="panel">
            <h2>"Upload a recording"</h2>
            <input type="file" id="file" accept=".csv,.mat" node_ref=file_ref/>
            {text_field("time", "time column", time_col)}
            {text_field("rate", "or sample rate (Hz)", rate)}
            {text_field("input", "input column (V)", input_col)}
            {text_field("output", "output column", output_col)}
            {text_field("output_unit", "output unit", output_unit)}
            <div class="buttons"><button id="upload" on:click=send>"Upload"</button></div>
            <h2>"Recordings"</h2>
            <table id="recordings">
                {move || recordings.get().into_iter().rev().map(|r| {
                    let id = r["id"].as_i64().unwrap_or(0);
                    view! { <tr>
                        <td><input type="radio" name="recording" prop:checked=move || chosen.get() == Some(id) on:change=move |_| chosen.set(Some(id))/></td>
                        <td>{id}</td><td>{r["name"].as_str().unwrap_or("").to_owned()}</td>
                        <td>{format!("{} samples, {} Hz", r["n_samples"], r["sample_rate_hz"])}</td>
                    </tr> }
                }).collect_view()}
            </table>
            <h2>"Models"</h2>
            <table id="models">
                {move || models.get().into_iter().rev().map(|m| {
                    let p = &m["provenance"];
                    let origin = p["procedure"].as_str().or(p["source"].as_str()).unwrap_or("").to_owned();
                    view! { <tr>
                        <td><a href=format!("/api/models/{}", m["id"])>{m["id"].to_string()}</a></td>
                        <td>{m["name"].as_str().unwrap_or("").to_owned()}</td>
                        <td>{format!("{} Hz", m["sample_rate_hz"])}</td>
                        <td class="hint">{origin}</td>
                    </tr> }
                }).collect_view()}
            </table>
        </section>
        <section class="live">
            <h2>"Identify"</h2>
            <select name="procedure" on:change=move |ev| kind.set(event_target_value(&ev))>
                <option value="identify_hysteresis">"P-I hysteresis (000 §2.3.2, least squares)"</option>
                <option value="identify_dynamics">"linear dynamics (H1 and a discrete model)"</option>
            </select>
            {text_field("model_name", "model name", model_name)}
            {text_field("fit_from_s", "fit from (s)", from_s)}
            {text_field("fit_to_s", "fit to (s)", to_s)}
            <Show when=move || kind.get() == "identify_hysteresis" fallback=move || view! { <DynamicsOptions order method others/> }>
                {text_field("operators", "operators", operators)}
                {text_field("output_offset", "output offset (auto, fit, number)", offset)}
                <label for="weights">"weights"</label>
                <select id="weights" name="weights" on:change=move |ev| weights.set(event_target_value(&ev))>
                    <option value="auto">"auto (plain unless the weights oscillate, then monotone)"</option>
                    <option value="plain">"plain least squares"</option>
                    <option value="monotone">"monotone (q_i ≥ 0 beyond the first)"</option>
                    <option value="regularised">"regularised (Tikhonov, GCV)"</option>
                </select>
            </Show>
            <div class="buttons"><button id="identify" on:click=identify>"Identify"</button>
                {move || progress.get().map(|p| view! { <progress id="progress" max="1" value=p.to_string()></progress> })}
            </div>
            <p id="models-message">{move || message.get()}</p>
            {move || result.get().map(|(rid, r)| {
                let mid = r["model_id"].as_i64().unwrap_or(0);
                let figures = figure_rows(&r);
                let warnings = warning_lines(&r);
                view! {
                    {(!warnings.is_empty()).then(|| view! {
                        <div id="fit-warnings" class="warning" role="alert">
                            <strong>"Warning: "</strong>
                            <ul>{warnings.into_iter().map(|w| view! { <li>{w}</li> }).collect_view()}</ul>
                        </div>
                    })}
                    <table id="figures">{figures.into_iter().map(|(k, v)| view! { <tr><th>{k}</th><td>{v}</td></tr> }).collect_view()}</table>
                    <p><a href=format!("/api/models/{mid}")>{format!("model {mid} (stored, with its provenance)")}</a></p>
                    <img id="bode" class="plot" alt="Bode: measured and model" src=format!("/api/recordings/{rid}/bode?model_id={mid}")/>
                    <img id="loop" class="plot" alt="hysteresis loop: measured and model" src=format!("/api/recordings/{rid}/hysteresis?model_id={mid}")/>
                }
            })}
        </section>
    }
}

/// The column names of a comma-separated list, blanks left out.
fn columns(text: &str) -> Vec<String> {
    text.split(',')
        .map(str::trim)
        .filter(|c| !c.is_empty())
        .map(str::to_owned)
        .collect()
}

/// The dynamics fit's options: its order, how it is fitted, and the other actuators'
/// command columns driven at the same time (each becomes a coupling path).
#[component]
fn DynamicsOptions(
    order: RwSignal<String>,
    method: RwSignal<String>,
    others: RwSignal<String>,
) -> impl IntoView {
    view! {
        {text_field("order", "order", order)}
        <label for="method">"method"</label>
        <select id="method" name="method" on:change=move |ev| method.set(event_target_value(&ev))>
            <option value="frequency">"frequency (a rational model per path, fitted to the H1 estimate)"</option>
            <option value="arx">"ARX (one denominator shared by every path, least squares in time)"</option>
        </select>
        {text_field("other_inputs", "other actuators' columns (comma-separated)", others)}
    }
}
