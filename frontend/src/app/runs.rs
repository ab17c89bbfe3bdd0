//! The runs: a searchable list with a comparison of the selected runs in the papers'
//! Table 2/3 form (best value per row marked; CSV and Markdown downloads), and a run's
//! page with its metrics, plots and share link.

use leptos::prelude::*;
use serde_json::{Value, json};

use super::net;

fn number(v: &Value) -> String {
    v.as_f64().map_or("—".to_owned(), |x| format!("{x:.4}"))
}

#[component]
pub fn RunsPage() -> impl IntoView {
    let runs = RwSignal::new(Vec::<Value>::new());
    let search = RwSignal::new(String::new());
    let selected = RwSignal::new(Vec::<i64>::new());
    let table = RwSignal::new(None::<Value>);
    let message = RwSignal::new(String::new());
    leptos::task::spawn_local(async move {
        match net::get("/api/runs?limit=500").await {
            Ok(a) if a.ok() => runs.set(a.body["items"].as_array().cloned().unwrap_or_default()),
            Ok(a) => message.set(a.error()),
            Err(e) => message.set(e),
        }
    });
    let compare = move |_| {
        let ids = selected.get_untracked();
        let list = ids.iter().map(i64::to_string).collect::<Vec<_>>().join(",");
        leptos::task::spawn_local(async move {
            match net::get(&format!("/api/comparison?runs={list}")).await {
                Ok(a) if a.ok() => {
                    message.set(String::new());
                    table.set(Some(a.body));
                }
                Ok(a) => message.set(a.error()),
                Err(e) => message.set(e),
            }
        });
    };
    let shown = move || {
        let q = search.get().to_lowercase();
        runs.get()
            .into_iter()
            .rev()
            .filter(|r| {
                q.is_empty()
                    || format!(
                        "{} {} {} {}",
                        r["id"], r["label"], r["reference"], r["status"]
                    )
                    .to_lowercase()
                    .contains(&q)
            })
            .collect::<Vec<_>>()
    };
    let ids_param = move || {
        selected
            .get()
            .iter()
            .map(i64::to_string)
            .collect::<Vec<_>>()
            .join(",")
    };
    view! {
        <section>
            <h2>"Runs"</h2>
            <input id="search" placeholder="search label, reference, status" on:input=move |ev| search.set(event_target_value(&ev))/>
            <table id="runs">
                <tr><th></th><th>"run"</th><th>"controller"</th><th>"reference"</th><th>"status"</th><th>"RMSE"</th><th>"MAXE"</th></tr>
                {move || shown().into_iter().map(|r| {
                    let id = r["id"].as_i64().unwrap_or(0);
                    view! {
                        <tr>
                            <td><input type="checkbox" class="pick" data-run=id.to_string() on:change=move |ev| {
                                let on = event_target_checked(&ev);
                                selected.update(|s| { s.retain(|x| *x != id); if on { s.push(id); } });
                            }/></td>
                            <td><a href=format!("#/run/{id}")>{id}</a></td>
                            <td>{r["label"].as_str().unwrap_or("").to_owned()}</td>
                            <td><code>{r["reference"].as_str().unwrap_or("").to_owned()}</code></td>
                            <td>{r["status"].as_str().unwrap_or("").to_owned()}</td>
                            <td>{number(&r["metrics"]["rmse_um"])}</td>
                            <td>{number(&r["metrics"]["maxe_um"])}</td>
                        </tr>
                    }
                }).collect_view()}
            </table>
            <button id="compare" on:click=compare disabled=move || selected.get().is_empty()>"Compare selected"</button>
            <p class="message">{move || message.get()}</p>
            {move || table.get().map(|t| view! {
                <ComparisonTable table=t.clone()/>
                <p>
                    <a id="csv" href=format!("/api/comparison?runs={}&format=csv", ids_param())>"CSV"</a>" · "
                    <a id="md" href=format!("/api/comparison?runs={}&format=md", ids_param())>"Markdown"</a>
                </p>
            })}
        </section>
    }
}

/// A comparison table (`api::table::ComparisonTable` as JSON), the best value bold.
#[component]
pub fn ComparisonTable(table: Value) -> impl IntoView {
    let columns = table["columns"].as_array().cloned().unwrap_or_default();
    let rows = table["rows"].as_array().cloned().unwrap_or_default();
    view! {
        <table id="comparison">
            <caption>{table["title"].as_str().unwrap_or("").to_owned()}</caption>
            <tr><th>"metric"</th>{columns.iter().map(|c| view! { <th>{format!("{} (run {})", c["label"].as_str().unwrap_or(""), c["run_id"])}</th> }).collect_view()}</tr>
            {rows.into_iter().map(|row| {
                let best = row["best"].as_u64().map(|b| b as usize);
                let values = row["values"].as_array().cloned().unwrap_or_default();
                view! {
                    <tr>
                        <td>{row["label"].as_str().unwrap_or("").to_owned()}</td>
                        {values.into_iter().enumerate().map(|(i, v)| {
                            let text = number(&v);
                            if best == Some(i) { view! { <td class="best"><b>{text}</b></td> }.into_any() } else { view! { <td>{text}</td> }.into_any() }
                        }).collect_view()}
                    </tr>
                }
            }).collect_view()}
        </table>
    }
}

#[component]
pub fn RunPage(id: i64) -> impl IntoView {
    let run = RwSignal::new(None::<Value>);
    let share = RwSignal::new(None::<String>);
    let message = RwSignal::new(String::new());
    leptos::task::spawn_local(async move {
        match net::get(&format!("/api/runs/{id}")).await {
            Ok(a) if a.ok() => run.set(Some(a.body)),
            Ok(a) => message.set(a.error()),
            Err(e) => message.set(e),
        }
    });
    let make_share = move |_| {
        leptos::task::spawn_local(async move {
            match net::post("/api/shares", &json!({"kind": "run", "run_id": id})).await {
                Ok(a) if a.ok() => {
                    let origin = web_sys::window()
                        .and_then(|w| w.location().origin().ok())
                        .unwrap_or_default();
                    share.set(Some(format!(
                        "{origin}{}",
                        a.body["url"].as_str().unwrap_or("")
                    )));
                }
                Ok(a) => message.set(a.error()),
                Err(e) => message.set(e),
            }
        });
    };
    view! {
        <section>
            <h2>{format!("Run {id}")}</h2>
            <p class="message">{move || message.get()}</p>
            {move || run.get().map(|r| view! {
                <RunView run=r base=format!("/api/runs/{id}") query=String::new()/>
            })}
            <button id="share" on:click=make_share>"Share link"</button>
            {move || share.get().map(|url| view! { <p>"Read-only link: "<a id="share-url" href=url.clone()>{url.clone()}</a></p> })}
        </section>
    }
}

/// One run's metrics, downloads and plots; `base` is where its recording and plots
/// are (`/api/runs/ID`, or `/api/share/TOKEN` with `query` = `run_id=ID` for a share).
#[component]
pub fn RunView(run: Value, base: String, query: String) -> impl IntoView {
    let r = run;
    let unit = r["output_unit"].as_str().unwrap_or("um").to_owned();
    let m = r["metrics"].clone();
    let rows: Vec<(&str, String)> = vec![
        ("controller", r["label"].as_str().unwrap_or("").to_owned()),
        (
            "reference",
            r["reference"].as_str().unwrap_or("").to_owned(),
        ),
        (
            "status",
            r["end_reason"]
                .as_str()
                .or(r["status"].as_str())
                .unwrap_or("")
                .to_owned(),
        ),
        ("samples", r["samples"].to_string()),
        (
            "RMSE",
            format!(
                "{} {unit} ({} %)",
                number(&m["rmse_um"]),
                number(&m["rmse_pct"])
            ),
        ),
        (
            "MAXE",
            format!(
                "{} {unit} ({} %)",
                number(&m["maxe_um"]),
                number(&m["maxe_pct"])
            ),
        ),
        (
            "J_m / J_e",
            format!("{} / {} {unit}", number(&m["j_m_um"]), number(&m["j_e_um"])),
        ),
        (
            "−3 dB bandwidth",
            format!("{} Hz", number(&m["bandwidth_hz"])),
        ),
        (
            "loop lateness p99.9",
            format!("{} µs", number(&m["lateness_p999_us"])),
        ),
        ("missed deadlines", m["missed_deadlines"].to_string()),
    ];
    let q = |extra: &str| {
        let mut parts: Vec<&str> = Vec::new();
        if !query.is_empty() {
            parts.push(&query);
        }
        if !extra.is_empty() {
            parts.push(extra);
        }
        if parts.is_empty() {
            String::new()
        } else {
            format!("?{}", parts.join("&"))
        }
    };
    view! {
        <table class="metrics" id="metrics">{rows.into_iter().map(|(k, v)| view! { <tr><th>{k}</th><td>{v}</td></tr> }).collect_view()}</table>
        <p>
            <a href=format!("{base}/recording{}", q("format=csv"))>"recording (CSV)"</a>" · "
            <a href=format!("{base}/recording{}", q("format=mat"))>".mat"</a>
        </p>
        <img class="plot" alt="trace" src=format!("{base}/plot/trace.svg{}", q(""))/>
        <img class="plot" alt="error" src=format!("{base}/plot/error.svg{}", q(""))/>
        <img class="plot" alt="hysteresis" src=format!("{base}/plot/hysteresis.svg{}", q(""))/>
    }
}

/// The read-only page of a share link (`/share/TOKEN`): the shared run or the shared
/// comparison with each of its runs, readable without a login.
#[component]
pub fn ShareView(token: String) -> impl IntoView {
    let shared = RwSignal::new(None::<Value>);
    let message = RwSignal::new(String::new());
    let t = token.clone();
    leptos::task::spawn_local(async move {
        match net::get(&format!("/api/share/{t}")).await {
            Ok(a) if a.ok() => shared.set(Some(a.body)),
            Ok(a) => message.set(a.error()),
            Err(e) => message.set(e),
        }
    });
    view! {
        <section class="share">
            {move || shared.get().map(|v| {
                let kind = v["kind"].as_str().unwrap_or("run").to_owned();
                let runs = v["runs"].as_array().cloned().unwrap_or_default();
                let table = v["table"].clone();
                let token = token.clone();
                view! {
                    <h1>{format!("Shared {kind} (read-only)")}</h1>
                    {(!table.is_null()).then(|| view! { <ComparisonTable table=table.clone()/> })}
                    {runs.into_iter().map(|r| {
                        let id = r["id"].as_i64().unwrap_or(0);
                        view! {
                            <h2>{format!("Run {id}: {}", r["label"].as_str().unwrap_or(""))}</h2>
                            <RunView run=r base=format!("/api/share/{token}") query=format!("run_id={id}")/>
                        }
                    }).collect_view()}
                }
            })}
            <p class="message">{move || message.get()}</p>
        </section>
    }
}
