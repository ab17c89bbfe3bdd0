//! Tests: least-squares identification of P-I weights (000 §2.3.2) and of the
//! modified P-I parameters (001 eq. 3), on data simulated with known models.

use control::hysteresis::{ModifiedPrandtlIshlinskii, PrandtlIshlinskii, uniform_thresholds};
use control::identify::{
    IdentifyError, mpi_least_squares, pi_least_squares, pi_least_squares_nonneg,
};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;

/// `u = 5 sin(0.2πt)` V, the identification input of 000, sampled at `fs_hz` for `dur_s`.
fn ming_input(fs_hz: f64, dur_s: f64) -> Vec<f64> {
    let n = (fs_hz * dur_s).round() as usize;
    (0..=n)
        .map(|k| 5.0 * (0.2 * PI * k as f64 / fs_hz).sin())
        .collect()
}

#[test]
fn recovers_table1_from_noise_free_data() {
    let truth = PrandtlIshlinskii::ming2018_table1();
    // 5 kHz for 10 s (the paper's sample rate over one period), then two periods at 100 Hz.
    for (fs_hz, dur_s) in [(5000.0, 10.0), (100.0, 20.0)] {
        let u = ming_input(fs_hz, dur_s);
        let y = truth.evaluate(&u);
        let r = uniform_thresholds(10, 5.0).unwrap();
        let fit = pi_least_squares(&u, &y, &r).unwrap();
        for (q, q0) in fit.model.weights().iter().zip(truth.weights()) {
            assert!((q - q0).abs() < 1e-9, "fs {fs_hz}: {q} vs {q0}");
        }
        assert!(fit.rmse < 1e-10 && fit.max_abs_error < 1e-9);
        assert!(fit.rmse_pct_of_range < 1e-8);
    }
}

/// With white measurement noise of σ the residual RMS is σ·√((N − n)/N) in
/// expectation; N = 20001 makes its relative spread ≈ 1/√(2N) = 0.5 %.
#[test]
fn noisy_fit_leaves_the_noise_as_residual() {
    let truth = PrandtlIshlinskii::ming2018_table1();
    let u = ming_input(1000.0, 20.0);
    let sigma = 0.01;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let noise = Normal::new(0.0, sigma).unwrap();
    let y: Vec<f64> = truth
        .evaluate(&u)
        .iter()
        .map(|w| w + noise.sample(&mut rng))
        .collect();
    let fit = pi_least_squares(&u, &y, truth.thresholds()).unwrap();
    let n = u.len() as f64;
    let expected = sigma * ((n - 10.0) / n).sqrt();
    assert!(
        (fit.rmse - expected).abs() < 0.03 * expected,
        "{} vs {expected}",
        fit.rmse
    );
    let range =
        y.iter().cloned().fold(f64::MIN, f64::max) - y.iter().cloned().fold(f64::MAX, f64::min);
    assert!((fit.rmse_pct_of_range - 100.0 * fit.rmse / range).abs() < 1e-12);
    assert!(fit.max_abs_error > 3.0 * sigma && fit.max_abs_error < 6.0 * sigma);
    for (q, q0) in fit.model.weights().iter().zip(truth.weights()) {
        assert!((q - q0).abs() < 0.01, "{q} vs {q0}");
    }
}

#[test]
fn idle_operators_are_named() {
    // A non-negative input up to 5: thresholds 6 and 7 never move.
    let u: Vec<f64> = (0..500)
        .map(|k| 2.5 * (1.0 - (2.0 * PI * k as f64 / 250.0).cos()))
        .collect();
    let truth = PrandtlIshlinskii::new(vec![0.0, 1.0], vec![1.0, 0.5]).unwrap();
    let y = truth.evaluate(&u);
    let err = pi_least_squares(&u, &y, &[0.0, 1.0, 6.0, 7.0]).unwrap_err();
    match &err {
        IdentifyError::RankDeficient {
            idle_operators,
            collinear,
            columns,
            ..
        } => {
            assert_eq!(idle_operators, &vec![2, 3]);
            assert_eq!(*columns, 4);
            assert!(
                collinear.iter().any(|c| c.contains("r = 6")),
                "{collinear:?}"
            );
        }
        other => panic!("unexpected {other:?}"),
    }
    let msg = err.to_string();
    assert!(msg.contains("never move") && msg.contains("3, 4"), "{msg}");
}

#[test]
fn collinear_operators_are_named() {
    // u = 5 sin spans [-5, 5]: for r >= 10 an operator only tracks the running
    // minimum of u, so thresholds 10.5 and 11 give identical columns.
    let u = ming_input(100.0, 20.0);
    let truth = PrandtlIshlinskii::ming2018_table1();
    let y = truth.evaluate(&u);
    let mut r = truth.thresholds().to_vec();
    r.extend([10.5, 11.0]);
    match pi_least_squares(&u, &y, &r).unwrap_err() {
        IdentifyError::RankDeficient {
            rank,
            columns,
            collinear,
            idle_operators,
        } => {
            assert_eq!((rank, columns), (11, 12));
            assert!(idle_operators.is_empty());
            assert!(
                collinear.iter().any(|c| c.contains("operator 11"))
                    && collinear.iter().any(|c| c.contains("operator 12")),
                "{collinear:?}"
            );
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn input_errors() {
    let r = [0.0, 1.0];
    assert_eq!(
        pi_least_squares(&[0.0, 1.0, 2.0], &[0.0, 1.0], &r),
        Err(IdentifyError::LengthMismatch {
            field: "y",
            got: 2,
            expected: 3
        })
    );
    assert_eq!(
        pi_least_squares(&[1.0], &[1.0], &r),
        Err(IdentifyError::TooFewSamples {
            field: "u",
            got: 1,
            needed: 2
        })
    );
    assert_eq!(
        pi_least_squares(&[0.0, 1.0, f64::NAN], &[0.0, 1.0, 2.0], &r),
        Err(IdentifyError::NotFinite {
            field: "u",
            index: 2
        })
    );
    assert_eq!(
        pi_least_squares(&[0.0, 1.0, 2.0], &[1.0; 3], &r),
        Err(IdentifyError::FlatOutput("y"))
    );
    assert!(matches!(
        pi_least_squares(&[0.0, 1.0, 2.0], &[0.0, 1.0, 2.0], &[1.0, 0.0]),
        Err(IdentifyError::Thresholds(_))
    ));
}

#[test]
fn recovers_a_modified_pi_model() {
    // A decaying multi-amplitude excitation (peaks 0.9, 0.7, 0.5, 0.3) so that
    // inner loops are visited too.
    let y: Vec<f64> = (0..4000)
        .map(|k| {
            let t = k as f64 / 1000.0;
            0.5 * (1.0 - (2.0 * PI * t).cos()) * (1.0 - 0.2 * t)
        })
        .collect();
    let r: Vec<f64> = (1..=8).map(|i| 0.1 * i as f64).collect();
    let p = vec![0.9, 0.12, 0.08, 0.05, 0.04, 0.03, 0.02, 0.01];
    let truth = ModifiedPrandtlIshlinskii::new(0.15, 0.3, r.clone(), p).unwrap();
    let v = truth.evaluate(&y);
    let fit = mpi_least_squares(&y, &v, &r).unwrap();
    assert!((fit.model.a1() - 0.15).abs() < 1e-9);
    assert!((fit.model.a2() - 0.3).abs() < 1e-9);
    for (a, b) in fit.model.weights().iter().zip(truth.weights()) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
    assert!(fit.rmse < 1e-10);

    // With 001 eq. 18's r_0 = 0 the first operator equals y itself, so only
    // a2 + p_0 is identifiable: the fit returns a2 = 0 and p_0 = a2 + p_0 of the
    // truth, which is the same model.
    let r0 = uniform_thresholds(8, 0.9).unwrap();
    let p0 = vec![0.9, 0.12, 0.08, 0.05, 0.04, 0.03, 0.02, 0.01];
    let truth0 = ModifiedPrandtlIshlinskii::new(0.15, 0.3, r0.clone(), p0.clone()).unwrap();
    let v0 = truth0.evaluate(&y);
    let fit0 = mpi_least_squares(&y, &v0, &r0).unwrap();
    assert_eq!(fit0.model.a2(), 0.0);
    assert!((fit0.model.a1() - 0.15).abs() < 1e-9);
    assert!((fit0.model.weights()[0] - 1.2).abs() < 1e-9);
    for (a, b) in fit0.model.weights()[1..].iter().zip(&p0[1..]) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
    assert!(fit0.rmse < 1e-10);
}

/// 000 §2.3.2 as the issue states it: fit on the 0.1 Hz, 5 V sine of Table 1's model
/// with 0.5 % noise, then predict the complex signal (eq 32) the fit never saw.
#[test]
fn pi_fitted_on_a_noisy_sine_predicts_the_complex_signal() {
    let truth = PrandtlIshlinskii::ming2018_table1();
    let fs_hz = 1000.0;
    let u = ming_input(fs_hz, 10.0);
    let clean = truth.evaluate(&u);
    let range = clean.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - clean.iter().copied().fold(f64::INFINITY, f64::min);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noise = Normal::new(0.0, 0.005 * range).unwrap();
    let y: Vec<f64> = clean.iter().map(|w| w + noise.sample(&mut rng)).collect();
    let fit = pi_least_squares(&u, &y, &uniform_thresholds(10, 5.0).unwrap()).unwrap();
    // The residual is the noise: 0.5 % of the range.
    assert!(
        (fit.rmse_pct_of_range - 0.5).abs() < 0.05,
        "{}",
        fit.rmse_pct_of_range
    );

    let cs = control::reference::ComplexSignal::new(0.9, 1.0).unwrap();
    let u_cs: Vec<f64> = (0..20_000).map(|k| cs.value_at(k as f64 / fs_hz)).collect();
    let (y_true, y_model) = (truth.evaluate(&u_cs), fit.model.evaluate(&u_cs));
    let cs_range = y_true.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - y_true.iter().copied().fold(f64::INFINITY, f64::min);
    let err: Vec<f64> = y_true.iter().zip(&y_model).map(|(a, b)| a - b).collect();
    let rmse_pct = 100.0 * control::metrics::rmse(&err) / cs_range;
    println!("CS prediction RMSE: {rmse_pct:.4} % of range");
    assert!(rmse_pct < 1.0, "{rmse_pct}");
}

/// Table 1 has q_9 = −0.0170; with q_i ≥ 0 beyond the first the fit sets it to zero and
/// equals least squares without that operator (a second method), whose other
/// weights are positive and whose gradient pushes q_9 below zero (KKT).
#[test]
fn nonnegative_fit_equals_the_reduced_problem_when_one_bound_is_active() {
    let truth = PrandtlIshlinskii::ming2018_table1();
    let u = ming_input(200.0, 20.0);
    let y = truth.evaluate(&u);
    let r = truth.thresholds().to_vec();
    let fit = pi_least_squares_nonneg(&u, &y, &r, 1).unwrap();
    let q = fit.model.weights();
    assert_eq!(q[8], 0.0);
    let mut r_red = r.clone();
    r_red.remove(8);
    let reduced = pi_least_squares(&u, &y, &r_red).unwrap();
    let mut q_red = reduced.model.weights().to_vec();
    q_red.insert(8, 0.0);
    for (a, b) in q.iter().zip(&q_red) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
    assert!(q[1..].iter().all(|&v| v >= 0.0));
    // ∂/∂q_9 of ½‖Φq − y‖² = Φ_9ᵀ(Φq − y) ≥ 0: raising q_9 from 0 would cost.
    let phi = control::hysteresis::operator_matrix(&r, &u).unwrap();
    let resid: Vec<f64> = fit
        .model
        .evaluate(&u)
        .iter()
        .zip(&y)
        .map(|(a, b)| a - b)
        .collect();
    let grad: f64 = phi.column(8).iter().zip(&resid).map(|(p, e)| p * e).sum();
    assert!(grad > 0.0, "{grad}");
    // Where no bound is active it is plain least squares.
    let all_pos = PrandtlIshlinskii::new(
        r.clone(),
        vec![0.8, 0.2, 0.1, 0.05, 0.05, 0.04, 0.03, 0.02, 0.01, 0.1],
    )
    .unwrap();
    let y2 = all_pos.evaluate(&u);
    let a = pi_least_squares_nonneg(&u, &y2, &r, 1).unwrap();
    let b = pi_least_squares(&u, &y2, &r).unwrap();
    assert_eq!(a.model.weights(), b.model.weights());
    assert_eq!(
        pi_least_squares_nonneg(&u, &y2, &r, 11).unwrap_err(),
        IdentifyError::FreeWeights {
            got: 11,
            operators: 10
        }
    );
}

/// 001 §3.2: a direct inverse fitted to an asymmetric stage (a P-I plus a cubic term)
/// from multi-amplitude data leaves a loop width under 1 % of the range (001: 13.5 % → 0.8 %).
#[test]
fn direct_inverse_of_an_asymmetric_stage_leaves_under_one_percent_loop_width() {
    use control::metrics::loop_width_pct;
    use control::reference::MultiTriangle;
    // The stage: 000's Table 1 P-I made asymmetric by 0.002 u³ (V → arbitrary units):
    // 12.3 % loop width uncompensated, near 001's 13.5 %. The modified P-I's y³ term
    // only approximates the inverse of a cubic in u: with 0.004 u³ the width left is 1.2 %.
    let pi = PrandtlIshlinskii::ming2018_table1();
    let stage = |v: &[f64]| -> Vec<f64> {
        pi.evaluate(v)
            .iter()
            .zip(v)
            .map(|(w, u)| w + 0.002 * u * u * u)
            .collect()
    };
    // Identification: a decaying multi-amplitude 1 Hz sine of voltage, 0..5 V.
    let fs_hz = 1000.0;
    let v_id: Vec<f64> = [5.0, 3.75, 2.5, 1.25]
        .iter()
        .flat_map(|&a| {
            (0..1000).map(move |k| 0.5 * a * (1.0 - (2.0 * PI * k as f64 / fs_hz).cos()))
        })
        .collect();
    let y_id = stage(&v_id);
    let y_max = y_id.iter().copied().fold(0.0, f64::max);
    // Ten operators, as 001 §3.2 uses.
    let n_ops = 10;
    let fit = mpi_least_squares(&y_id, &v_id, &uniform_thresholds(n_ops, y_max).unwrap()).unwrap();

    println!(
        "fit: rmse {:.3} %, max {:.3} % of the voltage range",
        fit.rmse_pct_of_range, fit.max_pct_of_range
    );
    // Compensation of a multi-amplitude triangle of desired output.
    let tri = MultiTriangle::new(vec![0.9 * y_max, 0.6 * y_max, 0.3 * y_max], 1.0, 0.0).unwrap();
    let y_d: Vec<f64> = (0..3000).map(|k| tri.value_at(k as f64 / fs_hz)).collect();
    let v = fit.model.evaluate(&y_d);
    let y = stage(&v);
    let raw = stage(&y_d.iter().map(|d| d * 5.0 / y_max).collect::<Vec<_>>());
    // The largest triangle: one full rise and fall.
    let first = 0..1000;
    let width_hc = loop_width_pct(&y_d[first.clone()], &y[first.clone()]);
    let width_raw = loop_width_pct(&y_d[first.clone()], &raw[first]);
    println!("loop width: {width_raw:.2} % without, {width_hc:.3} % with the direct inverse");
    assert!(width_raw > 10.0, "{width_raw}");
    assert!(width_hc < 1.0, "{width_hc}");
}

/// A one-sided P-I written out here (000 eqs 1-3), every operator starting at `start`,
/// plus the constant `c`: the generator the `PiProblem` tests check against.
fn one_sided_pi(u: &[f64], r: &[f64], q: &[f64], start: f64, c: f64) -> Vec<f64> {
    let mut w = vec![start; r.len()];
    u.iter()
        .map(|&uk| {
            let mut out = c;
            for i in 0..r.len() {
                w[i] = (uk - r[i]).max(uk.min(w[i]));
                out += q[i] * w[i];
            }
            out
        })
        .collect()
}

/// Held at `u_hold` for 500 samples, then cycles from `u_hold` of growing height up
/// to `u_hold + 2·amp` (six cycles of 1000 samples), then two full cycles.
fn held_then_growing(u_hold: f64, amp: f64) -> Vec<f64> {
    let cycle =
        |a: f64| (0..1000).map(move |k| u_hold + a * (1.0 - (2.0 * PI * k as f64 / 1000.0).cos()));
    let mut u = vec![u_hold; 500];
    for i in 1..=6 {
        u.extend(cycle(amp * i as f64 / 6.0));
    }
    u.extend(cycle(amp).chain(cycle(amp)));
    u
}

/// Held at +60 V before the record (so every operator sits at 60): with `start = 60`
/// and the offset fitted, the weights and the offset are recovered to 1e-9; the zero
/// state (a rise from 0 to 60) is a different history and leaves a residual.
#[test]
fn pi_problem_recovers_weights_and_offset_from_a_held_start() {
    use control::identify::{PiProblem, WeightsMethod};
    let u = held_then_growing(60.0, 40.0);
    let r = uniform_thresholds(8, 80.0).unwrap();
    let q = [0.3, 0.08, 0.06, 0.05, 0.04, 0.03, 0.02, 0.01];
    let y = one_sided_pi(&u, &r, &q, 60.0, 1.5);
    let problem = PiProblem {
        u: &u,
        y: &y,
        thresholds: &r,
        start: 60.0,
        offset: true,
    };
    let s = problem.solve(WeightsMethod::Plain).unwrap();
    assert!((s.offset - 1.5).abs() < 1e-9, "{}", s.offset);
    for (a, b) in s.fit.model.weights().iter().zip(&q) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
    assert!(s.fit.rmse < 1e-9 && s.start == 60.0 && s.lambda.is_none());
    let zero = PiProblem {
        start: 0.0,
        ..problem
    }
    .solve(WeightsMethod::Plain)
    .unwrap();
    assert!(
        zero.fit.rmse_pct_of_range > 0.1,
        "{}",
        zero.fit.rmse_pct_of_range
    );
}

/// `cond` is the ratio of the extreme singular values of the column-scaled regressor
/// `[1 | F_{r_i}[u]]`, checked against nalgebra's SVD of that matrix built here.
#[test]
fn pi_problem_reports_the_condition_number_of_the_scaled_regressor() {
    use control::identify::{PiProblem, WeightsMethod};
    let u = held_then_growing(-20.0, 70.0);
    let r = uniform_thresholds(10, 140.0).unwrap();
    let q = [0.2, 0.05, 0.04, 0.04, 0.03, 0.03, 0.02, 0.02, 0.01, 0.01];
    let y = one_sided_pi(&u, &r, &q, -20.0, 0.0);
    let s = PiProblem {
        u: &u,
        y: &y,
        thresholds: &r,
        start: -20.0,
        offset: true,
    }
    .solve(WeightsMethod::Plain)
    .unwrap();
    let mut phi = DMatrix::from_element(u.len(), r.len() + 1, 1.0);
    for (j, &rj) in r.iter().enumerate() {
        let mut w = -20.0;
        for (k, &uk) in u.iter().enumerate() {
            w = (uk - rj).max(uk.min(w));
            phi[(k, j + 1)] = w;
        }
    }
    for j in 0..phi.ncols() {
        let n = phi.column(j).norm();
        phi.column_mut(j).unscale_mut(n);
    }
    let sv = phi.svd(false, false).singular_values;
    let cond = sv.max() / sv.min();
    assert!((s.cond - cond).abs() < 1e-8 * cond, "{} vs {cond}", s.cond);
}

/// The monotone fit with a free offset: a truth with one clearly negative weight
/// beyond the first; the fit sets it to zero and equals the plain fit without that
/// operator (a second method), and the gradient at the bound pushes it below zero (KKT).
#[test]
fn monotone_fit_with_a_free_offset_equals_the_reduced_problem() {
    use control::identify::{PiProblem, WeightsMethod};
    let u = held_then_growing(-90.0, 90.0);
    let r = uniform_thresholds(6, 180.0).unwrap();
    let q = [0.2, 0.1, 0.08, -0.05, 0.06, 0.04];
    let y = one_sided_pi(&u, &r, &q, -90.0, 3.0);
    let problem = PiProblem {
        u: &u,
        y: &y,
        thresholds: &r,
        start: -90.0,
        offset: true,
    };
    let m = problem.solve(WeightsMethod::Monotone).unwrap();
    let qm = m.fit.model.weights();
    assert_eq!(qm[3], 0.0);
    assert!(qm[1..].iter().all(|&v| v >= 0.0));
    let mut r_red = r.clone();
    r_red.remove(3);
    let red = PiProblem {
        thresholds: &r_red,
        ..problem
    }
    .solve(WeightsMethod::Plain)
    .unwrap();
    let mut q_red = red.fit.model.weights().to_vec();
    q_red.insert(3, 0.0);
    for (a, b) in qm.iter().zip(&q_red) {
        assert!((a - b).abs() < 1e-8, "{a} vs {b}");
    }
    assert!(
        (m.offset - red.offset).abs() < 1e-8,
        "{} vs {}",
        m.offset,
        red.offset
    );
    // ∂/∂q_4 of ½‖c + Φq − y‖² ≥ 0 at q_4 = 0.
    let fitted = one_sided_pi(&u, &r, qm, -90.0, m.offset);
    let col = one_sided_pi(&u, &r, &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0], -90.0, 0.0);
    let grad: f64 = col
        .iter()
        .zip(fitted.iter().zip(&y))
        .map(|(p, (f, t))| p * (f - t))
        .sum();
    assert!(grad > 0.0, "{grad}");
}

/// The Tikhonov fit equals the normal equations `(ΦₛᵀΦₛ + λ²D) x = Φₛᵀy` (D = 1 on the
/// operators, 0 on the offset) solved here at the λ it chose, and that λ is a local
/// minimum of the GCV function computed here from the explicit hat matrix.
#[test]
fn regularised_fit_is_the_tikhonov_solution_at_the_gcv_minimum() {
    use control::identify::{PiProblem, WeightsMethod};
    let u: Vec<f64> = held_then_growing(-90.0, 90.0)
        .into_iter()
        .step_by(4)
        .collect();
    let r = uniform_thresholds(12, 180.0).unwrap();
    let q: Vec<f64> = (0..12).map(|i| 0.1 * (-(i as f64) / 4.0).exp()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = Normal::new(0.0, 0.5).unwrap();
    let y: Vec<f64> = one_sided_pi(&u, &r, &q, -90.0, 2.0)
        .iter()
        .map(|v| v + noise.sample(&mut rng))
        .collect();
    let s = PiProblem {
        u: &u,
        y: &y,
        thresholds: &r,
        start: -90.0,
        offset: true,
    }
    .solve(WeightsMethod::Regularised)
    .unwrap();
    let lambda = s.lambda.unwrap();
    let p = r.len() + 1;
    let mut phi = DMatrix::from_element(u.len(), p, 1.0);
    for (j, &rj) in r.iter().enumerate() {
        let mut w = -90.0;
        for (k, &uk) in u.iter().enumerate() {
            w = (uk - rj).max(uk.min(w));
            phi[(k, j + 1)] = w;
        }
    }
    let norms: Vec<f64> = (0..p).map(|j| phi.column(j).norm()).collect();
    for j in 0..p {
        phi.column_mut(j).unscale_mut(norms[j]);
    }
    let yv = DVector::from_column_slice(&y);
    let penalty = |l: f64| DMatrix::from_fn(p, p, |i, j| if i == j && i > 0 { l * l } else { 0.0 });
    let gram = phi.tr_mul(&phi);
    let xs = (&gram + penalty(lambda))
        .lu()
        .solve(&phi.tr_mul(&yv))
        .unwrap();
    assert!((s.offset - xs[0] / norms[0]).abs() < 1e-6 * s.offset.abs().max(1.0));
    for (j, w) in s.fit.model.weights().iter().enumerate() {
        let expect = xs[j + 1] / norms[j + 1];
        assert!(
            (w - expect).abs() < 1e-6 * expect.abs().max(1e-3),
            "{w} vs {expect}"
        );
    }
    let gcv = |l: f64| {
        let inv = (&gram + penalty(l)).try_inverse().unwrap();
        let hat = &phi * inv * phi.transpose();
        let resid = &yv - &hat * &yv;
        resid.norm_squared() / (u.len() as f64 - hat.trace()).powi(2)
    };
    let g0 = gcv(lambda);
    assert!(
        g0 <= gcv(lambda * 1.3) && g0 <= gcv(lambda / 1.3),
        "λ = {lambda}"
    );
}

/// The oscillation measure and the automatic choice: Table 1 (q_9 = −0.017) is plain;
/// a truth with large alternating weights makes the plain fit oscillate so much that
/// the monotone fit would cost far more than 1.25× its RMSE, and `auto` takes the
/// regularised fit; a mildly negative weight under heavy noise costs the monotone fit
/// little, and `auto` takes it. Each branch is checked against the plain and monotone
/// fits solved here.
#[test]
fn auto_weights_follow_the_oscillation_and_the_monotone_cost() {
    use control::identify::{
        MONOTONE_MAX_COST, OSCILLATION_SHARE, PiProblem, WeightsMethod, negative_weight_share,
    };
    let table1 = PrandtlIshlinskii::ming2018_table1();
    let share = negative_weight_share(table1.weights());
    assert!((share - 0.017 / 1.7044).abs() < 1e-3 && share < OSCILLATION_SHARE);
    assert_eq!(negative_weight_share(&[1.0, -1.0, 1.0, -1.0]), 0.5);
    assert_eq!(negative_weight_share(&[-1.0, 1.0]), 0.0);
    assert_eq!(negative_weight_share(&[]), 0.0);
    let u = held_then_growing(-90.0, 90.0);
    let r = uniform_thresholds(8, 180.0).unwrap();
    let problem = |y| PiProblem {
        u: &u,
        y,
        thresholds: &r,
        start: -90.0,
        offset: true,
    };
    let smooth = one_sided_pi(
        &u,
        &r,
        &[0.2, 0.1, 0.08, 0.06, 0.05, 0.04, 0.03, 0.02],
        -90.0,
        0.0,
    );
    let a = problem(&smooth).solve_auto().unwrap();
    assert_eq!(a.solution.method, WeightsMethod::Plain);
    assert!(a.reason.contains("do not oscillate"), "{}", a.reason);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut noisy = |q: &[f64], sigma: f64| -> Vec<f64> {
        let noise = Normal::new(0.0, sigma).unwrap();
        one_sided_pi(&u, &r, q, -90.0, 0.0)
            .iter()
            .map(|v| v + noise.sample(&mut rng))
            .collect()
    };
    let wild = noisy(&[0.2, 0.5, -0.4, 0.3, -0.2, 0.1, 0.05, 0.02], 0.05);
    let mild = noisy(&[0.2, 0.1, 0.08, -0.06, 0.06, 0.04, 0.03, 0.02], 2.0);
    for (y, expect) in [
        (&wild, WeightsMethod::Regularised),
        (&mild, WeightsMethod::Monotone),
    ] {
        let p = problem(y);
        let plain = p.solve(WeightsMethod::Plain).unwrap();
        let mono = p.solve(WeightsMethod::Monotone).unwrap();
        let cost = mono.fit.rmse / plain.fit.rmse;
        let auto = p.solve_auto().unwrap();
        println!("{expect:?}: monotone cost {cost:.3}; {}", auto.reason);
        assert!(auto.plain_negative_share > OSCILLATION_SHARE);
        assert_eq!(auto.solution.method, expect, "{}", auto.reason);
        assert_eq!(cost <= MONOTONE_MAX_COST, expect == WeightsMethod::Monotone);
        assert!(auto.reason.contains("oscillate"), "{}", auto.reason);
        if expect == WeightsMethod::Monotone {
            assert_eq!(auto.solution.fit.model.weights(), mono.fit.model.weights());
        }
    }
}
