//! The real-time contract, enforced: a tick allocates nothing, for every controller of
//! both papers (the `examples/` configurations on their stage models), including the
//! tick that applies a parameter swap.

#[path = "../../tests/support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::count_allocs;

use std::path::Path;

use control::controller_config::ControllerConfig;
use control::model::Model;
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
    let model = Model::from_json(&read(stage)).expect("stage model");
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
