//! Proves that `ConfiguredController::step` and `adopt_state` never allocate, with a
//! counting global allocator: the real-time loop calls both inside its tick.
//!
//! A separate test binary because a `#[global_allocator]` replaces the allocator of
//! the whole binary; `unsafe` is needed only to forward to the system allocator.

#[path = "../../tests/support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::count_allocs;

use control::controller::Controller;
use control::controller_config::{ConfiguredController, ControllerConfig};
use control::model::Model;

fn example(name: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn build(config: &str, model: &Model) -> ConfiguredController {
    ControllerConfig::from_json(&example(config))
        .unwrap()
        .build(model)
        .unwrap()
}

#[test]
fn step_and_adopt_state_do_not_allocate() {
    let ming = Model::from_json(&example("ming2018-stage.json")).unwrap();
    let yang = Model::from_json(&example("yang2014-stage.json")).unwrap();
    // Every part of both families, and swaps that take over all, some or none of the state.
    let pairs = [
        (
            "ff-mpc-i-constrained.json",
            "ff-mpc-i-constrained.json",
            &ming,
        ),
        ("ff-mpc-i.json", "mpc-i.json", &ming),
        ("mpc-i.json", "ff-mpc-i-constrained.json", &ming),
        ("ff.json", "open-loop.json", &ming),
        ("pi-hc-is-sp.json", "pi-hc-is-sp.json", &yang),
        ("pi-hc.json", "pi-hc-is-sp.json", &yang),
        ("pi-hc-is-sp.json", "pi.json", &yang),
    ];
    // A reference window long enough for every preview, with motion in it.
    let r: Vec<f64> = (0..2000).map(|k| 2.0 + (k as f64 * 0.01).sin()).collect();
    for (from, to, model) in pairs {
        let (mut old, mut new) = (build(from, model), build(to, model));
        let (p_old, p_new) = (old.preview(), new.preview());
        let allocs = count_allocs(|| {
            let mut y = 0.0;
            for k in 0..1000 {
                y = 0.9 * y + 0.1 * old.step(&r[k..=k + p_old], y);
            }
            let adoption = new.adopt_state(&old);
            assert!(adoption.is_ok());
            for k in 1000..1500 {
                y = 0.9 * y + 0.1 * new.step(&r[k..=k + p_new], y);
            }
            std::hint::black_box(y);
        });
        assert_eq!(allocs, 0, "{from} -> {to}: {allocs} allocations");
    }
}
