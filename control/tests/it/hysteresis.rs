//! Tests: the play operator and the classical and modified Prandtl-Ishlinskii models,
//! checked against the closed-form loading and reversal curves of the play operator.

use control::hysteresis::{
    Hysteresis, HysteresisError, ModifiedPrandtlIshlinskii, PlayState, PrandtlIshlinskii,
    StateMismatch, UniformThresholdsError, operator_matrix, play, uniform_thresholds,
};
use proptest::prelude::*;

const TABLE1_Q: [f64; 10] = [
    0.8353, 0.1803, 0.0636, 0.0821, 0.0665, 0.0653, 0.0534, 0.0756, -0.0170, 0.2653,
];

fn ramp(from: f64, to: f64, n: usize) -> Vec<f64> {
    (0..=n)
        .map(|k| from + (to - from) * k as f64 / n as f64)
        .collect()
}

#[test]
fn table1_matches_the_paper() {
    let h = PrandtlIshlinskii::ming2018_table1();
    assert_eq!(h.weights(), &TABLE1_Q);
    assert_eq!(
        h.thresholds(),
        uniform_thresholds(10, 5.0).unwrap().as_slice()
    );
    assert_eq!(h.thresholds()[9], 4.5);
    assert_eq!(h.len(), 10);
}

#[test]
fn uniform_thresholds_follow_eq5() {
    let r = uniform_thresholds(4, 2.0).unwrap();
    assert_eq!(r, vec![0.0, 0.5, 1.0, 1.5]);
    assert_eq!(
        uniform_thresholds(0, 1.0),
        Err(UniformThresholdsError::Count)
    );
    assert_eq!(
        uniform_thresholds(3, 0.0),
        Err(UniformThresholdsError::Amplitude(0.0))
    );
    assert!(uniform_thresholds(3, f64::NAN).is_err());
}

/// From the zero state a monotone rise gives the initial loading curve
/// `w = Σ q_i max(u − r_i, 0)`; a fall from `u_max` then gives `Σ q_i min(u, u_max − r_i)`.
#[test]
fn loading_and_reversal_curves_match_closed_form() {
    let h = PrandtlIshlinskii::ming2018_table1();
    let rise = ramp(0.0, 5.0, 1000);
    let fall = ramp(5.0, -5.0, 2000);
    let mut u = rise.clone();
    u.extend_from_slice(&fall[1..]);
    let w = h.evaluate(&u);
    for (k, &uk) in u.iter().enumerate() {
        let expected: f64 = if k <= 1000 {
            h.thresholds()
                .iter()
                .zip(h.weights())
                .map(|(r, q)| q * (uk - r).max(0.0))
                .sum()
        } else {
            h.thresholds()
                .iter()
                .zip(h.weights())
                .map(|(r, q)| q * uk.min(5.0 - r))
                .sum()
        };
        assert!(
            (w[k] - expected).abs() < 1e-12,
            "k = {k}: {} vs {expected}",
            w[k]
        );
    }
    // After a full fall to -5 every operator equals u, so w = -5 Σ q.
    let total: f64 = TABLE1_Q.iter().sum();
    assert!((w.last().unwrap() + 5.0 * total).abs() < 1e-12);
}

#[test]
fn step_matches_evaluate_and_operator_matrix() {
    let h = PrandtlIshlinskii::ming2018_table1();
    let u: Vec<f64> = (0..3000)
        .map(|k| {
            let t = k as f64 * 1e-3;
            5.0 * (0.7 * t).sin() * (0.2 * t).cos() + 0.3 * (13.0 * t).sin()
        })
        .collect();
    let batch = h.evaluate(&u);
    let mut s = h.new_state();
    for (k, &uk) in u.iter().enumerate() {
        assert_eq!(h.step(&mut s, uk), batch[k]);
    }
    let m = operator_matrix(h.thresholds(), &u).unwrap();
    assert_eq!(m.shape(), (u.len(), 10));
    let q = nalgebra::DVector::from_column_slice(h.weights());
    let via_matrix = &m * q;
    for k in 0..u.len() {
        assert!((via_matrix[k] - batch[k]).abs() < 1e-12);
    }
    // The state's outputs are the matrix's last row.
    for i in 0..10 {
        assert_eq!(s.outputs()[i], m[(u.len() - 1, i)]);
    }
}

#[test]
fn save_and_restore_state() {
    let h = PrandtlIshlinskii::ming2018_table1();
    let mut s = h.new_state();
    for &u in &[1.0, 4.0, 2.0, 3.0] {
        h.step(&mut s, u);
    }
    let saved = s.clone();
    let a: Vec<f64> = [0.5, 4.9, -1.0]
        .iter()
        .map(|&u| h.step(&mut s, u))
        .collect();
    s.copy_from(&saved).unwrap();
    let b: Vec<f64> = [0.5, 4.9, -1.0]
        .iter()
        .map(|&u| h.step(&mut s, u))
        .collect();
    assert_eq!(a, b);
    assert_eq!(
        s.copy_from(&PlayState::zeros(3)),
        Err(StateMismatch {
            expected: 10,
            got: 3
        })
    );
    s.reset();
    assert!(s.outputs().iter().all(|&w| w == 0.0));
}

#[test]
fn modified_pi_adds_the_cubic_polynomial() {
    let r = vec![0.0, 0.25, 0.5];
    let p = vec![0.6, 0.2, -0.1];
    let m = ModifiedPrandtlIshlinskii::new(0.3, 0.8, r.clone(), p.clone()).unwrap();
    assert_eq!((m.a1(), m.a2(), m.len()), (0.3, 0.8, 3));
    let y = ramp(0.0, 1.0, 100);
    let v = m.evaluate(&y);
    for (k, &yk) in y.iter().enumerate() {
        let ops: f64 = r.iter().zip(&p).map(|(r, p)| p * (yk - r).max(0.0)).sum();
        let expected = 0.3 * yk.powi(3) + 0.8 * yk + ops;
        assert!((v[k] - expected).abs() < 1e-12);
    }
    // The trait gives the same answers as the inherent methods.
    let dynm: &dyn Hysteresis = &m;
    let mut s = dynm.new_state();
    let last = y.iter().map(|&yk| dynm.step(&mut s, yk)).last().unwrap();
    assert_eq!(last, *v.last().unwrap());
}

#[test]
fn validation_names_the_field() {
    use HysteresisError as E;
    assert_eq!(PrandtlIshlinskii::new(vec![], vec![]), Err(E::Empty));
    assert_eq!(
        PrandtlIshlinskii::new(vec![0.0, 1.0], vec![1.0]),
        Err(E::LengthMismatch {
            thresholds: 2,
            weights: 1
        })
    );
    assert_eq!(
        PrandtlIshlinskii::new(vec![-0.5, 1.0], vec![1.0, 1.0]),
        Err(E::NegativeThreshold {
            index: 0,
            value: -0.5
        })
    );
    assert_eq!(
        PrandtlIshlinskii::new(vec![0.0, 1.0, 1.0], vec![1.0; 3]),
        Err(E::NotIncreasing {
            index: 2,
            value: 1.0,
            previous: 1.0
        })
    );
    assert_eq!(
        PrandtlIshlinskii::new(vec![0.0, 1.0], vec![1.0, f64::INFINITY]),
        Err(E::NotFinite {
            field: "weights",
            index: 1
        })
    );
    assert_eq!(
        ModifiedPrandtlIshlinskii::new(f64::NAN, 1.0, vec![0.0], vec![1.0]),
        Err(E::NotFinite {
            field: "a1",
            index: 0
        })
    );
    let msg = PrandtlIshlinskii::new(vec![0.0, 1.0], vec![1.0])
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("`weights`") && msg.contains("allowed"),
        "{msg}"
    );
    assert!(operator_matrix(&[0.0, f64::NAN], &[1.0]).is_err());
}

proptest! {
    /// Eq. (2) of 000 keeps the output in the band [u − r, u], and repeating an
    /// input sample changes nothing (rate independence).
    #[test]
    fn play_band_and_idempotence(u in -10.0..10.0f64, w in -10.0..10.0f64, r in 0.0..5.0f64) {
        let y = play(u, w, r);
        prop_assert!(y <= u && y >= u - r);
        prop_assert_eq!(play(u, y, r), y);
        // Inside the band the operator does not move.
        if w <= u && w >= u - r {
            prop_assert_eq!(y, w);
        }
    }

    /// Wiping out: once a periodic input has reached its global maximum and minimum,
    /// the output is periodic with the input's period.
    #[test]
    fn periodic_input_gives_a_closed_loop(amp in 0.5..6.0f64, bias in -2.0..2.0f64) {
        let h = PrandtlIshlinskii::ming2018_table1();
        let n = 200;
        let u: Vec<f64> = (0..3 * n)
            .map(|k| bias + amp * (2.0 * std::f64::consts::PI * k as f64 / n as f64).sin())
            .collect();
        let w = h.evaluate(&u);
        for k in n..2 * n {
            prop_assert!((w[k] - w[k + n]).abs() < 1e-12);
        }
    }
}
