//! Proves that `SimulatedStage`'s per-sample methods never allocate, with a counting
//! global allocator.
//!
//! A separate test binary because a `#[global_allocator]` replaces the allocator of
//! the whole binary; `unsafe` is needed only to forward to the system allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use control::model::Model;
use control::model::extra::parse_extra_physics;
use control::scenario::Plant;
use control::stage::SimulatedStage;

/// Forwards to [`System`], counting allocations made on threads that opted in.
struct Counting;

thread_local! {
    /// Allocations counted on this thread while `COUNTING` is set.
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn note_alloc() {
    // try_with: thread-local storage may already be gone during thread teardown.
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let _ = ALLOCS.try_with(|n| n.set(n.get() + 1));
        }
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_alloc();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_alloc();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_alloc();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` and returns how many allocations it made on this thread.
fn count_allocs(f: impl FnOnce()) -> usize {
    ALLOCS.with(|n| n.set(0));
    COUNTING.with(|on| on.set(true));
    f();
    COUNTING.with(|on| on.set(false));
    ALLOCS.with(|n| n.get())
}

#[test]
fn the_counter_sees_allocations() {
    let n = count_allocs(|| {
        let v = std::hint::black_box(vec![1.0_f64; 16]);
        drop(v);
    });
    assert_eq!(n, 1);
}

/// A model of order `n` (a chain of lags) with Table 1-like hysteresis and every extension.
fn model(n: usize) -> Model {
    let a: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| match () {
                    _ if i == j => 0.8,
                    _ if i == j + 1 => 0.2,
                    _ => 0.0,
                })
                .collect()
        })
        .collect();
    let mut b = vec![0.0; n];
    b[0] = 0.2;
    let mut c = vec![0.0; n];
    c[n - 1] = 1.0;
    let text = serde_json::json!({
        "format": "piezolab.model/1", "sample_rate_hz": 5000.0,
        "input": {"unit": "V", "min": 0.0, "max": 10.0}, "output": {"unit": "um"},
        "hysteresis": {"kind": "prandtl_ishlinskii", "thresholds": [0.0, 0.5, 1.0, 1.5],
                       "weights": [0.8, 0.2, 0.1, 0.05]},
        "dynamics": {"kind": "discrete_state_space", "a": a, "b": b, "c": c, "d": 0.1},
    })
    .to_string();
    let extra = parse_extra_physics(
        "input_saturation:min=0.5,max=9.5;slew_rate_limit:v_per_s=2000;input_delay:samples=3;\
         unmodeled_resonance:freq_hz=800,zeta=0.05,gain=0.02;creep:tau_s=0.5,gain=0.05;\
         gain_error:factor=1.03;sensor_drift:um_per_s=0.01;sensor_noise:rms=0.001,seed=4",
    )
    .unwrap();
    Model::from_json(&text).unwrap().with_extra(&extra).unwrap()
}

#[test]
fn apply_measure_respond_and_reset_do_not_allocate() {
    // Order 6 runs on the padded kernel, order 10 on the general one.
    for n in [6, 10] {
        let m = model(n);
        let mut stage = SimulatedStage::new(&m);
        let mut sum = 0.0;
        let allocs = count_allocs(|| {
            for k in 0..5000 {
                let u = 5.0 + 5.0 * (k as f64 * 0.01).sin();
                sum += stage.measure();
                stage.apply(u);
                sum += stage.respond(u);
                if k % 1000 == 999 {
                    stage.reset();
                }
            }
        });
        assert_eq!(allocs, 0, "order {n}: {allocs} allocations");
        assert!(sum.is_finite());
    }
}
