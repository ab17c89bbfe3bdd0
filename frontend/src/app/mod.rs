//! The dashboard app (browser only): a hash-routed single page with the control page
//! (`#/`, with the machine check), the runs list and comparison (`#/runs`), a run's page (`#/run/ID`), the
//! models page (`#/models`: upload, identify, Bode measured versus model), the
//! diagnose page (`#/diagnose`, one diagnosis at `#/diagnosis/ID`) and the tune page
//! (`#/tune`).

mod control;
mod diagnose;
mod live;
mod machine;
mod models;
mod net;
mod runs;
mod tune;
mod widgets;

use leptos::prelude::*;
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;

/// Where the app is.
#[derive(Debug, Clone, PartialEq)]
pub enum Route {
    /// The control page.
    Control,
    /// The runs list, with the comparison of the selected ones.
    Runs,
    /// One run.
    Run(i64),
    /// Recordings and identification.
    Models,
    /// The mismatch finder, with a diagnosis opened.
    Diagnose(Option<i64>),
    /// Gain tuning on a model.
    Tune,
}

impl Route {
    fn from_hash(hash: &str) -> Route {
        let h = hash.trim_start_matches('#');
        if let Some(id) = h.strip_prefix("/run/").and_then(|s| s.parse().ok()) {
            return Route::Run(id);
        }
        if h.starts_with("/runs") {
            return Route::Runs;
        }
        if h.starts_with("/models") {
            return Route::Models;
        }
        if let Some(id) = h.strip_prefix("/diagnosis/").and_then(|s| s.parse().ok()) {
            return Route::Diagnose(Some(id));
        }
        if h.starts_with("/diagnose") {
            return Route::Diagnose(None);
        }
        if h.starts_with("/tune") {
            return Route::Tune;
        }
        Route::Control
    }
}

fn current_route() -> Route {
    let hash = web_sys::window()
        .and_then(|w| w.location().hash().ok())
        .unwrap_or_default();
    Route::from_hash(&hash)
}

/// The share token of a `/share/TOKEN` page, if this is one.
fn share_token() -> Option<String> {
    let path = web_sys::window()?.location().pathname().ok()?;
    path.strip_prefix("/share/")
        .map(|t| t.trim_end_matches('/').to_owned())
        .filter(|t| !t.is_empty())
}

#[component]
fn App() -> impl IntoView {
    if let Some(token) = share_token() {
        // Read-only: no navigation, no controls.
        return view! {
            <header><h1>"piezolab"</h1></header>
            <main><runs::ShareView token=token/></main>
        }
        .into_any();
    }
    let route = RwSignal::new(current_route());
    let on_hash = Closure::<dyn FnMut()>::new(move || route.set(current_route()));
    if let Some(w) = web_sys::window() {
        w.set_onhashchange(Some(on_hash.as_ref().unchecked_ref()));
    }
    on_hash.forget();
    view! {
        <header>
            <h1>"piezolab"</h1>
            <nav>
                <a href="#/" class:active=move || route.get() == Route::Control>"Control"</a>
                <a href="#/runs" class:active=move || route.get() == Route::Runs>"Runs"</a>
                <a href="#/models" class:active=move || route.get() == Route::Models>"Models"</a>
                <a href="#/diagnose" class:active=move || matches!(route.get(), Route::Diagnose(_))>"Diagnose"</a>
                <a href="#/tune" class:active=move || route.get() == Route::Tune>"Tune"</a>
            </nav>
            <label class="token">"API token (off loopback) "
                <input name="token" type="password" prop:value=net::token().unwrap_or_default()
                    on:change=move |ev| net::set_token(&event_target_value(&ev))/></label>
        </header>
        <main>
            {move || match route.get() {
                Route::Control => view! { <control::ControlPage/> }.into_any(),
                Route::Runs => view! { <runs::RunsPage/> }.into_any(),
                Route::Run(id) => view! { <runs::RunPage id=id/> }.into_any(),
                Route::Models => view! { <models::ModelsPage/> }.into_any(),
                Route::Diagnose(open) => view! { <diagnose::DiagnosePage open=open/> }.into_any(),
                Route::Tune => view! { <tune::TunePage/> }.into_any(),
            }}
        </main>
    }
    .into_any()
}

/// Frame time of the live plots on a long record, for the browser benchmark: draws a
/// synthetic run of `samples` samples at 20 kHz (as plain samples, not buckets) on the
/// canvas `canvas_id`, `frames` times, zooming and panning between frames like a user
/// does; returns the mean milliseconds per frame.
#[wasm_bindgen]
pub fn bench_pan_zoom(canvas_id: &str, samples: u32, frames: u32) -> Result<f64, JsValue> {
    use crate::plot::{Band, ERROR_COLOR, TimeAxes, draw_time};
    use plotters::prelude::IntoDrawingArea;
    let document = web_sys::window()
        .and_then(|w| w.document())
        .ok_or("no document")?;
    let canvas: web_sys::HtmlCanvasElement = document
        .get_element_by_id(canvas_id)
        .ok_or("no such canvas")?
        .dyn_into()?;
    let n = samples as usize;
    let t: Vec<f64> = (0..n).map(|i| i as f64 / 20_000.0).collect();
    let e: Vec<f64> = t
        .iter()
        .map(|t| 0.05 * (6.0 * t).sin() + 0.01 * (900.0 * t).sin())
        .collect();
    let perf = web_sys::window()
        .and_then(|w| w.performance())
        .ok_or("no performance clock")?;
    let total_s = n as f64 / 20_000.0;
    let t0 = perf.now();
    for f in 0..frames.max(1) {
        // Zoom in from the whole record to 1/20 of it, panning across it.
        let x = f as f64 / frames.max(1) as f64;
        let span = total_s * (1.0 - 0.95 * x);
        let start = (total_s - span) * x;
        let backend = plotters_canvas::CanvasBackend::with_canvas_object(canvas.clone())
            .ok_or("no 2-D context")?;
        let area = backend.into_drawing_area();
        draw_time(
            &area,
            &TimeAxes {
                title: "pan/zoom benchmark".into(),
                y_label: "e (um)".into(),
                t_range_s: Some((start, start + span)),
            },
            &[Band {
                label: "e",
                color: ERROR_COLOR,
                t: &t,
                lo: &e,
                hi: &e,
            }],
        )
        .map_err(|err| JsValue::from_str(&format!("{err:?}")))?;
    }
    Ok((perf.now() - t0) / frames.max(1) as f64)
}

/// Mounts the app on the page's body (called by the bundle's JavaScript glue).
#[wasm_bindgen(start)]
pub fn start() {
    leptos::mount::mount_to_body(App);
}
