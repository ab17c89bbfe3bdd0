//! Tests: transfer functions, state-space forms, ZOH discretisation, frequency
//! responses, Bode data and poles, against closed forms.

use std::f64::consts::PI;

use control::linear::{
    ContinuousSs, DiscreteSs, FreqResponse, LogSpaceError, TfError, TransferFunction, bode,
    c2d_zoh, eigenvalues, log_space,
};
use nalgebra::{Complex, DMatrix, DVector};

fn j(w: f64) -> Complex<f64> {
    Complex::new(0.0, w)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn from_factors_expands_products() {
    // 2 (s + 1)(s^2 + 3 s + 5) = 2 s^3 + 8 s^2 + 16 s + 10.
    let tf = TransferFunction::from_factors(2.0, &[&[1.0, 1.0], &[1.0, 3.0, 5.0]], &[&[1.0, 4.0]])
        .unwrap();
    assert_eq!(tf.num(), &[2.0, 8.0, 16.0, 10.0]);
    assert_eq!(tf.den(), &[1.0, 4.0]);
    assert!(close(tf.dc_gain().unwrap(), 2.5, 1e-15));
    let z = tf.zeros().unwrap();
    assert!(
        z.iter()
            .any(|r| (r - Complex::new(-1.0, 0.0)).norm() < 1e-12)
    );
    assert!(
        z.iter()
            .any(|r| (r - Complex::new(-1.5, (5.0f64 - 2.25).sqrt())).norm() < 1e-12)
    );
}

#[test]
fn construction_errors_name_the_field() {
    assert_eq!(
        TransferFunction::new(vec![1.0], vec![0.0, 0.0]),
        Err(TfError::ZeroDenominator)
    );
    assert_eq!(
        TransferFunction::new(vec![], vec![1.0]),
        Err(TfError::Empty { field: "num" })
    );
    assert_eq!(
        TransferFunction::new(vec![1.0, f64::NAN], vec![1.0]),
        Err(TfError::NotFinite {
            field: "num",
            index: 1
        })
    );
    let integ = TransferFunction::new(vec![1.0], vec![1.0, 0.0]).unwrap();
    assert_eq!(integ.dc_gain(), Err(TfError::PoleAtOrigin));
    let improper = TransferFunction::new(vec![1.0, 0.0, 1.0], vec![1.0, 2.0]).unwrap();
    let e = improper.to_state_space().unwrap_err();
    assert_eq!(
        e,
        TfError::Improper {
            num_degree: 2,
            den_degree: 1
        }
    );
    assert!(e.to_string().contains("num"));
}

#[test]
fn state_space_form_matches_transfer_function() {
    // Strictly proper and biproper, with a leading coefficient that is not 1.
    for num in [vec![3.0, -2.0, 7.0], vec![-0.5, 2.0, 1.0, 4.0]] {
        let tf = TransferFunction::new(num, vec![2.0, 3.0, 5.0, 11.0]).unwrap();
        let ss = tf.to_state_space().unwrap();
        assert_eq!(ss.order(), 3);
        // Controllable canonical form: first row holds the monic denominator.
        assert_eq!(ss.a()[(0, 0)], -1.5);
        assert_eq!(ss.a()[(1, 0)], 1.0);
        assert_eq!(ss.b()[0], 1.0);
        for w in [0.1, 1.0, 3.7, 40.0] {
            let (g1, g2) = (tf.eval(j(w)), ss.eval(j(w)));
            assert!(
                (g1 - g2).norm() < 1e-12 * (1.0 + g1.norm()),
                "w = {w}: {g1} vs {g2}"
            );
        }
        assert!(close(ss.dc_gain().unwrap(), tf.dc_gain().unwrap(), 1e-12));
        let balanced = ss.balanced();
        assert!((balanced.eval(j(2.0)) - tf.eval(j(2.0))).norm() < 1e-12);
    }
    // Biproper: D is the ratio of leading coefficients.
    let tf = TransferFunction::new(vec![-0.5, 2.0, 1.0, 4.0], vec![2.0, 3.0, 5.0, 11.0]).unwrap();
    assert_eq!(tf.to_state_space().unwrap().d(), -0.25);
    // A static gain.
    let k = TransferFunction::new(vec![6.0], vec![3.0])
        .unwrap()
        .to_state_space()
        .unwrap();
    assert_eq!(k.d(), 2.0);
    assert!((k.eval(j(5.0)) - Complex::new(2.0, 0.0)).norm() < 1e-15);
}

#[test]
fn modes_of_second_order_factors() {
    // wn = 100 rad/s, zeta = 0.1 and wn = 2000, zeta = 0.7, plus a real pole.
    let tf = TransferFunction::from_factors(
        1.0,
        &[],
        &[&[1.0, 20.0, 1e4], &[1.0, 2800.0, 4e6], &[1.0, 50.0]],
    )
    .unwrap();
    let m = tf.modes().unwrap();
    assert_eq!(m.len(), 2);
    assert!(close(m[0].freq_hz, 100.0 / (2.0 * PI), 1e-10));
    assert!(close(m[0].zeta, 0.1, 1e-12));
    assert!(close(m[1].freq_hz, 2000.0 / (2.0 * PI), 1e-9));
    assert!(close(m[1].zeta, 0.7, 1e-12));
    assert_eq!(tf.poles().unwrap().len(), 5);
}

#[test]
fn zoh_first_order_closed_form() {
    // G(s) = k / (s + p): Ad = e^{-pT}, Bd·Cd = k (1 - e^{-pT}) / p.
    let (k, p, ts) = (3.0, 250.0, 1e-3);
    let ss = TransferFunction::new(vec![k], vec![1.0, p])
        .unwrap()
        .to_state_space()
        .unwrap();
    let d = c2d_zoh(&ss, ts).unwrap();
    let e = (-p * ts).exp();
    assert!(close(d.a_flat()[0], e, 1e-15));
    assert!(close(
        d.b_flat()[0] * d.c_flat()[0],
        k * (1.0 - e) / p,
        1e-15
    ));
    assert!(close(d.dc_gain().unwrap(), k / p, 1e-14));
    assert_eq!(d.ts_s(), ts);
}

#[test]
fn zoh_second_order_closed_forms() {
    let ts = 0.01;
    // Double integrator: Ad = [[1, T], [0, 1]], Bd = [T^2/2, T].
    let ss = ContinuousSs::new(
        DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]),
        DVector::from_row_slice(&[0.0, 1.0]),
        DVector::from_row_slice(&[1.0, 0.0]),
        0.0,
    )
    .unwrap();
    let d = c2d_zoh(&ss, ts).unwrap();
    let expect_a = [1.0, ts, 0.0, 1.0];
    for (x, y) in d.a_flat().iter().zip(expect_a) {
        assert!(close(*x, y, 1e-15));
    }
    assert!(close(d.b_flat()[0], ts * ts / 2.0, 1e-17));
    assert!(close(d.b_flat()[1], ts, 1e-16));

    // Damped oscillator A = [[σ, ω], [-ω, σ]]: e^{AT} = e^{σT} [[cos ωT, sin ωT], [-sin ωT, cos ωT]].
    let (sigma, omega) = (-30.0, 400.0);
    let a = DMatrix::from_row_slice(2, 2, &[sigma, omega, -omega, sigma]);
    let b = DVector::from_row_slice(&[0.0, 1.0]);
    let ss = ContinuousSs::new(
        a.clone(),
        b.clone(),
        DVector::from_row_slice(&[1.0, 0.0]),
        0.0,
    )
    .unwrap();
    let d = c2d_zoh(&ss, ts).unwrap();
    let (c, s, g) = ((omega * ts).cos(), (omega * ts).sin(), (sigma * ts).exp());
    let expect_a = [g * c, g * s, -g * s, g * c];
    for (x, y) in d.a_flat().iter().zip(expect_a) {
        assert!(close(*x, y, 1e-14), "{x} vs {y}");
    }
    // Bd = A^-1 (Ad - I) B.
    let ad = d.a();
    let bd = a.lu().solve(&((ad - DMatrix::identity(2, 2)) * b)).unwrap();
    for (x, y) in d.b_flat().iter().zip(bd.iter()) {
        assert!(close(*x, *y, 1e-15));
    }
    // ZOH preserves the DC gain of a stable system.
    assert!(close(d.dc_gain().unwrap(), ss.dc_gain().unwrap(), 1e-14));
}

#[test]
fn zoh_poles_are_exponentials_of_continuous_poles() {
    let tf =
        TransferFunction::from_factors(5e6, &[&[1.0, 3e3]], &[&[1.0, 800.0], &[1.0, 600.0, 2.5e7]])
            .unwrap();
    let ts = 1e-4;
    let d = c2d_zoh(&tf.to_state_space().unwrap().balanced(), ts).unwrap();
    let zp = d.poles().unwrap();
    for p in tf.poles().unwrap() {
        let z = (p * ts).exp();
        assert!(
            zp.iter().any(|q| (q - z).norm() < 1e-12),
            "{z} missing in {zp:?}"
        );
    }
    assert!(close(
        d.dc_gain().unwrap(),
        tf.dc_gain().unwrap(),
        1e-12 * tf.dc_gain().unwrap()
    ));
    assert!(d.is_stable().unwrap());
}

#[test]
fn zoh_rejects_bad_sample_time() {
    let ss = TransferFunction::new(vec![1.0], vec![1.0, 1.0])
        .unwrap()
        .to_state_space()
        .unwrap();
    assert!(c2d_zoh(&ss, 0.0).is_err());
    assert!(c2d_zoh(&ss, f64::NAN).is_err());
}

fn first_order_discrete(p: f64, ts: f64) -> DiscreteSs {
    DiscreteSs::new(vec![vec![p]], vec![1.0 - p], vec![1.0], 0.0, ts).unwrap()
}

#[test]
fn discrete_frequency_response_closed_form() {
    // G(z) = (1 - p) / (z - p) at z = e^{jωT}.
    let (p, ts) = (0.8, 1e-3);
    let g = first_order_discrete(p, ts);
    for f in [1.0, 50.0, 249.0, 499.0] {
        let z = Complex::from_polar(1.0, 2.0 * PI * f * ts);
        let expect = Complex::new(1.0 - p, 0.0) / (z - p);
        assert!((g.freq_response(f) - expect).norm() < 1e-14);
        assert!((FreqResponse::freq_response(&g, f) - expect).norm() < 1e-14);
    }
    // The sensor form delays only the feedthrough.
    let gd = DiscreteSs::new(vec![vec![p]], vec![1.0 - p], vec![1.0], 0.5, ts).unwrap();
    let z = Complex::from_polar(1.0, 0.3);
    let strict = Complex::new(1.0 - p, 0.0) / (z - p);
    assert!((gd.eval_z(z) - (strict + 0.5)).norm() < 1e-14);
    assert!((gd.eval_z_sensor(z) - (strict + 0.5 / z)).norm() < 1e-14);
}

#[test]
fn bode_phase_is_unwrapped() {
    // A 10-sample delay line: phase = -360 f Ts 10 degrees, far past -180.
    let n = 10;
    let mut a = vec![vec![0.0; n]; n];
    for i in 1..n {
        a[i][i - 1] = 1.0;
    }
    let mut b = vec![0.0; n];
    b[0] = 1.0;
    let mut c = vec![0.0; n];
    c[n - 1] = 1.0;
    let ts = 1e-3;
    let delay = DiscreteSs::new(a, b, c, 0.0, ts).unwrap();
    let freqs = log_space(1.0, 499.0, 400).unwrap();
    let pts = bode(&delay, &freqs);
    for p in &pts {
        assert!(close(p.mag_db, 0.0, 1e-9));
        let expect = -360.0 * p.freq_hz * ts * n as f64;
        assert!(
            close(p.phase_deg, expect, 1e-8),
            "{} vs {expect}",
            p.phase_deg
        );
    }
    assert!(pts.last().unwrap().phase_deg < -1700.0);

    // Continuous third-order lag: phase goes to -270°, not +90°.
    let tf = TransferFunction::new(vec![1.0], vec![1.0, 3.0, 3.0, 1.0]).unwrap();
    let pts = bode(&tf, &log_space(0.001, 100.0, 300).unwrap());
    let last = pts.last().unwrap();
    let w = 2.0 * PI * 100.0;
    assert!(close(last.phase_deg, -3.0 * w.atan().to_degrees(), 1e-9));
    assert!(close(last.mag_db, -30.0 * (1.0 + w * w).log10(), 1e-9));
}

#[test]
fn log_space_endpoints_and_errors() {
    let f = log_space(10.0, 1000.0, 3).unwrap();
    assert_eq!(f[0], 10.0);
    assert!(close(f[1], 100.0, 1e-12));
    assert_eq!(f[2], 1000.0);
    assert_eq!(log_space(1.0, 2.0, 1).unwrap(), vec![1.0]);
    assert!(log_space(1.0, 2.0, 0).unwrap().is_empty());
    assert_eq!(
        log_space(0.0, 2.0, 5),
        Err(LogSpaceError::Bound {
            field: "f0_hz",
            value: 0.0
        })
    );
}

#[test]
fn discrete_poles_radius_and_stability() {
    // Companion of (z - 0.5)(z^2 - 1.2 z + 0.85): |pair| = sqrt(0.85).
    // (z - 0.5)(z^2 - 1.2 z + 0.85) = z^3 - 1.7 z^2 + 1.45 z - 0.425.
    let g = DiscreteSs::new(
        vec![
            vec![1.7, -1.45, 0.425],
            vec![1.0, 0.0, 0.0],
            vec![0.0, 1.0, 0.0],
        ],
        vec![1.0, 0.0, 0.0],
        vec![0.0, 0.0, 1.0],
        0.0,
        1.0,
    )
    .unwrap();
    let p = g.poles().unwrap();
    assert!((p[0] - Complex::new(0.6, 0.7)).norm() < 1e-12, "{p:?}");
    assert!((p[1] - Complex::new(0.6, -0.7)).norm() < 1e-12);
    assert!((p[2] - Complex::new(0.5, 0.0)).norm() < 1e-12);
    assert!(close(g.spectral_radius().unwrap(), 0.85f64.sqrt(), 1e-12));
    assert!(g.is_stable().unwrap());
    assert!(!first_order_discrete(1.0, 1.0).is_stable().unwrap());
    assert!(eigenvalues(&DMatrix::zeros(2, 3)).is_err());
}
