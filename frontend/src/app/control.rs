//! The control page: stage, controller and gains (validated by the server as they are
//! typed), reference, start / stop / e-stop, gain changes during a run, and the live
//! plots with the loop's counters.

use leptos::prelude::*;
use serde_json::{Value, json};
use std::cell::RefCell;
use std::rc::Rc;

use super::live::{LiveRecord, View, draw};
use super::net;

/// The controllers of both papers, as the example files hold them.
const PRESETS: [(&str, &str, f64); 9] = [
    (
        "Open loop",
        include_str!("../../../examples/open-loop.json"),
        5000.0,
    ),
    ("FF", include_str!("../../../examples/ff.json"), 5000.0),
    ("MPC", include_str!("../../../examples/mpc.json"), 5000.0),
    (
        "FF+MPC+I",
        include_str!("../../../examples/ff-mpc-i.json"),
        5000.0,
    ),
    (
        "FF+MPC+I constrained",
        include_str!("../../../examples/ff-mpc-i-constrained.json"),
        5000.0,
    ),
    ("PI", include_str!("../../../examples/pi.json"), 20000.0),
    (
        "PI+HC",
        include_str!("../../../examples/pi-hc.json"),
        20000.0,
    ),
    (
        "PI+HC+IS",
        include_str!("../../../examples/pi-hc-is.json"),
        20000.0,
    ),
    (
        "PI+HC+IS+SP",
        include_str!("../../../examples/pi-hc-is-sp.json"),
        20000.0,
    ),
];

/// The gain fields of the panel: (key in `controller`, label, which kinds have it).
const FIELDS: [(&str, &str, &str); 11] = [
    ("np", "Np", "mpc"),
    ("nc", "Nc", "mpc"),
    ("ki", "Ki (1/s)", "mpc pi"),
    ("q0", "Q0", "mpc"),
    ("r0", "R0", "mpc"),
    ("kp", "Kp", "pi"),
    ("u_min", "u min (V)", "mpc"),
    ("u_max", "u max (V)", "mpc"),
    ("du_min", "Δu min (V)", "mpc"),
    ("du_max", "Δu max (V)", "mpc"),
    ("gain", "gain", "open_loop"),
];

fn preset(i: usize) -> Value {
    serde_json::from_str(PRESETS[i].1).unwrap_or(Value::Null)
}

/// The value a field has in a controller document, as text.
fn field_of(doc: &Value, key: &str) -> String {
    let c = &doc["controller"];
    let v = match key {
        "ki" if c["kind"] == "mpc" => &c["integral"]["ki"],
        "u_min" | "u_max" | "du_min" | "du_max" => &c["constraints"][key],
        _ => &c[key],
    };
    match v {
        Value::Null => String::new(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A number as the user typed it: JSON numbers stay numbers, anything else text (the
/// server then names the field).
fn typed(text: &str) -> Value {
    serde_json::from_str::<Value>(text.trim())
        .ok()
        .filter(Value::is_number)
        .unwrap_or_else(|| Value::String(text.to_owned()))
}

/// The document the panel describes: the preset with the typed gains and switches.
fn document(base: &Value, gains: &[(String, String)], switches: &Switches) -> Value {
    let mut doc = base.clone();
    let c = &mut doc["controller"];
    let kind = c["kind"].as_str().unwrap_or("").to_owned();
    for (key, text) in gains {
        if text.trim().is_empty() {
            continue;
        }
        match (kind.as_str(), key.as_str()) {
            ("mpc", "ki") => {
                if switches.integral {
                    c["integral"] = json!({"ki": typed(text)});
                }
            }
            ("mpc", "u_min" | "u_max" | "du_min" | "du_max") => {
                if switches.constraints {
                    if !c["constraints"].is_object() {
                        c["constraints"] = json!({"qp_backend": "active_set"});
                    }
                    c["constraints"][key] = typed(text);
                }
            }
            ("open_loop", "gain") if text.trim() == "model_dc_gain" => {
                c["gain"] = json!("model_dc_gain")
            }
            _ => c[key] = typed(text),
        }
    }
    let obj = c.as_object_mut();
    if let Some(o) = obj {
        if kind == "mpc" && !switches.integral {
            o.remove("integral");
        }
        if kind == "mpc" && !switches.constraints {
            o.remove("constraints");
        }
        if !switches.compensator {
            o.remove("compensator");
        }
        if kind == "pi" {
            if switches.shaper {
                let shaper = if switches.shaper_freq_hz.trim().is_empty() {
                    json!({"mode": "from_model", "fractional_delay": "interpolate"})
                } else {
                    json!({"mode": "explicit", "freq_hz": typed(&switches.shaper_freq_hz),
                           "zeta": typed(&switches.shaper_zeta), "fractional_delay": "interpolate"})
                };
                o.insert("shaper".into(), shaper);
            } else {
                o.remove("shaper");
            }
            if switches.smith {
                o.insert("smith_predictor".into(), json!(true));
            } else {
                o.remove("smith_predictor");
            }
        }
    }
    doc
}

/// The on/off parts of a controller.
#[derive(Debug, Clone, Default, PartialEq)]
struct Switches {
    compensator: bool,
    integral: bool,
    constraints: bool,
    shaper: bool,
    smith: bool,
    shaper_freq_hz: String,
    shaper_zeta: String,
}

fn switches_of(doc: &Value) -> Switches {
    let c = &doc["controller"];
    Switches {
        compensator: c["compensator"].is_object(),
        integral: c["integral"].is_object(),
        constraints: c["constraints"].is_object(),
        shaper: c["shaper"].is_object(),
        smith: c["smith_predictor"] == true,
        shaper_freq_hz: c["shaper"]["freq_hz"]
            .as_f64()
            .map(|v| v.to_string())
            .unwrap_or_default(),
        shaper_zeta: c["shaper"]["zeta"]
            .as_f64()
            .map(|v| v.to_string())
            .unwrap_or_default(),
    }
}

/// The last segment of the server's field path (`config.controller.nc` → `nc`).
fn short_field(field: &str) -> String {
    field.rsplit('.').next().unwrap_or(field).to_owned()
}

#[component]
pub fn ControlPage() -> impl IntoView {
    let stages = RwSignal::new(Vec::<StageChoice>::new());
    let stage_ix = RwSignal::new(0usize);
    let preset_ix = RwSignal::new(3usize);
    let gains = RwSignal::new(Vec::<(String, String)>::new());
    let switches = RwSignal::new(Switches::default());
    let refusal = RwSignal::new(None::<(String, String)>);
    let ref_kind = RwSignal::new("sine".to_owned());
    let amp = RwSignal::new("2.5".to_owned());
    let offset = RwSignal::new("2.5".to_owned());
    let freq = RwSignal::new("5".to_owned());
    let duration = RwSignal::new("10".to_owned());
    let backend = RwSignal::new("sim".to_owned());
    let rec_ref = RwSignal::new("1:r".to_owned());
    let dropped = RwSignal::new(0u32);
    let message = RwSignal::new(String::new());
    let run_id = RwSignal::new(None::<i64>);
    let running = RwSignal::new(false);
    let view_sig = RwSignal::new(View::Follow { span_s: 2.0 });
    let version = RwSignal::new(0u64);
    let record: Rc<RefCell<LiveRecord>> = Rc::new(RefCell::new(LiveRecord::default()));
    let record_view = StoredValue::new_local(Rc::clone(&record));
    let status_line = RwSignal::new(String::new());

    let trace_ref = NodeRef::<leptos::html::Canvas>::new();
    let error_ref = NodeRef::<leptos::html::Canvas>::new();
    let command_ref = NodeRef::<leptos::html::Canvas>::new();
    let loop_ref = NodeRef::<leptos::html::Canvas>::new();

    // The stages and their models.
    leptos::task::spawn_local(load_stages(stages, message));

    // A preset fills the panel and picks a stage of its rate.
    let load_preset = move |i: usize| {
        let doc = preset(i);
        gains.set(
            FIELDS
                .iter()
                .map(|(k, _, _)| (k.to_string(), field_of(&doc, k)))
                .collect(),
        );
        switches.set(switches_of(&doc));
        if let Some(ix) = stages
            .get_untracked()
            .iter()
            .position(|s| s.3 == PRESETS[i].2)
        {
            stage_ix.set(ix);
        }
    };
    load_preset(3);
    Effect::new(move |_| {
        if !stages.get().is_empty() {
            load_preset(preset_ix.get_untracked());
        }
    });

    let current_doc = move || document(&preset(preset_ix.get()), &gains.get(), &switches.get());

    // Validation as the user types. Answers can come back out of order; only the
    // latest edit's answer counts, so a stale refusal cannot keep Start disabled.
    let validation = RwSignal::new(0u64);
    Effect::new(move |_| {
        let doc = current_doc();
        let n = validation.get_untracked() + 1;
        validation.set(n);
        leptos::task::spawn_local(async move {
            let answer = net::post(
                "/api/configs/validate",
                &json!({"name": "panel", "config": doc}),
            )
            .await;
            if validation.get_untracked() != n {
                return;
            }
            match answer {
                Ok(a) if a.ok() => refusal.set(None),
                Ok(a) => refusal.set(Some((
                    a.field().map(|f| short_field(&f)).unwrap_or_default(),
                    a.error(),
                ))),
                Err(e) => refusal.set(Some((String::new(), e))),
            }
        });
    });

    let reference_text = move || {
        let (a, o, f) = (amp.get(), offset.get(), freq.get());
        match ref_kind.get().as_str() {
            "step" => format!(
                "step:time_s=0.01,initial_um={o},final_um={}",
                typed(&a).as_f64().unwrap_or(0.0) + typed(&o).as_f64().unwrap_or(0.0)
            ),
            "triangle" => format!("triangle:amps_um={a},freq_hz={f},offset_um={o}"),
            "cs" => "cs:f_max_hz=5,scale=1".to_owned(),
            "noise" => format!("noise:band_hz={f},rms_um={a},offset_um={o},seed=1"),
            "recording" => format!("recording:{}", rec_ref.get()),
            _ => format!("sine:amp_um={a},offset_um={o},freq_hz={f},phase_rad=-1.5707963267948966"),
        }
    };

    let redraw = move || {
        let rec = record_view.get_value();
        let unit = stages
            .get_untracked()
            .get(stage_ix.get_untracked())
            .map(|s| s.4.clone())
            .unwrap_or_else(|| "um".into());
        draw(
            &rec.borrow(),
            view_sig.get_untracked(),
            &unit,
            [
                trace_ref.get_untracked(),
                error_ref.get_untracked(),
                command_ref.get_untracked(),
                loop_ref.get_untracked(),
            ],
        );
    };
    Effect::new(move |_| {
        version.get();
        view_sig.get();
        redraw();
    });

    let start = {
        let record = Rc::clone(&record);
        move |_| {
            let Some(stage) = stages
                .get_untracked()
                .get(stage_ix.get_untracked())
                .cloned()
            else {
                message.set("no stage: create one through the API".into());
                return;
            };
            let doc = current_doc();
            let label = PRESETS[preset_ix.get_untracked()].0.to_owned();
            let reference = reference_text();
            let duration_s = typed(&duration.get_untracked())
                .as_f64()
                .unwrap_or(f64::NAN);
            *record.borrow_mut() = LiveRecord::default();
            dropped.set(0);
            version.update(|v| *v += 1);
            view_sig.set(View::Follow { span_s: 2.0 });
            let record = Rc::clone(&record);
            leptos::task::spawn_local(async move {
                let c =
                    match net::post("/api/configs", &json!({"name": label, "config": doc})).await {
                        Ok(a) if a.ok() => a,
                        Ok(a) => {
                            refusal.set(Some((
                                a.field().map(|f| short_field(&f)).unwrap_or_default(),
                                a.error(),
                            )));
                            return;
                        }
                        Err(e) => return message.set(e),
                    };
                let body = json!({"stage_id": stage.0, "model_id": stage.2, "config_id": c.body["id"],
                                  "reference": reference, "duration_s": duration_s, "label": label,
                                  "backend": backend.get_untracked()});
                match net::post("/api/runs", &body).await {
                    Ok(a) if a.ok() => {
                        let id = a.body["id"].as_i64().unwrap_or(0);
                        run_id.set(Some(id));
                        running.set(true);
                        message.set(started_message(id, &a.body));
                        let rec = Rc::clone(&record);
                        let opened = net::open_live(id, move |frame| {
                            let mut r = rec.borrow_mut();
                            r.push(frame);
                            if r.dropped_frames != dropped.get_untracked() {
                                dropped.set(r.dropped_frames);
                            }
                            if let Some(s) = &r.status {
                                status_line.set(format!(
                                    "ticks {} · lateness p99 {:.1} µs, p99.9 {:.1} µs, max {:.0} µs · missed deadlines {} · clamped {} · slew-limited {} · dropped frames {}",
                                    s.ticks, s.lateness_p99_us, s.lateness_p999_us, s.lateness_max_us,
                                    s.missed_deadlines, s.clamped, s.slew_limited, r.dropped_frames));
                            }
                            if let Some(end) = &r.end {
                                running.set(false);
                                message.set(format!("run {id}: {end}"));
                            }
                            drop(r);
                            version.update(|v| *v += 1);
                        });
                        if let Err(e) = opened {
                            message.set(format!("live stream: {e}"));
                        }
                    }
                    Ok(a) => message.set(a.error()),
                    Err(e) => message.set(e),
                }
            });
        }
    };
    let command = move |what: &'static str| {
        if let Some(id) = run_id.get_untracked() {
            leptos::task::spawn_local(async move {
                match net::post(&format!("/api/runs/{id}/{what}"), &json!({})).await {
                    Ok(a) if a.ok() => {
                        running.set(false);
                        message.set(format!(
                            "run {id}: {}",
                            a.body["end_reason"].as_str().unwrap_or(what)
                        ));
                    }
                    Ok(a) => message.set(a.error()),
                    Err(e) => message.set(e),
                }
            });
        }
    };
    let apply = move |_| {
        if let Some(id) = run_id.get_untracked() {
            let doc = current_doc();
            leptos::task::spawn_local(async move {
                match net::post(&format!("/api/runs/{id}/config"), &json!({"config": doc})).await {
                    Ok(a) if a.ok() => {
                        message.set(format!("run {id}: new gains applied (bumpless)"))
                    }
                    Ok(a) => refusal.set(Some((
                        a.field().map(|f| short_field(&f)).unwrap_or_default(),
                        a.error(),
                    ))),
                    Err(e) => message.set(e),
                }
            });
        }
    };
    let on_wheel = move |ev: leptos::ev::WheelEvent| {
        ev.prevent_default();
        let latest = record_view.get_value().borrow().latest_s().unwrap_or(0.0);
        let factor = if ev.delta_y() > 0.0 { 1.25 } else { 0.8 };
        let w = error_ref
            .get_untracked()
            .map(|c| c.client_width())
            .unwrap_or(1)
            .max(1) as f64;
        view_sig.update(|v| *v = v.zoom(latest, factor, ev.offset_x() as f64 / w));
    };
    let drag_from = RwSignal::new(None::<f64>);
    let on_move = move |ev: leptos::ev::MouseEvent| {
        if let Some(x0) = drag_from.get_untracked() {
            let w = error_ref
                .get_untracked()
                .map(|c| c.client_width())
                .unwrap_or(1)
                .max(1) as f64;
            let latest = record_view.get_value().borrow().latest_s().unwrap_or(0.0);
            let dx = ev.offset_x() as f64 - x0;
            view_sig.update(|v| *v = v.pan(latest, -dx / w));
            drag_from.set(Some(ev.offset_x() as f64));
        }
    };

    let gain_field = move |key: &'static str, label: &'static str| {
        let value = move || {
            gains
                .get()
                .iter()
                .find(|(k, _)| k == key)
                .map(|(_, v)| v.clone())
                .unwrap_or_default()
        };
        let set = move |ev| {
            let text = event_target_value(&ev);
            gains.update(|g| {
                if let Some(x) = g.iter_mut().find(|(k, _)| k == key) {
                    x.1 = text;
                }
            });
        };
        let err = move || refusal.get().filter(|(f, _)| f == key).map(|(_, e)| e);
        view! {
            <label class="field">
                <span>{label}</span>
                <input name=key prop:value=value on:input=set class:refused=move || err().is_some()/>
                <span class="refusal" data-field=key>{err}</span>
            </label>
        }
    };
    let kind = move || {
        preset(preset_ix.get())["controller"]["kind"]
            .as_str()
            .unwrap_or("")
            .to_owned()
    };
    let switch = move |label: &'static str,
                       get: fn(&Switches) -> bool,
                       set: fn(&mut Switches, bool)| {
        view! {
            <label class="switch">
                <input type="checkbox" prop:checked=move || get(&switches.get())
                    on:change=move |ev| { let on = event_target_checked(&ev); switches.update(|s| set(s, on)); }/>
                {label}
            </label>
        }
    };

    view! {
        <section class="panel">
            <h2>"Stage"</h2>
            <select name="stage" on:change=move |ev| stage_ix.set(event_target_value(&ev).parse().unwrap_or(0))>
                {move || stages.get().into_iter().enumerate().map(|(i, s)| view! {
                    <option value=i.to_string() selected=move || stage_ix.get() == i>{format!("{} ({} Hz)", s.1, s.3)}</option>
                }).collect_view()}
            </select>
            <label class="field"><span>"backend"</span>
                <input name="backend" prop:value=move || backend.get() on:input=move |ev| backend.set(event_target_value(&ev))/></label>
            <p class="hint">"sim: the built-in simulator; udp://HOST:PORT: a device on the DAQ protocol"</p>
            <h2>"Controller"</h2>
            <select name="controller" on:change=move |ev| {
                let i: usize = event_target_value(&ev).parse().unwrap_or(0);
                preset_ix.set(i);
                load_preset(i);
            }>
                {PRESETS.iter().enumerate().map(|(i, p)| view! {
                    <option value=i.to_string() selected=move || preset_ix.get() == i>{p.0}</option>
                }).collect_view()}
            </select>
            <div class="switches">
                {switch("hysteresis compensator", |s| s.compensator, |s, on| s.compensator = on)}
                <Show when=move || kind() == "mpc">
                    {switch("integral (eqs 28-29)", |s| s.integral, |s, on| s.integral = on)}
                    {switch("u and Δu bounds (eq 25)", |s| s.constraints, |s, on| s.constraints = on)}
                </Show>
                <Show when=move || kind() == "pi">
                    {switch("ZV input shaper", |s| s.shaper, |s, on| s.shaper = on)}
                    {switch("Smith predictor", |s| s.smith, |s, on| s.smith = on)}
                    <label class="field"><span>"shaper mode (Hz; empty: from the model)"</span>
                        <input name="shaper_freq_hz" prop:value=move || switches.get().shaper_freq_hz
                            on:input=move |ev| { let v = event_target_value(&ev); switches.update(|s| s.shaper_freq_hz = v); }/></label>
                    <label class="field"><span>"shaper ζ"</span>
                        <input name="shaper_zeta" prop:value=move || switches.get().shaper_zeta
                            on:input=move |ev| { let v = event_target_value(&ev); switches.update(|s| s.shaper_zeta = v); }/></label>
                </Show>
            </div>
            <h2>"Gains"</h2>
            <div class="gains">
                {move || {
                    let k = kind();
                    FIELDS.iter().filter(|(_, _, kinds)| kinds.split(' ').any(|x| x == k))
                        .map(|(key, label, _)| gain_field(key, label)).collect_view()
                }}
            </div>
            <p class="refusal-any">{move || refusal.get().filter(|(f, _)| f.is_empty() || !FIELDS.iter().any(|(k, _, _)| k == f)).map(|(_, e)| e)}</p>
            <h2>"Reference"</h2>
            <div class="reference">
                <select name="reference" on:change=move |ev| ref_kind.set(event_target_value(&ev))>
                    <option value="sine">"sine"</option>
                    <option value="triangle">"triangle"</option>
                    <option value="step">"step"</option>
                    <option value="cs">"complex signal (000 eq 32)"</option>
                    <option value="noise">"band-limited noise"</option>
                    <option value="recording">"a stored recording"</option>
                </select>
                <Show when=move || ref_kind.get() == "recording">
                    <label class="field"><span>"recording ID:column"</span>
                        <input name="recording_ref" prop:value=move || rec_ref.get() on:input=move |ev| rec_ref.set(event_target_value(&ev))/></label>
                </Show>
                <label class="field"><span>"amplitude"</span><input name="amp" prop:value=move || amp.get() on:input=move |ev| amp.set(event_target_value(&ev))/></label>
                <label class="field"><span>"offset"</span><input name="offset" prop:value=move || offset.get() on:input=move |ev| offset.set(event_target_value(&ev))/></label>
                <label class="field"><span>"frequency (Hz)"</span><input name="freq" prop:value=move || freq.get() on:input=move |ev| freq.set(event_target_value(&ev))/></label>
                <label class="field"><span>"duration (s)"</span><input name="duration" prop:value=move || duration.get() on:input=move |ev| duration.set(event_target_value(&ev))/></label>
                <code>{reference_text}</code>
            </div>
            <div class="buttons">
                <button id="start" on:click=start disabled=move || running.get() || refusal.get().is_some()>"Start"</button>
                <button id="apply" on:click=apply disabled=move || !running.get() || refusal.get().is_some()>"Apply gains"</button>
                <button id="stop" on:click=move |_| command("stop") disabled=move || !running.get()>"Stop"</button>
                <button id="estop" class="estop" on:click=move |_| command("estop")>"E-STOP"</button>
            </div>
            <p id="message">{move || message.get()}</p>
            <super::machine::MachinePanel/>
        </section>
        <section class="live">
            <p id="status">{move || status_line.get()}</p>
            <Show when=move || { dropped.get() > 0 }>
                <p id="dropped" class="dropped">{move || format!("{} live frames dropped on the way: the plots have gaps (the run and its recording do not)", dropped.get())}</p>
            </Show>
            <div class="buttons">
                <button id="pause" on:click=move |_| {
                    let latest = record_view.get_value().borrow().latest_s().unwrap_or(0.0);
                    view_sig.update(|v| *v = match *v {
                        View::Follow { .. } => { let (a, b) = v.window(latest); View::Fixed { t0_s: a, t1_s: b } }
                        View::Fixed { .. } => View::Follow { span_s: 2.0 },
                    });
                }>{move || if matches!(view_sig.get(), View::Follow { .. }) { "Pause" } else { "Follow" }}</button>
                <span class="hint">"wheel: zoom · drag: pan"</span>
            </div>
            <canvas id="trace" node_ref=trace_ref width="900" height="260"></canvas>
            <canvas id="error" node_ref=error_ref width="900" height="220"
                on:wheel=on_wheel on:mousedown=move |ev| drag_from.set(Some(ev.offset_x() as f64))
                on:mousemove=on_move on:mouseup=move |_| drag_from.set(None) on:mouseleave=move |_| drag_from.set(None)></canvas>
            <canvas id="command" node_ref=command_ref width="900" height="200"></canvas>
            <canvas id="loop" node_ref=loop_ref width="420" height="320"></canvas>
        </section>
    }
}

/// A stage of the Control page: stage id, label (with its model and hard limits),
/// model id, sample rate (Hz) and output unit.
type StageChoice = (i64, String, i64, f64, String);

/// Fills `stages` with every stage and model pair of the lab, each labelled with the
/// stage's hard limits (set on the lab machine) or that it has none.
async fn load_stages(stages: RwSignal<Vec<StageChoice>>, message: RwSignal<String>) {
    let (Ok(s), Ok(m)) = (
        net::get("/api/stages?limit=500").await,
        net::get("/api/models?limit=500").await,
    ) else {
        message.set("the server does not answer".into());
        return;
    };
    let mut list = Vec::new();
    for st in s.body["items"].as_array().cloned().unwrap_or_default() {
        // The stage's hard limits, set on the lab machine (absent: none).
        let l = &st["limits"];
        let limits = match (l["u_min_v"].as_f64(), l["u_max_v"].as_f64()) {
            (Some(lo), Some(hi)) => format!(
                " · hard limits {lo}..{hi} V, {} V/s",
                l["slew_v_per_s"].as_f64().unwrap_or(f64::NAN)
            ),
            _ => " · no hard limits (sim only)".to_owned(),
        };
        for md in m.body["items"].as_array().cloned().unwrap_or_default() {
            if md["stage_id"] == st["id"] {
                list.push((
                    st["id"].as_i64().unwrap_or(0),
                    format!(
                        "{} — model {}{limits}",
                        st["name"].as_str().unwrap_or(""),
                        md["name"].as_str().unwrap_or("")
                    ),
                    md["id"].as_i64().unwrap_or(0),
                    md["sample_rate_hz"].as_f64().unwrap_or(0.0),
                    md["model"]["output"]["unit"]
                        .as_str()
                        .unwrap_or("um")
                        .to_owned(),
                ));
            }
        }
    }
    stages.set(list);
}

/// The message after a run started: its id, and any warning of the server.
fn started_message(id: i64, body: &Value) -> String {
    let warnings: Vec<&str> = body["warnings"]
        .as_array()
        .map(|w| w.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    if warnings.is_empty() {
        format!("run {id} started")
    } else {
        format!("run {id} started. Warning: {}", warnings.join(" "))
    }
}
