//! The real-time contract, enforced: a tick allocates nothing, for every controller of
//! both papers (the `examples/` configurations on their stage models), including the
//! tick that applies a parameter swap.

#[path = "../../tests/support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::count_allocs;

use std::path::Path;

use control::controller_config::ControllerConfig;
use control::model::{ExtensionSpec, Model};
use control::stage::SimulatedStage;
use realtime::{Command, Engine, EngineConfig, SafetyLimits, SimBackend, TickStatus};

fn examples() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn read(name: &str) -> String {
    std::fs::read_to_string(examples().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Runs `config` on `stage` for 3000 ticks with a swap to a second copy of itself in
/// the middle; returns the allocations counted inside the ticks.
fn ticks_allocate(stage: &str, config: &str) -> usize {
    ticks_allocate_with(stage, config, &[])
}

/// [`ticks_allocate`] with `extra` extensions in the model the controller is built on
/// and the stage runs.
fn ticks_allocate_with(stage: &str, config: &str, extra: &[ExtensionSpec]) -> usize {
    let model = Model::from_json(&read(stage))
        .expect("stage model")
        .with_extra(extra)
        .expect("extensions");
    let cfg = ControllerConfig::from_json(&read(config)).expect("controller config");
    let controller = cfg.build(&model).expect("controller");
    let swap_in = Box::new(cfg.build(&model).expect("controller"));
    let (u_min, u_max) = model.input_range();
    let fs = model.sample_rate_hz();
    let limits = SafetyLimits::new(u_min, u_max, (u_max - u_min) * 1000.0, u_min).expect("limits");
    let stage = SimulatedStage::new(&model);
    // A reference that moves through the range, so bounds and slew limits engage.
    let peak = 0.5 * model.simulate(&[u_max; 2000]).expect("sim")[1999];
    let r: Vec<f64> = (0..3000)
        .map(|k| peak * (1.0 - (2.0 * std::f64::consts::PI * 20.0 * k as f64 / fs).cos()))
        .collect();
    let (mut engine, mut links) = Engine::new(
        SimBackend::new(stage),
        controller,
        &r,
        EngineConfig::new(1.0 / fs, limits),
    )
    .expect("engine");
    engine.start().expect("start");
    let mut swap = Some(swap_in);
    let mut total = 0;
    for k in 0..3000 {
        if k == 1500
            && let Some(c) = swap.take()
        {
            links.commands.push(Command::Swap(c)).expect("room");
        }
        let mut status = TickStatus::Running;
        total += count_allocs(|| status = engine.tick());
        assert!(
            !matches!(status, TickStatus::Done(_)),
            "{config}: ended at {k}: {status:?}"
        );
        // Drain outside the tick, as the recorder thread does.
        while links.samples.pop().is_ok() {}
        while links.buckets.pop().is_ok() {}
    }
    assert_eq!(
        links.telemetry.counters().swaps,
        1,
        "{config}: the swap was applied"
    );
    drop(links.retired.pop());
    total
}

#[test]
fn a_tick_allocates_nothing_with_any_controller_of_either_paper() {
    let cases = [
        ("ming2018-stage.json", "open-loop.json"),
        ("ming2018-stage.json", "ff.json"),
        ("ming2018-stage.json", "mpc.json"),
        ("ming2018-stage.json", "mpc-i.json"),
        ("ming2018-stage.json", "ff-mpc-i.json"),
        ("ming2018-stage.json", "mpc-constrained.json"),
        ("ming2018-stage.json", "ff-mpc-i-constrained.json"),
        ("yang2014-stage.json", "pi.json"),
        ("yang2014-stage.json", "pi-hc.json"),
        ("yang2014-stage.json", "pi-hc-is.json"),
        ("yang2014-stage.json", "pi-hc-is-sp.json"),
    ];
    for (stage, config) in cases {
        assert_eq!(
            ticks_allocate(stage, config),
            0,
            "{config} allocated in a tick"
        );
    }
}

/// Controllers built on a model with every linear extension (their internal models
/// carry delay states, a structural mode, an extra mode, creep and log-creep lags and
/// the gain error) and a shaper at a found mode tick without allocating.
#[test]
fn a_tick_allocates_nothing_with_controllers_built_on_the_whole_model() {
    let extra = |fs: f64| {
        vec![
            ExtensionSpec::InputDelay { samples: 3 },
            ExtensionSpec::GainError { factor: 1.05 },
            ExtensionSpec::Creep {
                tau_s: 2.0,
                gain: 0.02,
            },
            ExtensionSpec::LogCreep {
                tau_min_s: 0.01,
                tau_max_s: 10.0,
                gains: vec![0.01, 0.01, 0.01, 0.01],
            },
            ExtensionSpec::StructuralMode {
                freq_hz: 0.2 * fs,
                zeta: 0.02,
                zero_freq_hz: 0.18 * fs,
                zero_zeta: 0.02,
            },
            ExtensionSpec::UnmodeledResonance {
                freq_hz: 0.15 * fs,
                zeta: 0.01,
                gain: 0.01,
            },
        ]
    };
    let cases = [
        ("ming2018-stage.json", "mpc-i.json", 5000.0),
        ("ming2018-stage.json", "ff-mpc-i-constrained.json", 5000.0),
        ("yang2014-stage.json", "pi-hc-is-sp.json", 20000.0),
    ];
    for (stage, config, fs) in cases {
        assert_eq!(
            ticks_allocate_with(stage, config, &extra(fs)),
            0,
            "{config} on the whole model allocated in a tick"
        );
    }
}

/// Controllers built on a model with every extension of the stage's front (the
/// feedforward inverts the rate-dependent and asymmetric hysteresis and the output
/// asymmetry within the amplifier's rails and slew limit; the MPC and the PI limit
/// their command to them with anti-windup) tick without allocating.
#[test]
fn a_tick_allocates_nothing_with_controllers_built_on_the_front() {
    let extra = [
        ExtensionSpec::InputSaturation { min: 0.0, max: 4.5 },
        ExtensionSpec::SlewRateLimit { v_per_s: 2000.0 },
        ExtensionSpec::RateDependentHysteresis { rate_s: 0.0005 },
        ExtensionSpec::AsymmetricHysteresis {
            centre_v: 0.0,
            quadratic: 0.02,
            cubic: 0.0,
        },
        ExtensionSpec::OutputAsymmetry {
            centre: 2.0,
            quadratic: 0.01,
            cubic: 0.0,
        },
        ExtensionSpec::Creep {
            tau_s: 2.0,
            gain: 0.02,
        },
    ];
    for config in [
        "ff.json",
        "ff-mpc-i.json",
        "ff-mpc-i-constrained.json",
        "mpc-i.json",
    ] {
        assert_eq!(
            ticks_allocate_with("ming2018-stage.json", config, &extra),
            0,
            "{config} on the front allocated in a tick"
        );
    }
    // 001's PI loop on its stage, limited to a rail and a slew step with anti-windup.
    let rails = [
        ExtensionSpec::InputSaturation {
            min: 0.0,
            max: 60.0,
        },
        ExtensionSpec::SlewRateLimit { v_per_s: 50_000.0 },
    ];
    for config in ["pi-hc-is.json", "pi-hc-is-sp.json"] {
        assert_eq!(
            ticks_allocate_with("yang2014-stage.json", config, &rails),
            0,
            "{config} on the rails allocated in a tick"
        );
    }
}

/// An abort request from outside (storage failed): the ticks that see it and ramp the
/// output to the safe value allocate nothing, and the run ends `Storage` at the safe
/// output.
#[test]
fn an_abort_request_ramps_to_safe_without_allocating() {
    let model = Model::from_json(&read("yang2014-stage.json")).expect("stage model");
    let cfg = ControllerConfig::from_json(&read("pi-hc-is-sp.json")).expect("config");
    let controller = cfg.build(&model).expect("controller");
    let (u_min, u_max) = model.input_range();
    let fs = model.sample_rate_hz();
    let limits = SafetyLimits::new(u_min, u_max, (u_max - u_min) * 100.0, u_min).expect("limits");
    let peak = 0.5 * model.simulate(&[u_max; 2000]).expect("sim")[1999];
    let r = vec![peak; 20_000];
    let (mut engine, mut links) = Engine::new(
        SimBackend::new(SimulatedStage::new(&model)),
        controller,
        &r,
        EngineConfig::new(1.0 / fs, limits),
    )
    .expect("engine");
    engine.start().expect("start");
    let mut allocs = 0;
    let mut last_u = f64::NAN;
    let mut end = None;
    for k in 0..20_000 {
        if k == 1000 {
            assert!(links.abort.trip(realtime::AbortCause::Storage));
        }
        let mut status = TickStatus::Running;
        allocs += count_allocs(|| status = engine.tick());
        while let Ok(s) = links.samples.pop() {
            last_u = s.u_v;
        }
        while links.buckets.pop().is_ok() {}
        if let TickStatus::Done(reason) = status {
            end = Some((k, reason));
            break;
        }
    }
    assert_eq!(allocs, 0, "a tick allocated");
    let (k, reason) = end.expect("the run ended");
    assert_eq!(reason, realtime::EndReason::Storage);
    assert!(
        k < 1000 + 200,
        "ended at tick {k}: the ramp takes at most 1/100 s"
    );
    assert_eq!(last_u, u_min, "the last command is the safe output");
}
