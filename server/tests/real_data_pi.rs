//! The real 5 kHz actuator recording (tests/data/real-piezo-5khz, see its PROVENANCE):
//! a P-I model fitted on the first three sine cycles predicts the remaining cycles.

use control::hysteresis::uniform_thresholds;
use control::identify::pi_least_squares_offset;
use server::recording::{Mapping, read_recording};

const SINE_START_S: f64 = 3.2572;

#[test]
fn pi_fitted_on_three_cycles_predicts_the_rest_of_the_real_recording() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/real-piezo-5khz/recording.csv"
    );
    let rec = read_recording(path, &Mapping::time_column("t", "u", "y")).unwrap();
    let (u, y) = (rec.values("u").unwrap(), rec.values("y").unwrap());
    let fs = rec.sample_rate_hz();
    let start = (SINE_START_S * fs).round() as usize;
    let end = ((SINE_START_S + 3.0) * fs).round() as usize;
    let r = uniform_thresholds(10, 150.0).unwrap();
    let fit = pi_least_squares_offset(&u[start..end], &y[start..end], &r).unwrap();
    // The model runs on from the sine's start; the cycles after the third validate it.
    let pred = fit.fit.model.evaluate(&u[start..]);
    let split = end - start;
    let err: Vec<f64> = pred[split..]
        .iter()
        .zip(&y[end..])
        .map(|(p, m)| p + fit.offset - m)
        .collect();
    let range = y[end..].iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - y[end..].iter().copied().fold(f64::INFINITY, f64::min);
    let rmse_pct = 100.0 * control::metrics::rmse(&err) / range;
    println!(
        "fit RMSE {:.3} % of range; prediction of {} samples: RMSE {rmse_pct:.3} % of range",
        fit.fit.rmse_pct_of_range,
        err.len()
    );
    // Measured 0.84 %: the rest is creep/drift and the loop's rate dependence that a
    // rate-independent P-I leaves out. The bound holds that with a margin.
    assert!(rmse_pct < 1.0, "{rmse_pct}");
    assert!(
        fit.fit.rmse_pct_of_range < 1.2,
        "{}",
        fit.fit.rmse_pct_of_range
    );
}

/// `identify hysteresis`'s defaults (thresholds over the window input's range, the
/// offset fitted, operators from the state the window starts in, `auto` weights) on
/// the real recording, through the procedure the command and the jobs share.
///
/// Measured: on the three cycles after the step, RMSE 0.956 % of range on the window
/// and 0.720 % on the 3.7 s that follow (the defaults before: 0.961 % and 0.842 %);
/// on the whole recording, rest and step included, 1.574 % (before: 3.820 %, the
/// rest's mean taken as the offset). The bounds give about 10 % margin over these,
/// and stay under the old figures, so a regression to the old defaults fails.
#[test]
fn defaults_reach_the_measured_bounds_on_the_real_recording() {
    use server::identify::{HysteresisRequest, OutputOffset, WeightsChoice, identify_hysteresis};
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/real-piezo-5khz/recording.csv"
    );
    let rec = read_recording(path, &Mapping::time_column("t", "u", "y")).unwrap();
    let (u, y) = (rec.values("u").unwrap(), rec.values("y").unwrap());
    let fs = rec.sample_rate_hz();
    let start = (SINE_START_S * fs).round() as usize;
    let end = ((SINE_START_S + 3.0) * fs).round() as usize;
    let req = |window| HysteresisRequest {
        operators: 10,
        window,
        output_offset: OutputOffset::Auto,
        weights: WeightsChoice::Auto,
        base: None,
        input_min: None,
        input_max: None,
        input_unit: "V".into(),
        output_unit: "um".into(),
    };
    let cycles = identify_hysteresis(&rec, u, y, &req(start..end)).unwrap();
    let all = identify_hysteresis(&rec, u, y, &req(0..rec.len())).unwrap();
    println!(
        "three cycles: fit {:.3} %, validation {:.3} % ({}, cond {:.3e}); whole recording: fit {:.3} % ({})",
        cycles.fit_rmse_pct,
        cycles.validation_rmse_pct.unwrap(),
        cycles.weights_reason,
        cycles.cond,
        all.fit_rmse_pct,
        all.weights_reason
    );
    assert!(cycles.fit_rmse_pct < 0.96, "{}", cycles.fit_rmse_pct);
    let v = cycles.validation_rmse_pct.unwrap();
    assert!(v < 0.8, "{v}");
    assert!(all.fit_rmse_pct < 1.75, "{}", all.fit_rmse_pct);
    assert!(cycles.cond.is_finite() && cycles.cond > 1.0);
}
