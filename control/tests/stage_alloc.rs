//! Proves that `SimulatedStage`'s per-sample methods never allocate, with a counting
//! global allocator.
//!
//! A separate test binary because a `#[global_allocator]` replaces the allocator of
//! the whole binary; `unsafe` is needed only to forward to the system allocator.

#[path = "../../tests/support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::count_allocs;

use control::model::Model;
use control::model::extra::parse_extra_physics;
use control::scenario::Plant;
use control::stage::SimulatedStage;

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
