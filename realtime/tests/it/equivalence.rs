//! The loop computes what the `control` scenario runner computes: same stage, same
//! controller, same reference → the same traces and metrics.

use control::papers::ming2018::{TS_S, UM_PER_V};
use control::reference::Sine;
use control::scenario::{InputRange, run_closed_loop};
use realtime::rings::flags;
use realtime::{Engine, EngineConfig, SafetyLimits, SimBackend, SimClock, run_on};

use crate::common::{Plain, drain, ff_mpc_i, stage_000};

fn reference_v(n: usize) -> Vec<f64> {
    // 000's 1 Hz sine, 0..50 µm, in the sensor's volts.
    let sine = Sine::new(25.0, 1.0, 25.0, -std::f64::consts::FRAC_PI_2).expect("sine");
    (0..n)
        .map(|k| sine.value_at(k as f64 * TS_S) / UM_PER_V)
        .collect()
}

fn compare(constrained: bool) {
    let n = 10_000;
    let r = reference_v(n);
    let range = InputRange::new(0.0, 10.0).expect("range");
    let expected = run_closed_loop(
        &mut stage_000(),
        &mut ff_mpc_i(constrained),
        &r,
        range,
        TS_S,
    )
    .expect("scenario");

    // A slew limit of one full range per sample never binds, as in the scenario.
    let limits = SafetyLimits::new(0.0, 10.0, 10.0 / TS_S, 0.0).expect("limits");
    let (mut engine, mut links) = Engine::new(
        SimBackend::new(stage_000()),
        Plain(ff_mpc_i(constrained)),
        &r,
        EngineConfig::new(TS_S, limits),
    )
    .expect("engine");
    let reason = run_on(&mut engine, &mut SimClock::new(0), 10);
    assert!(reason.is_normal(), "{reason}");
    let samples = drain(&mut links);
    let run: Vec<_> = samples
        .iter()
        .filter(|s| s.flags & flags::ENDING == 0)
        .collect();
    assert_eq!(run.len(), n);
    let mut worst_u: f64 = 0.0;
    let mut worst_y: f64 = 0.0;
    for (k, s) in run.iter().enumerate() {
        assert_eq!(s.k, k as u64);
        worst_u = worst_u.max((s.u_v - expected.u[k]).abs());
        worst_y = worst_y.max((s.y - expected.y[k]).abs());
    }
    assert!(
        worst_u <= 1e-12 && worst_y <= 1e-12,
        "u {worst_u}, y {worst_y}"
    );

    let e: Vec<f64> = run.iter().map(|s| s.r - s.y).collect();
    let rmse = control::metrics::rmse(&e);
    let maxe = control::metrics::maxe(&e);
    let t = expected.tracking(0);
    assert!(
        (rmse - t.rmse).abs() <= 1e-9 * t.rmse.max(1e-12),
        "{rmse} vs {}",
        t.rmse
    );
    assert!(
        (maxe - t.maxe).abs() <= 1e-9 * t.maxe.max(1e-12),
        "{maxe} vs {}",
        t.maxe
    );
    // The loop ended by ramping the output to 0 V at the slew limit.
    assert_eq!(samples.last().map(|s| s.u_v), Some(0.0));
}

#[test]
fn ff_mpc_i_in_the_loop_equals_the_scenario_runner() {
    compare(false);
}

#[test]
fn constrained_ff_mpc_i_in_the_loop_equals_the_scenario_runner() {
    compare(true);
}
