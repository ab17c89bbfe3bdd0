//! The tune page (`#/tune`): pick a stored model and a controller configuration,
//! give the references and the margins, and search the gains as a job with a
//! progress bar; the table of the controller's own gains and the best candidates
//! (metric per reference, GM and PM on the model's linear chain) and the stored
//! configuration with the pick. The diagnose page's "Accept and retune" uses the
//! same job and table, and [`RunBoth`] to run both controllers and compare them.

use leptos::prelude::*;
use serde_json::{Value, json};

use super::net;
use super::runs::ComparisonTable;
use super::widgets::text_field;

fn num(v: &Value, digits: usize) -> String {
    v.as_f64()
        .map_or("—".to_owned(), |x| format!("{x:.digits$}"))
}

/// The gains of a `TunedGains` as one line.
fn gains(g: &Value) -> String {
    match g["kind"].as_str() {
        Some("mpc") => {
            let ki = if g["ki"].is_null() {
                String::new()
            } else {
                format!(" Ki {}", num(&g["ki"], 2))
            };
            format!(
                "Np {} Nc {} Q0 {} R0 {}{ki}",
                g["np"],
                g["nc"],
                num(&g["q0"], 3),
                num(&g["r0"], 4)
            )
        }
        Some("pi") => format!("Kp {} Ki {}", num(&g["kp"], 4), num(&g["ki"], 1)),
        _ => "—".to_owned(),
    }
}

/// A tune report (`piezolab.tune-report/1`) as a table: the controller's own gains,
/// then the best candidates.
#[component]
pub fn TuneTable(report: Value) -> impl IntoView {
    let unit = report["unit"].as_str().unwrap_or("").to_owned();
    let metric = match report["metric"].as_str() {
        Some("maxe") => "MAXE",
        _ => "RMSE",
    };
    let refs: Vec<String> = report["references"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|r| r.as_str().map(str::to_owned))
        .collect();
    let mut rows = vec![("own gains".to_owned(), report["base"].clone())];
    rows.extend(
        report["ranked"]
            .as_array()
            .into_iter()
            .flatten()
            .enumerate()
            .map(|(i, c)| ((i + 1).to_string(), c.clone())),
    );
    view! {
        <table id="tune-table">
            <caption>{format!("{metric} over {} ({unit}); margins on the model's linear chain (at least {} dB, {}°); {} candidates",
                refs.join("; "), report["min_gm_db"], report["min_pm_deg"], report["evaluated"])}</caption>
            <tr><th></th><th>"gains"</th><th>{metric}</th><th>"GM (dB)"</th><th>"PM (°)"</th><th>"RMSE per reference"</th></tr>
            {rows.into_iter().map(|(label, c)| {
                let per: Vec<String> = c["rmse"].as_array().into_iter().flatten().map(|v| num(v, 5)).collect();
                view! { <tr>
                    <td>{label}</td><td>{gains(&c["gains"])}</td><td>{num(&c["cost"], 5)}</td>
                    <td>{num(&c["gm_db"], 1)}</td><td>{num(&c["pm_deg"], 1)}</td><td>{per.join(" ")}</td>
                </tr> }
            }).collect_view()}
        </table>
    }
}

/// Starts a tune job with `body` and follows it; the job's result.
pub async fn tune_job(
    body: Value,
    progress: RwSignal<Option<f64>>,
    message: RwSignal<String>,
) -> Option<Value> {
    let job = match net::post("/api/jobs", &body).await {
        Ok(a) if a.ok() => a.body,
        Ok(a) => {
            message.set(a.error());
            return None;
        }
        Err(e) => {
            message.set(e);
            return None;
        }
    };
    let id = job["id"].as_i64().unwrap_or(0);
    message.set(format!(
        "job {id}: closed-loop simulations of the candidates"
    ));
    progress.set(Some(0.0));
    match net::follow_job(id, 150, |p| progress.set(p)).await {
        Ok(r) => {
            message.set(match r["config_id"].as_i64() {
                Some(c) => format!("job {id} done: the pick is stored as configuration {c}"),
                None => format!(
                    "job {id} done: {}",
                    r["message"].as_str().unwrap_or("nothing stored")
                ),
            });
            Some(r)
        }
        Err(e) => {
            progress.set(None);
            message.set(e);
            None
        }
    }
}

/// The items of a list endpoint.
pub async fn items(url: &str) -> Vec<Value> {
    match net::get(url).await {
        Ok(a) => a.body["items"].as_array().cloned().unwrap_or_default(),
        Err(_) => Vec::new(),
    }
}

/// A `<select>` over stored items (`id: name`), bound to `sig`.
pub fn picker(
    name: &'static str,
    label: &'static str,
    list: RwSignal<Vec<Value>>,
    sig: RwSignal<Option<i64>>,
) -> impl IntoView {
    view! {
        <label class="field wide"><span>{label}</span>
            <select name=name on:change=move |ev| sig.set(event_target_value(&ev).parse().ok())>
                {move || list.get().into_iter().map(|m| {
                    let id = m["id"].as_i64().unwrap_or(0);
                    view! { <option value=id.to_string() selected=move || sig.get() == Some(id)>
                        {format!("{id}: {}", m["name"].as_str().unwrap_or(""))}</option> }
                }).collect_view()}
            </select></label>
    }
}

/// Runs the configurations `old` and `new` on a stage with `model`, tracking the
/// report's first reference, then shows the two in the papers' comparison table.
#[component]
pub fn RunBoth(model: i64, old: i64, new: i64, reference: String) -> impl IntoView {
    let stages = RwSignal::new(Vec::<Value>::new());
    let stage = RwSignal::new(None::<i64>);
    let table = RwSignal::new(None::<Value>);
    let message = RwSignal::new(String::new());
    leptos::task::spawn_local(async move {
        let list = items("/api/stages?limit=500").await;
        stage.set(list.first().and_then(|s| s["id"].as_i64()));
        stages.set(list);
    });
    let run_both = move |_| {
        let Some(st) = stage.get_untracked() else {
            message.set("choose a stage first".into());
            return;
        };
        let reference = reference.clone();
        leptos::task::spawn_local(async move {
            let mut ids = Vec::new();
            for (config, label) in [(old, "gains in use"), (new, "retuned")] {
                let body = json!({"stage_id": st, "model_id": model, "config_id": config,
                                  "reference": reference, "duration_s": 2.0, "label": label});
                match net::post("/api/runs", &body).await {
                    Ok(a) if a.ok() => ids.push(a.body["id"].as_i64().unwrap_or(0)),
                    Ok(a) => return message.set(a.error()),
                    Err(e) => return message.set(e),
                }
                message.set(format!("run {} ({label}) going", ids[ids.len() - 1]));
                // One stage runs one loop at a time: wait for this run to end.
                loop {
                    net::sleep_ms(200).await;
                    let id = ids[ids.len() - 1];
                    match net::get(&format!("/api/runs/{id}")).await {
                        Ok(a) if a.body["status"] != "running" && a.body["status"] != "queued" => {
                            break;
                        }
                        Ok(_) => {}
                        Err(e) => return message.set(e),
                    }
                }
            }
            let list = ids.iter().map(i64::to_string).collect::<Vec<_>>().join(",");
            match net::get(&format!("/api/comparison?runs={list}")).await {
                Ok(a) if a.ok() => {
                    message.set(format!("runs {list}"));
                    table.set(Some(a.body));
                }
                Ok(a) => message.set(a.error()),
                Err(e) => message.set(e),
            }
        });
    };
    view! {
        <div class="buttons">
            {picker("run_both_stage", "stage", stages, stage)}
            <button id="run-both" on:click=run_both>"Run both on the stage and compare"</button>
            <span id="run-both-message">{move || message.get()}</span>
        </div>
        {move || table.get().map(|t| view! { <ComparisonTable table=t/> })}
    }
}

/// The page.
#[component]
pub fn TunePage() -> impl IntoView {
    let models = RwSignal::new(Vec::<Value>::new());
    let configs = RwSignal::new(Vec::<Value>::new());
    let model_id = RwSignal::new(None::<i64>);
    let config_id = RwSignal::new(None::<i64>);
    let references = RwSignal::new(String::new());
    let min_gm = RwSignal::new("6".to_owned());
    let min_pm = RwSignal::new("45".to_owned());
    let progress = RwSignal::new(None::<f64>);
    let message = RwSignal::new(String::new());
    let result = RwSignal::new(None::<Value>);
    leptos::task::spawn_local(async move {
        let m = items("/api/models?limit=500").await;
        model_id.set(m.last().and_then(|v| v["id"].as_i64()));
        models.set(m);
        let c = items("/api/configs?limit=500").await;
        config_id.set(c.last().and_then(|v| v["id"].as_i64()));
        configs.set(c);
    });
    let tune = move |_| {
        let (Some(mid), Some(cid)) = (model_id.get_untracked(), config_id.get_untracked()) else {
            message.set("choose a model and a controller first".into());
            return;
        };
        let refs: Vec<String> = references
            .get_untracked()
            .split(';')
            .map(|r| r.trim().to_owned())
            .filter(|r| !r.is_empty())
            .collect();
        let number = |s: RwSignal<String>| s.get_untracked().trim().parse::<f64>().ok();
        let body = json!({"kind": "tune", "model_id": mid, "config_id": cid, "references": refs,
                          "min_gm_db": number(min_gm), "min_pm_deg": number(min_pm)});
        result.set(None);
        leptos::task::spawn_local(async move {
            if let Some(r) = tune_job(body, progress, message).await {
                result.set(Some(r));
            }
        });
    };
    view! {
        <section class="panel">
            <h2>"Tune a controller's gains on a model"</h2>
            <p class="hint">"The gains (MPC: Np, Nc, R0, Ki; PI: Kp, Ki) are searched on closed-loop simulations of the whole model, its hysteresis and every extension, within the gain and phase margins of its linear chain. The controller's parts and bounds are kept."</p>
            {picker("tune_model", "model", models, model_id)}
            {picker("tune_config", "controller", configs, config_id)}
            {text_field("tune_references", "references, separated by ; (empty: 1, 10 and 20 Hz sines)", references)}
            {text_field("tune_min_gm", "smallest gain margin (dB)", min_gm)}
            {text_field("tune_min_pm", "smallest phase margin (°)", min_pm)}
            <div class="buttons"><button id="tune" on:click=tune>"Tune"</button>
                {move || progress.get().map(|p| view! { <progress id="tune-progress" max="1" value=p.to_string()></progress> })}
            </div>
            <p id="tune-message">{move || message.get()}</p>
            {move || result.get().map(|r| view! { <TuneTable report=r["report"].clone()/> })}
        </section>
    }
}
