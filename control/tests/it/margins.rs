//! Tests: loop margins against closed forms and against 001 Table 1 (P_m of
//! eq. 19 with the PI, ZV shaper and Smith predictor loops), continuous and at
//! the 20 kHz sample rate.

use std::f64::consts::PI;

use control::linear::{
    DiscretePiTf, FreqGrid, MarginError, Margins, PiTf, ZvTf, discrete_loop_crossings,
    discrete_loop_margins, loop_margins,
};
use control::plants::{YANG2014_TS_S, yang2014_pm, yang2014_pm_discrete};
use nalgebra::Complex;

fn grid() -> FreqGrid {
    FreqGrid::new(0.1, 1e5, 2000).unwrap()
}

/// 001 eq. (5) from P_m's own lightly damped factor s² + 1005 s + 1.393e8.
fn shaper() -> ZvTf {
    let wn = 1.393e8_f64.sqrt();
    let zeta = 1005.0 / (2.0 * wn);
    let k = (-zeta * PI / (1.0 - zeta * zeta).sqrt()).exp();
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    let (a1, a2, t2_s) = (1.0 / (1.0 + k), k / (1.0 + k), PI / wd);
    // Printed in 001 eq. (20): IS = 0.5334 + 0.4666 e^{-2.6641e-4 s}.
    assert!((a1 - 0.53342).abs() < 1e-5, "{a1}");
    assert!((t2_s - 2.6642e-4).abs() < 1e-8, "{t2_s}");
    ZvTf::new(a1, a2, t2_s).unwrap()
}

#[derive(Clone, Copy, Debug)]
enum Loop {
    Pi,
    PiShaper,
    PiShaperSmith,
}

/// The four loops of 001 Table 1 and the independent reference values (GM dB, PM °).
const CASES: [(f64, f64, Loop, f64, f64); 4] = [
    (0.7, 1000.0, Loop::Pi, 7.7198, 110.58),
    (1.2, 3500.0, Loop::Pi, 2.3734, 98.46),
    (1.2, 3500.0, Loop::PiShaper, 12.708, 77.9),
    (1.2, 3500.0, Loop::PiShaperSmith, 14.367, 88.0),
];

fn continuous_margins(kp: f64, ki: f64, kind: Loop) -> Margins {
    let pm = yang2014_pm();
    let c = PiTf::new(kp, ki).unwrap();
    let is = shaper();
    loop_margins(
        |w| {
            let s = Complex::new(0.0, w);
            let (cs, p, sh) = (c.eval(s), pm.eval(s), is.eval(s));
            match kind {
                Loop::Pi => cs * p,
                Loop::PiShaper => cs * sh * p,
                // 001 eq. (10): C_m = C / (1 + C P_m (1 - IS)).
                Loop::PiShaperSmith => cs / (cs * p * (-sh + 1.0) + 1.0) * sh * p,
            }
        },
        &grid(),
    )
}

fn discrete_margins(kp: f64, ki: f64, kind: Loop) -> Margins {
    let ts = YANG2014_TS_S;
    let pz = yang2014_pm_discrete();
    let c = DiscretePiTf::new(kp, ki, ts).unwrap();
    let is = shaper().discretise(ts).unwrap();
    discrete_loop_margins(
        |z| {
            // The plant as the loop sees it under the crate's sensor timing.
            let (cz, p, sh) = (c.eval(z), pz.eval_z_sensor(z), is.eval(z));
            match kind {
                Loop::Pi => cz * p,
                Loop::PiShaper => cz * sh * p,
                Loop::PiShaperSmith => cz / (cz * p * (-sh + 1.0) + 1.0) * sh * p,
            }
        },
        ts,
        &grid(),
    )
    .unwrap()
}

#[test]
fn table1_continuous_margins() {
    for (kp, ki, kind, gm, pm) in CASES {
        let m = continuous_margins(kp, ki, kind);
        assert!(
            (m.gm_db - gm).abs() < 0.01,
            "{kind:?} {kp} {ki}: GM {} vs {gm}",
            m.gm_db
        );
        assert!(
            (m.pm_deg - pm).abs() < 0.1,
            "{kind:?} {kp} {ki}: PM {} vs {pm}",
            m.pm_deg
        );
    }
    // The printed Table 1 values, to their printed digits.
    let printed = [(7.72, 111.0), (2.37, 98.5), (12.7, 77.9), (14.0, 88.0)];
    for ((kp, ki, kind, _, _), (gm, pm)) in CASES.iter().zip(printed) {
        let m = continuous_margins(*kp, *ki, *kind);
        // 001 rounds the Smith predictor's 14.37 dB to "14" and 110.6° to "111°".
        assert!(
            (m.gm_db - gm).abs() < 0.4,
            "{kind:?}: {} vs printed {gm}",
            m.gm_db
        );
        assert!(
            (m.pm_deg - pm).abs() < 0.5,
            "{kind:?}: {} vs printed {pm}",
            m.pm_deg
        );
    }
}

#[test]
fn table1_crossover_frequencies() {
    // The PI loops have their phase crossover just below the 1878 Hz resonance.
    let m = continuous_margins(0.7, 1000.0, Loop::Pi);
    assert!(
        (m.gm_freq_hz.unwrap() - 1869.93).abs() < 0.1,
        "{:?}",
        m.gm_freq_hz
    );
    assert!(
        (m.pm_freq_hz.unwrap() - 130.45).abs() < 0.05,
        "{:?}",
        m.pm_freq_hz
    );
    let m = continuous_margins(1.2, 3500.0, Loop::PiShaper);
    assert!(
        (m.gm_freq_hz.unwrap() - 1460.40).abs() < 0.1,
        "{:?}",
        m.gm_freq_hz
    );
    assert!(
        (m.pm_freq_hz.unwrap() - 520.76).abs() < 0.05,
        "{:?}",
        m.pm_freq_hz
    );
}

#[test]
fn table1_discrete_margins_are_close_to_continuous() {
    // Reference values of an independent evaluation of the same discrete loops
    // (ZOH plant with the delayed feedthrough, backward-Euler PI, interpolated ZV delay).
    let reference = [
        (6.7743, 110.449),
        (1.5848, 91.854),
        (9.9841, 73.217),
        (10.5596, 87.074),
    ];
    for ((kp, ki, kind, _, _), (gm_ref, pm_ref)) in CASES.iter().zip(reference) {
        let c = continuous_margins(*kp, *ki, *kind);
        let d = discrete_margins(*kp, *ki, *kind);
        assert!(
            d.gm_freq_hz.is_some() && d.pm_freq_hz.is_some(),
            "{kind:?}: {d:?}"
        );
        assert!(
            (d.gm_db - gm_ref).abs() < 0.01,
            "{kind:?}: GM {} vs {gm_ref}",
            d.gm_db
        );
        assert!(
            (d.pm_deg - pm_ref).abs() < 0.05,
            "{kind:?}: PM {} vs {pm_ref}",
            d.pm_deg
        );
        // Sampling costs phase (ZOH half-sample delay): margins shrink, by a few dB/degrees.
        assert!(
            d.gm_db < c.gm_db && c.gm_db - d.gm_db < 4.0,
            "{kind:?}: {d:?} vs {c:?}"
        );
        assert!(
            d.pm_deg < c.pm_deg && c.pm_deg - d.pm_deg < 7.0,
            "{kind:?}: {d:?} vs {c:?}"
        );
    }
}

#[test]
fn discrete_integrator_closed_form_with_crossing_at_nyquist() {
    // L(z) = k / (z - 1): |L| = 1 at θ = 2 asin(k/2), PM = 90° - θ/2;
    // L(-1) = -k/2 is the only phase crossover, at Nyquist: GM = -20 log10(k/2).
    let (k, ts) = (0.5_f64, 1e-3_f64);
    let l = |z: Complex<f64>| Complex::new(k, 0.0) / (z - 1.0);
    let grid = FreqGrid::new(0.01, 1e4, 500).unwrap();
    let cr = discrete_loop_crossings(l, ts, &grid).unwrap();
    assert_eq!(cr.phase_crossovers.len(), 1, "{cr:?}");
    assert_eq!(cr.gain_crossovers.len(), 1, "{cr:?}");
    let m = cr.margins();
    let theta = 2.0 * (k / 2.0).asin();
    assert!(
        (m.pm_deg - (90.0 - theta.to_degrees() / 2.0)).abs() < 1e-9,
        "{m:?}"
    );
    assert!((m.pm_freq_hz.unwrap() - theta / (2.0 * PI * ts)).abs() < 1e-9);
    assert!((m.gm_db + 20.0 * (k / 2.0).log10()).abs() < 1e-9);
    assert!((m.gm_freq_hz.unwrap() - 500.0).abs() < 1e-9);
}

#[test]
fn first_order_lag_has_no_phase_crossover() {
    // L = 10 / (s/100 + 1): |L| = 1 at ω = 100 sqrt(99), no phase crossover.
    let l = |w: f64| Complex::new(10.0, 0.0) / (Complex::new(1.0, w / 100.0));
    let m = loop_margins(l, &grid());
    assert_eq!(m.gm_db, f64::INFINITY);
    assert_eq!(m.gm_freq_hz, None);
    let w = 100.0 * 99f64.sqrt();
    assert!((m.pm_freq_hz.unwrap() - w / (2.0 * PI)).abs() < 1e-8);
    assert!((m.pm_deg - (180.0 - (w / 100.0).atan().to_degrees())).abs() < 1e-9);
    // Below unity everywhere: no gain crossover either.
    let m = loop_margins(|w| l(w) * 0.05, &grid());
    assert_eq!((m.pm_deg, m.pm_freq_hz), (f64::INFINITY, None));
}

#[test]
fn grid_and_sample_time_are_validated() {
    assert_eq!(
        FreqGrid::new(10.0, 1.0, 100),
        Err(MarginError::Order {
            f_min_hz: 10.0,
            f_max_hz: 1.0
        })
    );
    assert_eq!(
        FreqGrid::new(0.0, 1.0, 100),
        Err(MarginError::Bound {
            field: "f_min_hz",
            value: 0.0
        })
    );
    assert_eq!(FreqGrid::new(1.0, 10.0, 2), Err(MarginError::Density(2)));
    let g = FreqGrid::new(1e3, 1e4, 100).unwrap();
    let l = |z: Complex<f64>| z;
    assert_eq!(
        discrete_loop_margins(l, 1e-3, &g),
        Err(MarginError::AboveNyquist {
            f_min_hz: 1e3,
            nyquist_hz: 500.0
        })
    );
    assert_eq!(
        discrete_loop_margins(l, -1.0, &g),
        Err(MarginError::SampleTime(-1.0))
    );
}
