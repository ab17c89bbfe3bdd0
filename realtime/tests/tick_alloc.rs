//! The real-time contract, enforced: a tick allocates nothing, for every controller of
//! both papers (the `examples/` configurations on their stage models), including the
//! tick that applies a parameter swap.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

use control::controller_config::ControllerConfig;
use control::model::Model;
use control::stage::SimulatedStage;
use realtime::{Command, Engine, EngineConfig, SafetyLimits, SimBackend, TickStatus};

/// Counts allocations made on this thread while counting is on.
struct Counting;

thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the bookkeeping touches thread-locals only.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: `ptr` came from `alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ON.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: as for `alloc`/`dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    f();
    ON.with(|o| o.set(false));
    COUNT.with(Cell::get)
}

fn examples() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

fn read(name: &str) -> String {
    std::fs::read_to_string(examples().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Runs `config` on `stage` for 3000 ticks with a swap to a second copy of itself in
/// the middle; returns the allocations counted inside the ticks.
fn ticks_allocate(stage: &str, config: &str) -> u64 {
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
        total += allocations(|| status = engine.tick());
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

#[test]
fn the_counter_sees_an_allocation() {
    // The check above cannot pass by accident: a tick-sized allocation is counted.
    let n = allocations(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert_eq!(n, 2);
}
