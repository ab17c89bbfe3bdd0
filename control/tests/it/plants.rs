//! Tests: the papers' plants as printed, the sanity check that flags 000's
//! model, its minimal repair, and 001's P_m.

use std::f64::consts::PI;

use control::linear::{
    DiscreteSs, RepairError, RepairSpec, c2d_zoh, log_space, repair_dc_gain_stable,
};
use control::plants::{
    Finding, MING2018_STATED_DC_GAIN, MING2018_TS_S, YANG2014_TS_S, ming2018_printed,
    ming2018_repaired, sanity_check, yang2014_pm, yang2014_pm_discrete,
};
use nalgebra::{Complex, DMatrix, DVector};

#[test]
fn ming2018_printed_is_unstable_with_wrong_dc_gain() {
    let g = ming2018_printed();
    assert_eq!(g.order(), 6);
    assert_eq!(g.ts_s(), MING2018_TS_S);
    let p = g.poles().unwrap();
    assert!((p[0] - Complex::new(1.00097, 0.0)).norm() < 1e-5, "{p:?}");
    assert!(!g.is_stable().unwrap());
    let dc = g.dc_gain().unwrap();
    assert!((dc + 5.04).abs() < 1e-6, "{dc}");

    let report = sanity_check(&g, Some(MING2018_STATED_DC_GAIN));
    assert!(!report.is_ok());
    assert_eq!(report.findings.len(), 2, "{report:?}");
    match report.findings[0] {
        Finding::Unstable {
            eigenvalue,
            magnitude,
        } => {
            assert!((eigenvalue.re - 1.00097).abs() < 1e-5 && eigenvalue.im == 0.0);
            assert!(magnitude > 1.0);
        }
        f => panic!("expected an unstable pole first, got {f:?}"),
    }
    match report.findings[1] {
        Finding::DcGainMismatch { stated, actual } => {
            assert_eq!(stated, 0.84);
            assert!((actual + 5.04).abs() < 1e-6);
        }
        f => panic!("expected a DC gain mismatch, got {f:?}"),
    }
}

#[test]
fn ming2018_repaired_meets_the_stated_gain_and_is_stable() {
    let printed = ming2018_printed();
    let repaired = ming2018_repaired();
    assert!((repaired.dc_gain().unwrap() - 0.84).abs() < 0.001);
    let rho = repaired.spectral_radius().unwrap();
    assert!((rho - 0.99401).abs() < 1e-5, "{rho}");
    assert!(sanity_check(&repaired, Some(MING2018_STATED_DC_GAIN)).is_ok());

    // Only the first row changed, by the independently computed least-norm step.
    let expect = [
        -2.5926e-5, -5.1852e-5, -1.0370e-4, -1.0370e-4, -1.0370e-4, -2.5926e-5,
    ];
    let (a0, a1) = (printed.a_flat(), repaired.a_flat());
    for j in 0..6 {
        let d = a1[j] - a0[j];
        assert!(d.abs() <= 1.1e-4);
        assert!(
            (d - expect[j]).abs() < 1e-8,
            "entry {j}: {d} vs {}",
            expect[j]
        );
    }
    assert_eq!(&a0[6..], &a1[6..]);
    assert_eq!(printed.b_flat(), repaired.b_flat());
    assert_eq!(printed.c_flat(), repaired.c_flat());

    // The repair only moves the near-DC pole: above 20 Hz the magnitude is unchanged.
    for f in log_space(20.0, 0.5 / MING2018_TS_S, 200).unwrap() {
        let db = |g: &DiscreteSs| 20.0 * g.freq_response(f).norm().log10();
        assert!((db(&repaired) - db(&printed)).abs() < 0.3, "{f} Hz");
    }
}

#[test]
fn ming2018_repair_report() {
    let spec = RepairSpec::new(0.84, 0.999, 0).unwrap();
    let r = repair_dc_gain_stable(&ming2018_printed(), &spec).unwrap();
    assert_eq!(r.report.iterations, 0);
    assert_eq!(r.report.active_constraints, 0);
    assert!((r.report.max_abs_change - 1.0370e-4).abs() < 1e-8);
    assert!((r.report.dc_gain - 0.84).abs() < 1e-9);
    assert!((r.report.spectral_radius - 0.99401).abs() < 1e-5);
    assert_eq!(r.model, ming2018_repaired());
}

/// `det(ρI - A - e_r δᵀ)` is affine in δ: its coefficients by n+1 evaluations.
fn affine_det(a: &DMatrix<f64>, rho: f64, r: usize) -> (DVector<f64>, f64) {
    let n = a.nrows();
    let det = |delta: &[f64]| {
        let mut m = DMatrix::identity(n, n) * rho - a;
        for j in 0..n {
            m[(r, j)] -= delta[j];
        }
        m.determinant()
    };
    let base = det(&vec![0.0; n]);
    let grad = DVector::from_fn(n, |j, _| {
        let mut e = vec![0.0; n];
        e[j] = 1.0;
        det(&e) - base
    });
    (grad, base)
}

#[test]
fn ming2018_repair_with_a_tighter_radius_binds_the_real_pole() {
    // With ρ = 0.993 the DC-only step (radius 0.99401) is not enough. At the optimum the
    // real pole sits at z = 0.99, and both conditions are linear in δ:
    // det(I - A') = N / (g* - D) with the DC numerator N fixed, and det(ρI - A') = 0.
    let g = ming2018_printed();
    let rho = 0.993;
    let r = repair_dc_gain_stable(&g, &RepairSpec::new(0.84, rho, 0).unwrap()).unwrap();
    assert!(r.report.iterations >= 1 && r.report.converged);
    assert_eq!(r.report.active_constraints, 1);
    assert!((r.model.dc_gain().unwrap() - 0.84).abs() < 1e-9);
    assert!(r.report.spectral_radius <= rho && r.report.spectral_radius > rho - 1e-6);

    let a = g.a();
    let (w1, d1) = affine_det(&a, 1.0, 0);
    let numerator = d1 * g.dc_gain().unwrap();
    let (w2, d2) = affine_det(&a, rho, 0);
    // Rows: d1 + w1ᵀδ = N / 0.84, d2 + w2ᵀδ = 0.
    let k = DMatrix::from_rows(&[w1.transpose(), w2.transpose()]);
    let rhs = DVector::from_row_slice(&[numerator / 0.84 - d1, -d2]);
    let delta = k.transpose() * (&k * k.transpose()).lu().solve(&rhs).unwrap();
    for j in 0..6 {
        assert!(
            (r.report.delta[j] - delta[j]).abs() < 2e-8,
            "{j}: {:?} vs {delta}",
            r.report.delta
        );
    }
    assert!(r.report.norm_change > 1e-4);
}

#[test]
fn ming2018_repair_at_radius_0_99_binds_the_real_pole_and_a_pair() {
    // Pulling the real pole to 0.99 pushes the 0.97 pair out: both constraints bind.
    let rho = 0.99;
    let r = repair_dc_gain_stable(&ming2018_printed(), &RepairSpec::new(0.84, rho, 0).unwrap())
        .unwrap();
    assert!(r.report.converged);
    assert_eq!(r.report.active_constraints, 2);
    assert!((r.model.dc_gain().unwrap() - 0.84).abs() < 1e-9);
    let p = r.model.poles().unwrap();
    let on_circle: Vec<_> = p.iter().filter(|z| z.norm() > rho - 1e-6).collect();
    assert_eq!(on_circle.len(), 3, "{p:?}");
    assert!(p.iter().all(|z| z.norm() <= rho));
    // The tighter radius costs a larger change than the DC-only repair.
    assert!(r.report.max_abs_change > 1.1e-4);
}

#[test]
fn repair_of_a_complex_pair_matches_the_hand_solution() {
    // p(z) = z² - a1 z - a2 with a1 = 1.6, a2 = -1.02: a complex pair of magnitude
    // sqrt(1.02). With B = e1, C = e1ᵀ the DC gain is 1 / (1 - a1 - a2); |λ|² = -a2.
    // Target DC 2 and radius 0.95: δ1 + δ2 = -0.08 and δ2 >= 1.02 - 0.9025 = 0.1175,
    // whose least-norm solution is δ = (-0.1975, 0.1175) (the DC-only δ = (-0.04, -0.04)
    // would leave |λ|² = 1.06).
    let g = DiscreteSs::new(
        vec![vec![1.6, -1.02], vec![1.0, 0.0]],
        vec![1.0, 0.0],
        vec![1.0, 0.0],
        0.0,
        1.0,
    )
    .unwrap();
    assert!((g.dc_gain().unwrap() - 1.0 / 0.42).abs() < 1e-12);
    let r = repair_dc_gain_stable(&g, &RepairSpec::new(2.0, 0.95, 0).unwrap()).unwrap();
    assert!((r.report.delta[0] + 0.1975).abs() < 1e-7, "{:?}", r.report);
    assert!((r.report.delta[1] - 0.1175).abs() < 1e-7, "{:?}", r.report);
    assert!((r.report.dc_gain - 2.0).abs() < 1e-12);
    assert!(r.report.spectral_radius <= 0.95);
    assert_eq!(r.report.active_constraints, 1);
}

#[test]
fn repair_errors_name_the_field() {
    assert_eq!(
        RepairSpec::new(0.84, 1.0, 0),
        Err(RepairError::MaxRadius(1.0))
    );
    let e = RepairSpec::new(f64::NAN, 0.9, 0).unwrap_err();
    assert!(e.to_string().contains("field `dc_gain`"), "{e}");
    let spec = RepairSpec::new(0.84, 0.99, 7).unwrap();
    assert_eq!(
        repair_dc_gain_stable(&ming2018_printed(), &spec),
        Err(RepairError::Row { row: 7, order: 6 })
    );
    // An integrator has no DC gain to repair.
    let integ = DiscreteSs::new(vec![vec![1.0]], vec![1.0], vec![1.0], 0.0, 1.0).unwrap();
    assert_eq!(
        repair_dc_gain_stable(&integ, &RepairSpec::new(1.0, 0.9, 0).unwrap()),
        Err(RepairError::PoleAtOne)
    );
}

#[test]
fn yang2014_pm_modes_and_dc_gain() {
    let pm = yang2014_pm();
    assert_eq!(pm.num().len(), 6);
    assert_eq!(pm.den().len(), 6);
    // 001 §3.3: "two resonance peaks at 1633 Hz and 1878 Hz ... damping ratios 0.8283 and 0.0426".
    let m = pm.modes().unwrap();
    assert_eq!(m.len(), 2, "{m:?}");
    assert_eq!(m[0].freq_hz.round(), 1633.0);
    assert_eq!((m[0].zeta * 1e4).round() / 1e4, 0.8283);
    assert_eq!(m[1].freq_hz.round(), 1878.0);
    assert_eq!((m[1].zeta * 1e4).round() / 1e4, 0.0426);
    // Closed forms of the printed factors.
    assert!((m[1].freq_hz - 1.393e8f64.sqrt() / (2.0 * PI)).abs() < 1e-8);
    assert!((m[1].zeta - 1005.0 / (2.0 * 1.393e8f64.sqrt())).abs() < 1e-12);
    assert!((m[0].zeta - 1.7e4 / (2.0 * 1.053e8f64.sqrt())).abs() < 1e-12);
    // DC gain: -0.017996 (-1.214e5)(1.568e8)(1.894e9) / (6.208e4 · 1.053e8 · 1.393e8).
    let dc = pm.dc_gain().unwrap();
    let expect = -0.017996 * -1.214e5 * 1.568e8 * 1.894e9 / (6.208e4 * 1.053e8 * 1.393e8);
    assert!((dc - expect).abs() < 1e-12);
    assert!((dc - 0.7125).abs() < 1e-4, "{dc}");
    // P_m is biproper and non-minimum phase (zeros at 1.214e5 and in the right half plane).
    assert!(pm.zeros().unwrap().iter().filter(|z| z.re > 0.0).count() == 3);
}

#[test]
fn yang2014_discrete_matches_continuous() {
    let pm = yang2014_pm();
    let pz = yang2014_pm_discrete();
    assert_eq!(pz.ts_s(), YANG2014_TS_S);
    assert_eq!(pz.order(), 5);
    assert!((pz.d() + 0.017996).abs() < 1e-15);
    assert!((pz.dc_gain().unwrap() - pm.dc_gain().unwrap()).abs() < 1e-10);
    // Poles map by z = e^{s Ts}.
    let zp = pz.poles().unwrap();
    for p in pm.poles().unwrap() {
        let z = (p * YANG2014_TS_S).exp();
        assert!(
            zp.iter().any(|q| (q - z).norm() < 1e-10),
            "{z} not in {zp:?}"
        );
    }
    // ZOH responses from an independent discretisation (SciPy's `cont2discrete` of the
    // expanded polynomials), including the aliasing that a half-sample-delay
    // approximation misses (P_m is biproper, so it does not roll off).
    let reference = [
        (
            1.0,
            Complex::new(0.7125068208876749, -0.0010013554371423074),
        ),
        (
            100.0,
            Complex::new(0.7046121828989896, -0.09970383492837029),
        ),
        (
            1878.0,
            Complex::new(-0.5354493981948348, 0.12306899183295034),
        ),
        (
            5000.0,
            Complex::new(-0.022510695776251494, 0.011349629194978336),
        ),
        (
            9000.0,
            Complex::new(-0.04121123857029787, -0.008971275297024872),
        ),
    ];
    for (f, expect) in reference {
        let got = pz.freq_response(f);
        assert!(
            (got - expect).norm() < 1e-9 * expect.norm(),
            "{f} Hz: {got} vs {expect}"
        );
    }
    // Well below Nyquist it is the continuous model delayed by half a sample.
    let s = Complex::new(0.0, 2.0 * PI * 10.0);
    let half = pm.eval(s) * (-s * YANG2014_TS_S / 2.0).exp();
    assert!((pz.freq_response(10.0) - half).norm() < 1e-4 * half.norm());
    // The unbalanced realisation gives the same discrete model (to rounding).
    let raw = c2d_zoh(&pm.to_state_space().unwrap(), YANG2014_TS_S).unwrap();
    for f in [50.0, 1878.0, 5000.0] {
        let (a, b) = (raw.freq_response(f), pz.freq_response(f));
        assert!((a - b).norm() < 1e-6 * b.norm(), "{f} Hz: {a} vs {b}");
    }
}

#[test]
fn sanity_check_passes_a_plausible_model_and_flags_an_integrator() {
    let g = DiscreteSs::new(vec![vec![0.5]], vec![0.5], vec![1.0], 0.0, 1e-3).unwrap();
    assert!(sanity_check(&g, Some(1.0)).is_ok());
    assert!(sanity_check(&g, None).is_ok());
    let r = sanity_check(&g, Some(1.2));
    assert_eq!(
        r.findings,
        vec![Finding::DcGainMismatch {
            stated: 1.2,
            actual: 1.0
        }]
    );
    let integ = DiscreteSs::new(vec![vec![1.0]], vec![1.0], vec![1.0], 0.0, 1.0).unwrap();
    let r = sanity_check(&integ, None);
    assert!(r.findings.contains(&Finding::DcGainUndefined));
    assert!(matches!(r.findings[0], Finding::Unstable { magnitude, .. } if magnitude == 1.0));
}
