//! One way to set up a run, for `piezolab run` and `piezolab serve` alike: the backend
//! a text names (with the extra physics of a simulated stage), the safety limits, the
//! engine's configuration and the loop's overrun rule. Both callers go through here,
//! so the command line and the lab server cannot drift apart on what a run may do.
//!
//! **Limits.** The output is clamped to the intersection of the stage's hard limits
//! ([`StageLimits`], set on the lab machine only), the model's `input` range and the
//! controller's own command bounds (a constrained MPC without compensator). The slew
//! limit is the smallest of the stage's, an explicit one and the default (the model's
//! input range per millisecond). Nothing a request stores or sends can widen them:
//! every value only narrows.

use std::net::{SocketAddr, ToSocketAddrs};

use control::controller_config::ConfiguredController;
use control::model::extra::{extra_physics_from_json, parse_extra_physics};
use control::model::{ExtensionSpec, Model};
use realtime::comedi::{ComediChannel, ComediConfig};
use realtime::select::BackendSpec;
use realtime::udp::{DEFAULT_WATCHDOG_PERIODS, UdpOptions};
use realtime::{EngineConfig, SafetyLimits, StageLimits};
use thiserror::Error;

use crate::recording::{Mapping, read_recording};

/// The largest model sample rate a run accepts, Hz (the loop's fastest rate is
/// 20 kHz; above this a run's buffers grow without a use).
pub const MAX_RATE_HZ: f64 = 200_000.0;

/// The most samples one run may have: an hour at 20 kHz.
pub const MAX_RUN_SAMPLES: usize = 72_000_000;

/// Why a run cannot be set up: the field (the API's name for it) and what it allows.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("field `{field}`: {message} (allowed: {allowed})")]
pub struct SetupError {
    /// The request field, e.g. `backend`.
    pub field: &'static str,
    /// What is wrong.
    pub message: String,
    /// What is allowed.
    pub allowed: String,
}

fn refuse(field: &'static str, message: String, allowed: impl Into<String>) -> SetupError {
    SetupError {
        field,
        message,
        allowed: allowed.into(),
    }
}

/// The kinds of backend; a caller says which it offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendKind {
    /// `sim`: the model (plus extra physics) simulated in-process.
    Sim,
    /// `udp://HOST:PORT`: a device speaking docs/daq-udp.md.
    Udp,
    /// `replay:FILE.csv`: a recording's readings.
    Replay,
    /// `comedi:DEVICE[,...]`: a DAQ card through libcomedi.
    Comedi,
}

impl BackendKind {
    /// The backend kind a text names, if any.
    pub fn of(text: &str) -> Option<Self> {
        let t = text.trim();
        if t == "sim" {
            Some(Self::Sim)
        } else if t.starts_with("udp://") {
            Some(Self::Udp)
        } else if t.starts_with("replay:") {
            Some(Self::Replay)
        } else if t.starts_with("comedi:") {
            Some(Self::Comedi)
        } else {
            None
        }
    }

    /// Whether the kind drives real hardware (and so needs the stage's hard limits).
    pub fn is_device(self) -> bool {
        matches!(self, Self::Udp | Self::Comedi)
    }

    fn form(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Udp => "udp://HOST:PORT",
            Self::Replay => "replay:FILE.csv",
            Self::Comedi => "comedi:DEVICE[,ai=S/C/R][,ao=S/C/R][,y_per_v=X][,y_offset=X]",
        }
    }
}

/// What a run is asked to be, before anything is opened.
#[derive(Debug, Clone)]
pub struct RunPlan<'a> {
    /// The backend's text, e.g. `sim` or `udp://127.0.0.1:9000`.
    pub backend: &'a str,
    /// The kinds this caller offers (the server: sim and udp).
    pub offered: &'a [BackendKind],
    /// The model the controller was built for.
    pub model: &'a Model,
    /// The controller.
    pub controller: &'a ConfiguredController,
    /// Physics the simulated stage has beyond the model (sim only).
    pub extra_physics: Option<Vec<ExtensionSpec>>,
    /// The model the simulated stage plays, when it is not the controller's (sim only;
    /// e.g. the nominal stage, for a controller built on an augmented model).
    pub stage_model: Option<&'a Model>,
    /// The stage's hard limits, if it has any.
    pub stage: Option<StageLimits>,
    /// Whether a device backend is refused on a stage without hard limits.
    pub device_needs_limits: bool,
    /// A slew limit asked for, V/s (it can only narrow the stage's).
    pub slew_v_per_s: Option<f64>,
    /// A safe output asked for, V (the stage's, when it has one, wins).
    pub safe_output_v: Option<f64>,
    /// How long a tick waits for a device's reply, µs (default: a third of the period).
    pub reply_wait_us: Option<u64>,
    /// Consecutive ticks without a reading that abort the run.
    pub watchdog_ticks: u32,
    /// Sample periods without a command after which a UDP device drives its output to
    /// the safe value by itself (docs/daq-udp.md); default 20.
    pub device_watchdog_periods: Option<u32>,
}

/// A run set up: the backend to open and how the engine runs.
#[derive(Debug, Clone)]
pub struct RunSetup {
    /// The backend, not yet opened.
    pub spec: BackendSpec,
    /// Sample time, limits, watchdog, sensor range.
    pub engine: EngineConfig,
    /// Consecutive missed deadlines that abort the run: none for a simulated stage,
    /// which late samples cannot harm.
    pub max_overruns: Option<u32>,
}

/// What of `model` the controller's internal model holds, for the run's report;
/// `None` for a controller without one.
pub fn internal_model(
    model: &Model,
    controller: &ConfiguredController,
) -> Option<api::run::InternalModel> {
    if !controller.has_internal_model() {
        return None;
    }
    let x = model.extensions();
    // The MPC predicts without the found modes, and without the creep it inverts; the
    // Smith predictor runs the whole chain.
    let mpc = controller.kind() == "mpc";
    let inverted = match controller {
        ConfiguredController::Mpc(m) => m.creep().map_or(0, |c| c.lags()),
        _ => 0,
    };
    let chain = match (mpc, inverted > 0) {
        (true, true) => control::stage::linear_chain_ss_without_modes_or_creep(model),
        (true, false) => control::stage::linear_chain_ss_without_modes(model),
        _ => control::stage::linear_chain_ss(model),
    };
    Some(api::run::InternalModel {
        order: chain.ok()?.order(),
        dynamics_order: model.dynamics().order(),
        delay_samples: x.input_delay,
        structural_modes: if mpc { 0 } else { x.structural_modes.len() },
        extra_modes: if mpc { 0 } else { x.resonances.len() },
        creep_lags: if inverted > 0 {
            0
        } else {
            x.creep.len() + x.log_creep.as_ref().map_or(0, |l| l.gains.len())
        },
        gain: x.gain,
        creep_inverted: inverted,
    })
}

/// What of `model`'s front the controller compensates besides the P-I, for the run's
/// report; `None` for a controller that compensates none of it.
pub fn front_compensation(
    model: &Model,
    controller: &ConfiguredController,
) -> Option<api::run::FrontCompensation> {
    let ff = match controller.compensator() {
        Some(control::controller::HysteresisCompensator::InverseMultiplicative(ff)) => Some(ff),
        _ => None,
    };
    let amplifier = controller
        .amplifier()
        .or(ff.map(|f| &f.front().amplifier))
        .copied()
        .unwrap_or_default();
    let x = model.extensions();
    let front = ff.map(|f| *f.front()).unwrap_or_default();
    let c = api::run::FrontCompensation {
        rate: front.widen_per_step.is_some(),
        asymmetry: front.shapes.asymmetry.is_some(),
        output_asymmetry: front.shapes.output_asymmetry.is_some(),
        command_gain: ff.map_or(1.0, |f| f.largest_command_gain()),
        rails: amplifier.saturation.map(|(lo, hi)| [lo, hi]),
        slew_per_s: amplifier.slew_step.and(x.slew_v_per_s),
        anti_windup: !controller.amplifier().is_none_or(|a| a.is_ideal()),
    };
    let none = !(c.rate || c.asymmetry || c.output_asymmetry)
        && c.rails.is_none()
        && c.slew_per_s.is_none();
    (!none).then_some(c)
}

/// The model's sample rate, checked against [`MAX_RATE_HZ`], and the number of
/// samples of a run of `duration_s`, checked against [`MAX_RUN_SAMPLES`].
pub fn samples_of(model: &Model, duration_s: f64) -> Result<usize, SetupError> {
    let fs_hz = model.sample_rate_hz();
    if fs_hz > MAX_RATE_HZ {
        return Err(refuse(
            "model.sample_rate_hz",
            format!("{fs_hz} Hz is more than a run can take"),
            format!("a model sampled at 200000 Hz or less ({MAX_RATE_HZ} Hz)"),
        ));
    }
    let n = ((duration_s * fs_hz).round() as usize).max(1);
    if !duration_s.is_finite() || n > MAX_RUN_SAMPLES {
        return Err(refuse(
            "duration_s",
            format!("{duration_s} s at {fs_hz} Hz is {n} samples"),
            format!("at most {MAX_RUN_SAMPLES} samples (an hour at 20 kHz)"),
        ));
    }
    Ok(n)
}

/// Parses extra physics given as text: a JSON array of extension objects, or the
/// inline form `kind:key=value,...;kind:...`.
pub fn extra_physics(text: &str) -> Result<Vec<ExtensionSpec>, SetupError> {
    let parsed = if text.trim_start().starts_with('[') {
        extra_physics_from_json(text).map_err(|e| e.to_string())
    } else {
        parse_extra_physics(text).map_err(|e| e.to_string())
    };
    parsed.map_err(|e| {
        refuse(
            "extra_physics",
            e,
            "a JSON array of extensions, or kind:key=value,...;... (docs/model-format.md)",
        )
    })
}

/// Sets up the run `plan` describes; nothing is opened yet (a UDP name is resolved:
/// call this off the async workers).
pub fn plan(p: RunPlan<'_>) -> Result<RunSetup, SetupError> {
    let offered = p
        .offered
        .iter()
        .map(|k| k.form())
        .collect::<Vec<_>>()
        .join(", or ");
    let kind = BackendKind::of(p.backend)
        .filter(|k| p.offered.contains(k))
        .ok_or_else(|| {
            refuse(
                "backend",
                format!("`{}` is not allowed", p.backend.trim()),
                offered.clone(),
            )
        })?;
    if p.stage_model.is_some() && kind != BackendKind::Sim {
        return Err(refuse(
            "stage_model",
            "a stage model applies to the `sim` backend only".to_owned(),
            "absent, or backend `sim`",
        ));
    }
    if let Some(m) = p.stage_model
        && (m.sample_rate_hz() - p.model.sample_rate_hz()).abs() > 1e-9 * m.sample_rate_hz()
    {
        return Err(refuse(
            "stage_model",
            format!(
                "the stage model runs at {} Hz and the controller's at {} Hz",
                m.sample_rate_hz(),
                p.model.sample_rate_hz()
            ),
            "a stage model at the controller model's sample rate",
        ));
    }
    if p.extra_physics.is_some() && kind != BackendKind::Sim {
        return Err(refuse(
            "extra_physics",
            "extra physics applies to the `sim` backend only".to_owned(),
            "absent, or backend `sim`",
        ));
    }
    if kind.is_device() && p.device_needs_limits && p.stage.is_none() {
        return Err(refuse(
            "stage_id",
            "the stage has no hard limits, and this run would drive a device".to_owned(),
            "a stage whose limits were set on the lab machine: \
             piezolab stage limits --stage ID --u-min V --u-max V --slew-v-per-s X",
        ));
    }
    let ts_s = 1.0 / p.model.sample_rate_hz();
    let limits = limits(&p)?;
    let mut engine = EngineConfig::new(ts_s, limits);
    engine.watchdog_ticks = p.watchdog_ticks;
    engine.y_range = p.stage.and_then(|s| s.y_range);
    let spec = backend_spec(kind, &p, ts_s, limits.safe_output_v())?;
    Ok(RunSetup {
        spec,
        engine,
        max_overruns: (kind != BackendKind::Sim).then_some(10),
    })
}

/// The intersection of the stage's limits, the model's range and the controller's
/// command bounds; the smallest slew; the safe output.
pub fn limits(p: &RunPlan<'_>) -> Result<SafetyLimits, SetupError> {
    let (m_lo, m_hi) = p.model.input_range();
    let (mut lo, mut hi) = (m_lo, m_hi);
    let mut slew = p.slew_v_per_s.unwrap_or((m_hi - m_lo) * 1000.0);
    if let Some(s) = &p.stage {
        lo = lo.max(s.u_min_v);
        hi = hi.min(s.u_max_v);
        slew = slew.min(s.slew_v_per_s);
    }
    if let Some((c_lo, c_hi)) = p.controller.command_bounds() {
        lo = lo.max(c_lo);
        hi = hi.min(c_hi);
    }
    if lo >= hi || lo.is_nan() || hi.is_nan() {
        return Err(refuse(
            "model.input",
            format!(
                "the model's input range [{m_lo}, {m_hi}] V leaves no output inside the stage's and the controller's limits"
            ),
            "a model whose input range overlaps the stage's hard limits",
        ));
    }
    if !(slew.is_finite() && slew > 0.0) {
        return Err(refuse(
            "slew_v_per_s",
            format!("{slew} V/s is not allowed"),
            "finite and > 0",
        ));
    }
    let safe = match p.stage.and_then(|s| s.safe_output_v).or(p.safe_output_v) {
        Some(v) if (lo..=hi).contains(&v) => v,
        Some(v) => {
            return Err(refuse(
                "safe_output_v",
                format!("{v} V lies outside the run's output range [{lo}, {hi}] V"),
                format!("inside [{lo}, {hi}] V"),
            ));
        }
        None => 0.0_f64.clamp(lo, hi),
    };
    SafetyLimits::new(lo, hi, slew, safe).map_err(|e| {
        refuse(
            "safety_limits",
            e.to_string(),
            "a finite range, slew and safe output",
        )
    })
}

fn backend_spec(
    kind: BackendKind,
    p: &RunPlan<'_>,
    ts_s: f64,
    safe_v: f64,
) -> Result<BackendSpec, SetupError> {
    let text = p.backend.trim();
    Ok(match kind {
        BackendKind::Sim => {
            let plays = p.stage_model.unwrap_or(p.model);
            let stage = match &p.extra_physics {
                Some(spec) => plays.with_extra(spec).map_err(|e| {
                    refuse(
                        "extra_physics",
                        e.to_string(),
                        "extensions the model can take",
                    )
                })?,
                None => plays.clone(),
            };
            BackendSpec::Sim { stage }
        }
        BackendKind::Udp => BackendSpec::Udp {
            addr: resolve(&text["udp://".len()..])?,
            options: UdpOptions {
                reply_wait_us: p
                    .reply_wait_us
                    .unwrap_or(((ts_s * 1e6) / 3.0).round().max(1.0) as u64),
                start_timeout_ms: 2000,
                watchdog_periods: p
                    .device_watchdog_periods
                    .unwrap_or(DEFAULT_WATCHDOG_PERIODS),
                safe_output_v: safe_v,
            },
        },
        BackendKind::Replay => {
            let path = &text["replay:".len()..];
            let rec = read_recording(path, &Mapping::time_column("t", "u", "y")).map_err(|e| {
                refuse(
                    "backend",
                    format!("reading {path}: {e}"),
                    "a CSV with columns t,u,y",
                )
            })?;
            let y = rec
                .values("y")
                .ok_or_else(|| {
                    refuse(
                        "backend",
                        format!("{path} has no column y"),
                        "a CSV with columns t,u,y",
                    )
                })?
                .to_vec();
            BackendSpec::Replay {
                y,
                u_v: rec.values("u").map(<[f64]>::to_vec),
            }
        }
        BackendKind::Comedi => comedi_spec(&text["comedi:".len()..])?,
    })
}

/// The first address `HOST:PORT` resolves to (a DNS look-up: may block).
fn resolve(host: &str) -> Result<SocketAddr, SetupError> {
    host.to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next())
        .ok_or_else(|| {
            refuse(
                "backend",
                format!("`{host}` is not an address"),
                "udp://HOST:PORT, with a host that resolves",
            )
        })
}

/// `DEVICE[,ai=S/C/R][,ao=S/C/R][,y_per_v=X][,y_offset=X]`; defaults: input 0/0/0,
/// output 1/0/0, 1 output unit per sensor volt, no offset.
fn comedi_spec(text: &str) -> Result<BackendSpec, SetupError> {
    let form = BackendKind::Comedi.form();
    let bad = |m: String| refuse("backend", m, form);
    let mut parts = text.split(',');
    let device = parts.next().unwrap_or_default().trim().to_owned();
    if device.is_empty() {
        return Err(bad("no device".to_owned()));
    }
    let channel = |v: &str, key: &str| -> Result<ComediChannel, SetupError> {
        let n: Vec<u32> = v
            .split('/')
            .map(|x| x.trim().parse::<u32>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad(format!("key `{key}`: `{v}` is not SUBDEVICE/CHANNEL/RANGE")))?;
        match n[..] {
            [subdevice, channel, range] => Ok(ComediChannel {
                subdevice,
                channel,
                range,
            }),
            _ => Err(bad(format!(
                "key `{key}`: `{v}` is not SUBDEVICE/CHANNEL/RANGE"
            ))),
        }
    };
    let mut config = ComediConfig {
        ai: ComediChannel {
            subdevice: 0,
            channel: 0,
            range: 0,
        },
        ao: ComediChannel {
            subdevice: 1,
            channel: 0,
            range: 0,
        },
        y_per_v: 1.0,
        y_offset: 0.0,
    };
    for part in parts {
        let (key, value) = part
            .split_once('=')
            .ok_or_else(|| bad(format!("`{part}` is not key=value")))?;
        let number = || {
            value
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("key `{key}`: `{value}` is not a finite number")))
        };
        match key.trim() {
            "ai" => config.ai = channel(value, "ai")?,
            "ao" => config.ao = channel(value, "ao")?,
            "y_per_v" => config.y_per_v = number()?,
            "y_offset" => config.y_offset = number()?,
            other => {
                return Err(bad(format!(
                    "key `{other}` is not one of ai, ao, y_per_v, y_offset"
                )));
            }
        }
    }
    Ok(BackendSpec::Comedi { device, config })
}

#[cfg(test)]
mod tests {
    use super::*;
    use control::controller_config::ControllerConfig;

    fn model(min: f64, max: f64, rate_hz: f64) -> Model {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../examples/ming2018-stage.json"
        );
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).expect("example")).expect("json");
        v["input"]["min"] = min.into();
        v["input"]["max"] = max.into();
        v["sample_rate_hz"] = rate_hz.into();
        Model::from_json(&v.to_string()).expect("model")
    }

    fn controller(m: &Model, spec: serde_json::Value) -> ConfiguredController {
        let doc = serde_json::json!({"format": "piezolab.controller/1", "controller": spec});
        ControllerConfig::from_json(&doc.to_string())
            .expect("config")
            .build(m)
            .expect("controller")
    }

    fn plan_of<'a>(
        m: &'a Model,
        c: &'a ConfiguredController,
        stage: Option<StageLimits>,
    ) -> RunPlan<'a> {
        RunPlan {
            stage_model: None,
            backend: "sim",
            offered: &[BackendKind::Sim, BackendKind::Udp],
            model: m,
            controller: c,
            extra_physics: None,
            stage,
            device_needs_limits: true,
            slew_v_per_s: None,
            safe_output_v: None,
            reply_wait_us: None,
            watchdog_ticks: 20,
            device_watchdog_periods: None,
        }
    }

    #[test]
    fn limits_are_the_intersection_and_the_smallest_slew() {
        let m = model(-5.0, 10.0, 5000.0);
        let open = controller(&m, serde_json::json!({"kind": "open_loop", "gain": 1.0}));
        let stage = StageLimits {
            u_min_v: -2.0,
            u_max_v: 20.0,
            slew_v_per_s: 900.0,
            safe_output_v: None,
            y_range: None,
        };
        let l = limits(&plan_of(&m, &open, Some(stage))).expect("limits");
        assert_eq!(
            (
                l.u_min_v(),
                l.u_max_v(),
                l.slew_v_per_s(),
                l.safe_output_v()
            ),
            (-2.0, 10.0, 900.0, 0.0)
        );
        // An asked-for slew only narrows; the model's default (15 V/ms) is above 900.
        let mut p = plan_of(&m, &open, Some(stage));
        p.slew_v_per_s = Some(1e9);
        assert_eq!(limits(&p).expect("limits").slew_v_per_s(), 900.0);
        // A constrained MPC's own bounds narrow further.
        let mpc = controller(
            &m,
            serde_json::json!({"kind": "mpc", "np": 4, "nc": 3, "q0": 1.0, "r0": 0.1,
                "constraints": {"u_min": 1.0, "u_max": 3.0, "du_min": -1.0, "du_max": 1.0}}),
        );
        let l = limits(&plan_of(&m, &mpc, Some(stage))).expect("limits");
        assert_eq!(
            (l.u_min_v(), l.u_max_v(), l.safe_output_v()),
            (1.0, 3.0, 1.0)
        );
        // No overlap: refused, naming the model's input.
        let far = StageLimits {
            u_min_v: 50.0,
            u_max_v: 60.0,
            ..stage
        };
        assert_eq!(
            limits(&plan_of(&m, &open, Some(far))).unwrap_err().field,
            "model.input"
        );
    }

    #[test]
    fn devices_need_hard_limits_and_rates_are_capped() {
        let m = model(0.0, 10.0, 5000.0);
        let open = controller(&m, serde_json::json!({"kind": "open_loop", "gain": 1.0}));
        let mut p = plan_of(&m, &open, None);
        p.backend = "udp://127.0.0.1:9";
        assert_eq!(plan(p.clone()).unwrap_err().field, "stage_id");
        p.backend = "replay:x.csv";
        assert_eq!(
            plan(p).unwrap_err().field,
            "backend",
            "not offered by this caller"
        );
        let e = samples_of(&model(0.0, 10.0, 1e9), 1.0).unwrap_err();
        assert_eq!(e.field, "model.sample_rate_hz");
        let e = samples_of(&m, 86_400.0).unwrap_err();
        assert!(e.to_string().contains("at most 72000000 samples"), "{e}");
        assert_eq!(samples_of(&m, 1.0), Ok(5000));
    }
}
