//! Tests: the reproductions of both papers (issue 2's acceptance lines).

use control::papers::{ming2018, yang2014};
use std::sync::OnceLock;

pub(crate) fn ming() -> &'static ming2018::Ming2018 {
    static M: OnceLock<ming2018::Ming2018> = OnceLock::new();
    M.get_or_init(|| ming2018::reproduce().expect("000 reproduces"))
}

pub(crate) fn yang() -> &'static yang2014::Yang2014 {
    static Y: OnceLock<yang2014::Yang2014> = OnceLock::new();
    Y.get_or_init(|| yang2014::reproduce().expect("001 reproduces"))
}

#[test]
fn ming2018_rmse_ordering_holds_for_every_signal() {
    let m = ming();
    assert_eq!(m.signals.len(), 5);
    for s in &m.signals {
        let r: Vec<f64> = s.unconstrained.iter().map(|t| t.rmse).collect();
        assert!(
            r.windows(2).all(|w| w[0] > w[1]),
            "{}: RMSE open/FF/MPC/FF+MPC+I = {r:?}",
            s.signal.label()
        );
    }
    assert!(m.ordering_holds());
}

#[test]
fn ming2018_constrained_mpc_runs_every_case_within_bounds() {
    let m = ming();
    for s in &m.signals {
        for t in &s.constrained {
            assert!(t.rmse.is_finite() && t.rmse > 0.0, "{}", s.signal.label());
        }
        // The constrained loop still beats the feedforward alone.
        assert!(
            s.constrained[1].rmse < s.unconstrained[1].rmse,
            "{}",
            s.signal.label()
        );
    }
}

#[test]
fn ming2018_printed_model_is_flagged_and_repaired() {
    let m = ming();
    assert!(m.printed_spectral_radius > 1.0009 && m.printed_spectral_radius < 1.0011);
    assert!((m.printed_dc_gain + 5.04).abs() < 0.01);
    assert!(m.printed_findings.len() >= 2, "{:?}", m.printed_findings);
    assert!((m.repaired_dc_gain - 0.84).abs() <= 1e-3);
    assert!(m.repaired_spectral_radius < 1.0);
    assert!(m.repair_max_change <= 1.1e-4);
}

#[test]
fn yang2014_continuous_margins_match_table1() {
    let y = yang();
    for (v, gm, pm) in yang2014::TABLE1_MARGINS {
        let r = y.variants.iter().find(|r| r.variant == v).unwrap();
        let m = r.margins_continuous.unwrap();
        assert!((m.gm_db - gm).abs() <= 0.1, "{v:?}: GM {} vs {gm}", m.gm_db);
        assert!(
            (m.pm_deg - pm).abs() <= 0.5,
            "{v:?}: PM {} vs {pm}",
            m.pm_deg
        );
        let d = r.margins_discrete.unwrap();
        assert!(d.gm_db.is_finite() && d.pm_deg.is_finite(), "{v:?}: {d:?}");
    }
    assert!(y.margins_match_table1());
}

#[test]
fn yang2014_shaper_matches_eq20() {
    let (a1, a2, t2) = yang().shaper;
    assert!((a1 - 0.5334).abs() < 5e-5, "{a1}");
    assert!((a2 - 0.4666).abs() < 5e-5, "{a2}");
    assert!((t2 - 2.6641e-4).abs() < 5e-8, "{t2}");
}

#[test]
fn yang2014_results_follow_the_papers_story() {
    let y = yang();
    let checks = y.checks();
    assert!(checks.len() >= 6, "{checks:?}");
    for (name, holds) in &checks {
        assert!(holds, "{name}");
    }
    // Every controller produced finite step, sine and bandwidth results.
    for r in &y.variants {
        let s = r.step;
        assert!(
            s.rise_ms.is_finite() && s.settling_ms.is_finite(),
            "{:?}: {s:?}",
            r.variant
        );
        assert!(
            r.sine.iter().all(|(jm, je, _)| jm.is_finite() && je <= jm),
            "{:?}",
            r.variant
        );
        assert!(r.bandwidth_measured_hz.is_finite(), "{:?}", r.variant);
    }
    // The measured and the model bandwidths agree within 10 % where both exist.
    for r in &y.variants {
        if let Some(model) = r.bandwidth_model_hz {
            let rel = (r.bandwidth_measured_hz - model).abs() / model;
            assert!(
                rel < 0.1,
                "{:?}: {} vs {model}",
                r.variant,
                r.bandwidth_measured_hz
            );
        }
    }
}

#[test]
fn every_assumption_is_written_in_notation_md() {
    let notation = include_str!("../../../NOTATION.md");
    for a in ming2018::ASSUMPTIONS.iter().chain(yang2014::ASSUMPTIONS) {
        assert!(notation.contains(a), "NOTATION.md lacks: {a}");
    }
}
