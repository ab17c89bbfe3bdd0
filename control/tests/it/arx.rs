//! Tests: the ARX fit from several inputs against systems written out here, with
//! their coefficients, their responses and their errors.

use control::identify::{ArxError, arx_fit};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn white(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
}

/// `y(k) = Σ_j b_j u(k − j) − Σ_{j≥1} a_j y(k − j)`.
fn filter(a: &[f64], b: &[f64], u: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; u.len()];
    for k in 0..u.len() {
        let mut v: f64 = b
            .iter()
            .enumerate()
            .filter(|(j, _)| k >= *j)
            .map(|(j, bj)| bj * u[k - j])
            .sum();
        for (j, aj) in a.iter().enumerate().skip(1) {
            if k >= j {
                v -= aj * y[k - j];
            }
        }
        y[k] = v;
    }
    y
}

/// Two inputs through a common lightly damped pair and a real pole (the poles of a
/// shared structure), different numerators. Noise-free: the coefficients come back
/// to rounding (observed 4.7e-12; bound 1e-9), and each path runs as its filter.
#[test]
fn arx_recovers_two_paths_through_shared_poles() {
    // (1 − 1.8 q⁻¹ + 0.9 q⁻²)(1 − 0.5 q⁻¹)
    let a = [1.0, -2.3, 1.8, -0.45];
    let b1 = [0.0, 0.2, -0.1, 0.05];
    let b2 = [0.0, -0.05, 0.3, 0.0];
    let n = 5000;
    let (u1, u2) = (white(n, 1), white(n, 2));
    let y: Vec<f64> = filter(&a, &b1, &u1)
        .iter()
        .zip(filter(&a, &b2, &u2))
        .map(|(p, q)| p + q)
        .collect();
    let fit = arx_fit(&[&u1, &u2], &y, 3, 1, 1e-3).unwrap();
    let worst = fit
        .a
        .iter()
        .zip(&a)
        .chain(fit.b[0].iter().zip(&b1))
        .chain(fit.b[1].iter().zip(&b2))
        .map(|(g, w)| (g - w).abs())
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-9, "worst coefficient error {worst}");
    assert!(fit.equation_error_rms < 1e-9, "{}", fit.equation_error_rms);
    let probe = white(300, 3);
    let want = filter(&a, &b2, &probe);
    for (k, (g, w)) in fit.paths[1].dlsim(&probe).iter().zip(&want).enumerate() {
        assert!((g - w).abs() < 1e-9, "sample {k}: {g} vs {w}");
    }
}

/// With white equation noise of σ = 0.01 (the ARX model's own noise), least squares
/// is consistent: the coefficients land within a few standard errors. Observed worst
/// error 1.4e-4 over the six coefficients with 20 000 samples, equation error RMS
/// 0.01002; bounds 0.01 and 0.001.
#[test]
fn arx_with_equation_noise_stays_near_the_truth() {
    let a = [1.0, -1.5, 0.7];
    let b = [0.4, 0.1, -0.2];
    let n = 20_000;
    let u = white(n, 4);
    let e = white(n, 5);
    // A(q) y = B(q) u + e.
    let drive: Vec<f64> = (0..n)
        .map(|k| {
            b.iter()
                .enumerate()
                .filter(|(j, _)| k >= *j)
                .map(|(j, bj)| bj * u[k - j])
                .sum::<f64>()
                + 0.01 * e[k]
        })
        .collect();
    let y = filter(&a, &[1.0], &drive);
    let fit = arx_fit(&[&u], &y, 2, 0, 1e-3).unwrap();
    let worst = fit
        .a
        .iter()
        .zip(&a)
        .chain(fit.b[0].iter().zip(&b))
        .map(|(g, w)| (g - w).abs())
        .fold(0.0f64, f64::max);
    assert!(worst < 0.01, "worst coefficient error {worst}");
    assert!(
        (fit.equation_error_rms - 0.01).abs() < 1e-3,
        "{}",
        fit.equation_error_rms
    );
}

#[test]
fn arx_refuses_what_it_cannot_fit_and_names_the_field() {
    let u = white(1000, 6);
    let y = filter(&[1.0, -0.5], &[0.0, 1.0], &u);
    assert_eq!(
        arx_fit(&[&u], &y, 0, 1, 1e-3).unwrap_err(),
        ArxError::Order(0)
    );
    assert_eq!(
        arx_fit(&[&u], &y, 2, 2, 1e-3).unwrap_err(),
        ArxError::RelativeDegree(2)
    );
    let short = &u[..999];
    assert!(arx_fit(&[short], &y, 2, 1, 1e-3)
        .unwrap_err()
        .to_string()
        .contains("field `inputs[0]`: 999 samples is not allowed (allowed: as many samples as `y` (1000))"));
    let still = vec![1.0; 1000];
    assert_eq!(
        arx_fit(&[&u, &vec![0.0; 1000]], &y, 2, 1, 1e-3).unwrap_err(),
        ArxError::Singular { unknowns: 6 }
    );
    let mut bad = u.clone();
    bad[10] = f64::NAN;
    assert!(matches!(
        arx_fit(&[&still, &bad], &y, 2, 1, 1e-3).unwrap_err(),
        ArxError::NotFinite { ref field, index: 10 } if field == "inputs[1]"
    ));
}
