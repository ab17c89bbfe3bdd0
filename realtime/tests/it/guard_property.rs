//! Property: whatever the gains and the reference, every command the loop sends is
//! inside [u_min, u_max] and within the slew limit of the one before.

use control::controller::{Pi, PiConfig, PiLoop};
use control::papers::yang2014::TS_S;
use control::scenario::HammersteinPlant;
use proptest::prelude::*;
use realtime::{Engine, EngineConfig, SafetyLimits, SimBackend, SimClock, run_on};

use crate::common::{Plain, drain};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn commands_stay_in_range_and_within_the_slew_limit(
        kp in 0.0f64..50.0,
        ki in 0.0f64..1e5,
        amp_um in 0.0f64..500.0,
        freq_hz in 0.1f64..2000.0,
        offset_um in -200.0f64..200.0,
        u_min_v in -20.0f64..50.0,
        span_v in 0.5f64..200.0,
        slew_v_per_s in 10.0f64..1e6,
    ) {
        let u_max_v = u_min_v + span_v;
        let limits = SafetyLimits::new(u_min_v, u_max_v, slew_v_per_s, u_min_v).expect("limits");
        let pi = PiLoop::new(Pi::new(PiConfig::new(kp, ki, TS_S).expect("gains")), None, None, None)
            .expect("loop");
        let stage = HammersteinPlant::new(None, control::plants::yang2014_pm_discrete());
        let r: Vec<f64> = (0..2000)
            .map(|k| offset_um + amp_um * (2.0 * std::f64::consts::PI * freq_hz * k as f64 * TS_S).sin())
            .collect();
        let (mut e, mut links) =
            Engine::new(SimBackend::new(stage), Plain(pi), &r, EngineConfig::new(TS_S, limits))
                .expect("engine");
        run_on(&mut e, &mut SimClock::new(0), 10);
        let s = drain(&mut links);
        let step = slew_v_per_s * TS_S;
        let mut last = u_min_v;
        for x in &s {
            prop_assert!(x.u_v >= u_min_v && x.u_v <= u_max_v, "u {} outside [{u_min_v}, {u_max_v}]", x.u_v);
            prop_assert!((x.u_v - last).abs() <= step * (1.0 + 1e-12) + 1e-12, "step {} > {step}", (x.u_v - last).abs());
            last = x.u_v;
        }
    }
}
