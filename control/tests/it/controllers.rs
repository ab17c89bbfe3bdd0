//! Tests: controllers (MPC, integral compensation, PI, ZV shaper, Smith predictor,
//! hysteresis compensators and their compositions), each against an independent truth.

use control::controller::{
    Controller, DelayMode, DirectInverse, HysteresisCompensator, IntegralCompensator,
    IntegralConfig, InverseMultiplicativeFf, Mpc, MpcConfig, MpcConstraints, MpcLoop, MpcLoopError,
    OpenLoop, Pi, PiConfig, PiLoop, PiLoopError, QpBackend, SmithPredictor, ZvShaper,
    ZvShaperDesign,
};
use control::hysteresis::{ModifiedPrandtlIshlinskii, PlayState, PrandtlIshlinskii};
use control::linear::{ContinuousSs, DiscretePiTf, DiscreteSs, SsState, ZvTf, c2d_zoh};
use control::plants;
use control::qp::QpStatus;
use nalgebra::{Complex, DMatrix, DVector};
use std::f64::consts::PI;

const TS_000: f64 = plants::MING2018_TS_S;
const TS_001: f64 = plants::YANG2014_TS_S;

/// 000 eq 4 with the first row of `Ad` repaired (stable, DC gain 0.84).
fn ming_model() -> DiscreteSs {
    plants::ming2018_repaired()
}

/// ZOH discretisation of `ẋ = A x + B u`, `y = C x + D u`.
fn zoh(a: &DMatrix<f64>, b: &DVector<f64>, c: &DVector<f64>, d: f64, ts_s: f64) -> DiscreteSs {
    let sys = ContinuousSs::new(a.clone(), b.clone(), c.clone(), d).unwrap();
    c2d_zoh(&sys, ts_s).unwrap()
}

/// 001 eq 19, `P_m(s)`, ZOH-discretised at 20 kHz.
fn pm_model() -> DiscreteSs {
    plants::yang2014_pm_discrete()
}

/// A plant `[P-I →] G` under the closed-loop timing convention.
struct Plant {
    hyst: Option<(PrandtlIshlinskii, PlayState)>,
    g: DiscreteSs,
    s: SsState,
    w_prev: f64,
}

impl Plant {
    fn new(g: DiscreteSs, hyst: Option<PrandtlIshlinskii>) -> Self {
        let s = g.zero_state();
        Self {
            hyst: hyst.map(|h| (h.clone(), h.new_state())),
            g,
            s,
            w_prev: 0.0,
        }
    }
    /// `y(k) = C x(k) + D w(k−1)`.
    fn output(&self) -> f64 {
        self.g.output_strict(&self.s) + self.g.d() * self.w_prev
    }
    fn apply(&mut self, u: f64) {
        let w = match &mut self.hyst {
            Some((h, st)) => h.step(st, u),
            None => u,
        };
        self.g.advance(&mut self.s, w);
        self.w_prev = w;
    }
}

/// Runs `ctrl` against `plant` over `r` (padded with its last value for the preview); returns (y, u).
fn run(ctrl: &mut impl Controller, plant: &mut Plant, r: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let p = ctrl.preview();
    let last = *r.last().unwrap();
    let mut win = vec![0.0; p + 1];
    let (mut ys, mut us) = (Vec::new(), Vec::new());
    for k in 0..r.len() {
        for (i, w) in win.iter_mut().enumerate() {
            *w = r.get(k + i).copied().unwrap_or(last);
        }
        let y = plant.output();
        let u = ctrl.step(&win, y);
        plant.apply(u);
        ys.push(y);
        us.push(u);
    }
    (ys, us)
}

fn paper_mpc_config() -> MpcConfig {
    MpcConfig::new(4, 3, 1.0, 0.1).unwrap()
}

fn bench_constraints() -> MpcConstraints {
    MpcConstraints::new(0.0, 10.0, -0.1, 0.1).unwrap()
}

/// A trajectory that drives the 000 loop into every bound of the bench constraints:
/// steps up (rate bound), to an unreachable 9.5 µm (u_max), below zero (u_min), then a 20 Hz sine.
fn demanding_reference(len: usize) -> Vec<f64> {
    (0..len)
        .map(|k| {
            let t = k as f64 * TS_000;
            match k * 5 / len {
                0 => 5.0,
                1 => 9.5,
                2 => -0.5,
                3 => 4.0,
                _ => 4.0 + 3.8 * (2.0 * PI * 20.0 * t).sin(),
            }
        })
        .collect()
}

// ---------------------------------------------------------------- validation

#[test]
fn config_errors_name_the_field() {
    let msg = |e: &dyn std::error::Error| e.to_string();
    let e = PiConfig::new(f64::NAN, 1000.0, TS_001).unwrap_err();
    assert!(msg(&e).contains("field `kp`"), "{e}");
    let e = PiConfig::new(0.7, f64::INFINITY, TS_001).unwrap_err();
    assert!(msg(&e).contains("field `ki`"), "{e}");
    let e = PiConfig::new(0.7, 1000.0, 0.0).unwrap_err();
    assert!(msg(&e).contains("field `ts_s`"), "{e}");
    let e = IntegralConfig::new(f64::NAN, TS_000).unwrap_err();
    assert!(msg(&e).contains("field `ki`"), "{e}");

    let e = MpcConfig::new(2, 3, 1.0, 0.1).unwrap_err();
    assert!(
        msg(&e).contains("field `nc`") && msg(&e).contains("nc <= np = 2"),
        "{e}"
    );
    let e = MpcConfig::new(4, 3, 1.0, -0.1).unwrap_err();
    assert!(msg(&e).contains("field `r0`"), "{e}");
    let e = MpcConfig::new(10000, 3, 1.0, 0.1).unwrap_err();
    assert!(
        msg(&e).contains("field `np`") && msg(&e).contains("10000"),
        "{e}"
    );
    let e = MpcConfig::new(4, 3, f64::NAN, 0.1).unwrap_err();
    assert!(msg(&e).contains("field `q0`"), "{e}");
    let e = MpcConfig::new(4, 0, 1.0, 0.1).unwrap_err();
    assert!(msg(&e).contains("field `nc`"), "{e}");
    assert!(MpcConfig::new(200, 200, 1.0, 0.0).is_ok());

    let e = MpcConstraints::new(10.0, 0.0, -0.1, 0.1).unwrap_err();
    assert!(msg(&e).contains("field `u_max`"), "{e}");
    let e = MpcConstraints::new(0.0, 10.0, 0.1, 0.2).unwrap_err();
    assert!(msg(&e).contains("field `du_min`"), "{e}");
    let e = MpcConstraints::new(0.0, 10.0, -0.1, -0.05).unwrap_err();
    assert!(msg(&e).contains("field `du_max`"), "{e}");
    let e = MpcConstraints::new(0.0, f64::NAN, -0.1, 0.1).unwrap_err();
    assert!(msg(&e).contains("field `u_max`"), "{e}");
    let e = bench_constraints().with_max_iterations(0).unwrap_err();
    assert!(msg(&e).contains("field `max_iterations`"), "{e}");

    let e = ZvShaperDesign::from_mode(1878.0, 1.0).unwrap_err();
    assert!(msg(&e).contains("field `zeta`"), "{e}");
    let e = ZvShaperDesign::from_mode(-1.0, 0.04).unwrap_err();
    assert!(msg(&e).contains("field `freq_hz`"), "{e}");
    let e = ZvShaperDesign::from_parts(0.6, 0.6, 1e-4).unwrap_err();
    assert!(msg(&e).contains("field `a2`"), "{e}");
    let d = ZvShaperDesign::from_mode(1878.0, 0.0426).unwrap();
    let e = ZvShaper::new(d, f64::NAN, DelayMode::Interpolate).unwrap_err();
    assert!(msg(&e).contains("field `ts_s`"), "{e}");
    let e = ZvShaper::new(d, 1e-12, DelayMode::Interpolate).unwrap_err();
    assert!(
        msg(&e).contains("field `ts_s`") && msg(&e).contains("samples"),
        "{e}"
    );

    let e = OpenLoop::new(0.0, None).unwrap_err();
    assert!(msg(&e).contains("field `gain`"), "{e}");

    // A model with feedthrough is not the strictly proper model of 000 eq 17.
    let g = DiscreteSs::new(vec![vec![0.5]], vec![1.0], vec![1.0], 0.2, TS_000).unwrap();
    let e = Mpc::new(&g, paper_mpc_config(), None).unwrap_err();
    assert!(msg(&e).contains("field `model.d`"), "{e}");
    // Relative degree 2 (C B = 0) with r0 = 0 and np = nc: the last column of Φ is zero.
    let g = DiscreteSs::new(
        vec![vec![0.5, 0.0], vec![1.0, 0.5]],
        vec![1.0, 0.0],
        vec![0.0, 1.0],
        0.0,
        TS_000,
    )
    .unwrap();
    let e = Mpc::new(&g, MpcConfig::new(3, 3, 1.0, 0.0).unwrap(), None).unwrap_err();
    assert!(msg(&e).contains("field `r0`"), "{e}");
    assert!(Mpc::new(&g, MpcConfig::new(3, 3, 1.0, 0.01).unwrap(), None).is_ok());

    // The FF iteration of 000 eq 6 diverges on a branch steeper than 2.
    let h = PrandtlIshlinskii::new(vec![0.0, 1.0], vec![1.5, 0.8]).unwrap();
    let e = InverseMultiplicativeFf::new(h).unwrap_err();
    assert!(
        msg(&e).contains("field `weights`") && msg(&e).contains("q_2"),
        "{e}"
    );

    // Parts of a loop at another sample time.
    let mpc = Mpc::new(&ming_model(), paper_mpc_config(), None).unwrap();
    let i = IntegralCompensator::new(IntegralConfig::new(350.0, TS_001).unwrap());
    let e = MpcLoop::new(mpc, Some(i), None).unwrap_err();
    assert!(matches!(e, MpcLoopError::SampleTime { .. }) && msg(&e).contains("integral.ts_s"));
    let pi = Pi::new(PiConfig::new(1.2, 3500.0, TS_001).unwrap());
    let sh = ZvShaper::new(d, TS_000, DelayMode::Interpolate).unwrap();
    let e = PiLoop::new(pi.clone(), None, Some(sh), None).unwrap_err();
    assert!(
        matches!(
            e,
            PiLoopError::SampleTime {
                field: "shaper.ts_s",
                ..
            }
        ),
        "{e}"
    );
    let e = PiLoop::new(pi, None, None, Some(SmithPredictor::new(ming_model()))).unwrap_err();
    assert!(msg(&e).contains("smith.model.ts_s"), "{e}");
}

// ---------------------------------------------------------------- MPC

/// Eq 22 minimised by brute force: the predictions come from simulating the
/// original model (not from F and Φ), the minimiser from a least-squares solve.
fn brute_force_move(g: &DiscreteSs, x: &[f64], u_prev: f64, rs: &[f64], cfg: &MpcConfig) -> f64 {
    let (np, nc) = (cfg.np(), cfg.nc());
    let simulate = |x0: &[f64], u: &dyn Fn(usize) -> f64| -> Vec<f64> {
        let mut s = g.zero_state();
        s.x.copy_from_slice(x0);
        (0..np)
            .map(|t| {
                g.advance(&mut s, u(t));
                g.output_strict(&s)
            })
            .collect()
    };
    let free = simulate(x, &|_| u_prev);
    let zero = vec![0.0; x.len()];
    let mut m = DMatrix::zeros(np + nc, nc);
    let mut rhs = DVector::zeros(np + nc);
    for j in 0..nc {
        let col = simulate(&zero, &|t| if t >= j { 1.0 } else { 0.0 });
        for i in 0..np {
            m[(i, j)] = cfg.q0().sqrt() * col[i];
        }
        m[(np + j, j)] = cfg.r0().sqrt();
    }
    for i in 0..np {
        rhs[i] = cfg.q0().sqrt() * (rs[i] - free[i]);
    }
    let sol = m.svd(true, true).solve(&rhs, 1e-14).unwrap();
    sol[0]
}

#[test]
fn mpc_closed_form_matches_brute_force_minimisation_of_eq22() {
    let g = ming_model();
    for cfg in [
        paper_mpc_config(),
        MpcConfig::new(12, 5, 2.0, 0.03).unwrap(),
    ] {
        let mut ctrl = MpcLoop::new(Mpc::new(&g, cfg, None).unwrap(), None, None).unwrap();
        let mut plant = Plant::new(g.clone(), None);
        let r: Vec<f64> = (0..600)
            .map(|k| {
                let t = k as f64 * TS_000;
                3.0 + 2.0 * (2.0 * PI * 7.0 * t).sin() + (2.0 * PI * 31.0 * t).cos()
            })
            .collect();
        let np = cfg.np();
        let mut u_prev = 0.0;
        let mut checked = 0;
        for k in 0..r.len() - np {
            let win = &r[k..=k + np];
            let y = plant.output();
            if [50, 137, 333, 501].contains(&k) {
                let expected = brute_force_move(&g, &plant.s.x, u_prev, &win[1..], &cfg);
                let mut probe = ctrl.clone();
                let du = probe.step(win, y) - u_prev;
                assert!(
                    (du - expected).abs() <= 1e-8 * (1.0 + expected.abs()),
                    "np={np} k={k}: Δu {du} vs brute force {expected}"
                );
                checked += 1;
            }
            let u = ctrl.step(win, y);
            plant.apply(u);
            u_prev = u;
        }
        assert_eq!(checked, 4);
    }
}

#[test]
fn mpc_on_exact_model_tracks_a_step_without_steady_state_error() {
    let g = ming_model();
    let mut ctrl =
        MpcLoop::new(Mpc::new(&g, paper_mpc_config(), None).unwrap(), None, None).unwrap();
    assert_eq!(ctrl.preview(), 4);
    let mut plant = Plant::new(g, None);
    let (y, _) = run(&mut ctrl, &mut plant, &vec![1.0; 3000]);
    // First samples from an independent numpy implementation of eqs 20-26 on the
    // same repaired model (matrix powers for F and Φ, a dense solve for eq 24).
    for (k, want) in [
        (1, 0.001246051712998096),
        (2, 0.2660995438205989),
        (3, 0.720404294434542),
        (8, 1.1199807985390433),
    ] {
        assert!((y[k] - want).abs() < 1e-9, "y({k}) = {} vs {want}", y[k]);
    }
    assert!(
        y[2500..].iter().all(|v| (v - 1.0).abs() < 1e-9),
        "final {}",
        y[2999]
    );
}

#[test]
fn mpc_with_integral_and_model_mismatch_still_settles() {
    // The plant's gain is 20 % off the model: the incremental form and the
    // integral both remove the offset; the integral term must stay bounded.
    let g = ming_model();
    let mut b = g.b_flat().to_vec();
    b[0] *= 1.2;
    let plant_g =
        DiscreteSs::from_flat(6, g.a_flat().to_vec(), b, g.c_flat().to_vec(), 0.0, TS_000).unwrap();
    let mpc = Mpc::new(&g, paper_mpc_config(), None).unwrap();
    let i = IntegralCompensator::new(IntegralConfig::new(350.0, TS_000).unwrap());
    let mut ctrl = MpcLoop::new(mpc, Some(i), None).unwrap();
    let mut plant = Plant::new(plant_g, None);
    let (y, _) = run(&mut ctrl, &mut plant, &vec![2.0; 5000]);
    assert!(
        y[4500..].iter().all(|v| (v - 2.0).abs() < 1e-6),
        "final {}",
        y[4999]
    );
    assert!(ctrl.integral().unwrap().value().abs() < 10.0);
}

#[test]
fn constrained_mpc_equals_closed_form_when_no_bound_is_active() {
    let g = ming_model();
    let wide = MpcConstraints::new(-1e6, 1e6, -1e6, 1e6).unwrap();
    let r: Vec<f64> = (0..2000)
        .map(|k| 3.0 + 2.0 * (2.0 * PI * 11.0 * k as f64 * TS_000).sin())
        .collect();
    let mut free =
        MpcLoop::new(Mpc::new(&g, paper_mpc_config(), None).unwrap(), None, None).unwrap();
    let mut cons = MpcLoop::new(
        Mpc::new(&g, paper_mpc_config(), Some(wide)).unwrap(),
        None,
        None,
    )
    .unwrap();
    let (_, u_free) = run(&mut free, &mut Plant::new(g.clone(), None), &r);
    let (_, u_cons) = run(&mut cons, &mut Plant::new(g.clone(), None), &r);
    for (k, (a, b)) in u_free.iter().zip(&u_cons).enumerate() {
        assert!((a - b).abs() <= 1e-9 * (1.0 + a.abs()), "k={k}: {a} vs {b}");
    }
    assert_eq!(cons.mpc().fallbacks(), 0);
    assert_eq!(cons.mpc().last_qp_status(), Some(QpStatus::Solved));

    // With the bench bounds, wherever the closed-form ΔU sequence is strictly
    // feasible (checked here from F and Φ), the QP must return it.
    let cfg = paper_mpc_config();
    let mut ctrl = MpcLoop::new(
        Mpc::new(&g, cfg, Some(bench_constraints())).unwrap(),
        None,
        None,
    )
    .unwrap();
    let mut plant = Plant::new(g.clone(), None);
    let r = demanding_reference(5000);
    let (mut inactive, mut active) = (0, 0);
    for k in 0..r.len() {
        let win: Vec<f64> = (0..=4).map(|i| r[(k + i).min(r.len() - 1)]).collect();
        let y = plant.output();
        let mpc = ctrl.mpc();
        let xa = DVector::from_column_slice(mpc.delta_state()).push(y);
        let rs = DVector::from_column_slice(&win[1..]);
        let phi = mpc.phi_matrix();
        let h = phi.transpose() * phi + DMatrix::identity(3, 3) * cfg.r0();
        let du_all = h
            .cholesky()
            .unwrap()
            .solve(&(phi.transpose() * (rs - mpc.f_matrix() * &xa)));
        let u_prev = mpc.previous_output();
        let mut u_path = u_prev;
        let strictly_feasible = du_all.iter().all(|&du| {
            u_path += du;
            du.abs() < 0.1 - 1e-6 && u_path > 1e-6 && u_path < 10.0 - 1e-6
        });
        let u = ctrl.step(&win, y);
        if strictly_feasible {
            inactive += 1;
            assert!((u - u_prev - du_all[0]).abs() < 1e-9, "k={k}");
        } else {
            active += 1;
        }
        assert!((-1e-9..=10.0 + 1e-9).contains(&u), "k={k}: u={u}");
        assert!((u - u_prev).abs() <= 0.1 + 1e-9, "k={k}: Δu={}", u - u_prev);
        plant.apply(u);
    }
    assert!(
        inactive > 1000 && active > 200,
        "inactive {inactive}, active {active}"
    );
    assert_eq!(ctrl.mpc().fallbacks(), 0);
}

#[test]
fn active_set_and_clarabel_agree_along_closed_loop_runs() {
    let g = ming_model();
    let h = PrandtlIshlinskii::ming2018_table1();
    let r = demanding_reference(4000);
    let build = |backend: QpBackend, with_parts: bool| {
        let mpc = Mpc::new(
            &g,
            paper_mpc_config(),
            Some(bench_constraints().with_backend(backend)),
        )
        .unwrap();
        let (i, ff) = if with_parts {
            (
                Some(IntegralCompensator::new(
                    IntegralConfig::new(350.0, TS_000).unwrap(),
                )),
                Some(HysteresisCompensator::from(
                    InverseMultiplicativeFf::new(h.clone()).unwrap(),
                )),
            )
        } else {
            (None, None)
        };
        MpcLoop::new(mpc, i, ff).unwrap()
    };
    for with_parts in [false, true] {
        let hyst = with_parts.then(|| h.clone());
        let mut a = build(QpBackend::ActiveSet, with_parts);
        let mut c = build(QpBackend::Clarabel, with_parts);
        let (ya, ua) = run(&mut a, &mut Plant::new(g.clone(), hyst.clone()), &r);
        let (yc, uc) = run(&mut c, &mut Plant::new(g.clone(), hyst), &r);
        let du = ua
            .iter()
            .zip(&uc)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        let dy = ya
            .iter()
            .zip(&yc)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        assert!(
            du < 1e-6 && dy < 1e-6,
            "parts={with_parts}: max |Δu| {du:e}, max |Δy| {dy:e}"
        );
        // With the integral the bounds on v move by K_i·Ts·e per sample, which can
        // exceed the move bound (the QP is then infeasible); both backends must agree.
        assert_eq!(a.mpc().fallbacks(), c.mpc().fallbacks());
        if !with_parts {
            assert_eq!(a.mpc().fallbacks(), 0);
            // The bounds were really exercised.
            let at = |b: f64| ua.iter().filter(|&&u| (u - b).abs() < 1e-9).count();
            let rate = ua
                .windows(2)
                .filter(|w| ((w[1] - w[0]).abs() - 0.1).abs() < 1e-9)
                .count();
            assert!(
                at(10.0) > 10 && at(0.0) > 10 && rate > 10,
                "{} {} {rate}",
                at(10.0),
                at(0.0)
            );
        }
    }
}

#[test]
fn qp_failure_falls_back_to_the_clamped_closed_form_and_is_counted() {
    let g = ming_model();
    let cons = bench_constraints().with_max_iterations(1).unwrap();
    let mut ctrl = MpcLoop::new(
        Mpc::new(&g, paper_mpc_config(), Some(cons)).unwrap(),
        None,
        None,
    )
    .unwrap();
    let mut plant = Plant::new(g.clone(), None);
    let r = demanding_reference(3000);
    let mut seen_limit = false;
    for k in 0..r.len() {
        let win: Vec<f64> = (0..=4).map(|i| r[(k + i).min(r.len() - 1)]).collect();
        let y = plant.output();
        let u_prev = ctrl.mpc().previous_output();
        // The closed form of eq 26 at the same state.
        let du_free = ctrl.mpc().unconstrained_increment(&win[1..], y);
        let before = ctrl.mpc().fallbacks();
        let u = ctrl.step(&win, y);
        if ctrl.mpc().fallbacks() > before {
            seen_limit |= ctrl.mpc().last_qp_status() == Some(QpStatus::IterationLimit);
            let want = (u_prev + du_free.clamp(-0.1, 0.1)).clamp(0.0, 10.0);
            assert!((u - want).abs() < 1e-12, "k={k}: {u} vs {want}");
        }
        plant.apply(u);
    }
    assert!(seen_limit && ctrl.mpc().fallbacks() > 0);
    ctrl.reset();
    assert_eq!(ctrl.mpc().fallbacks(), 0);
}

// ---------------------------------------------------------------- feedforward

#[test]
fn inverse_multiplicative_ff_makes_the_same_pi_follow_the_command() {
    // Plant hysteresis = the FF's model: h(k) − v(k) = (H' − 1)(u(k) − u(k−1)),
    // |H' − 1| <= 0.6704 for Table 1, so the error is bounded by the input step and
    // halves with the sample period (000 eqs 13-16).
    let h = PrandtlIshlinskii::ming2018_table1();
    let max_err = |ts_s: f64| -> (f64, f64) {
        let mut ff = InverseMultiplicativeFf::new(h.clone()).unwrap();
        let mut plant = h.new_state();
        let n = (2.0 / ts_s) as usize;
        let (mut err, mut raw) = (0.0f64, 0.0f64);
        let mut u_prev = 0.0;
        let mut raw_state = h.new_state();
        for k in 0..n {
            let t = k as f64 * ts_s;
            let v =
                4.0 - 4.0 * (2.0 * PI * 1.0 * t).cos() + 0.5 * (2.0 * PI * 3.0 * t).sin().max(0.0);
            let u = ff.apply(v);
            let hk = h.step(&mut plant, u);
            assert!((ff.model_output() - hk).abs() < 1e-12);
            err = err.max((hk - v).abs());
            assert!(
                (hk - v).abs() <= 0.6704 * (u - u_prev).abs() + 1e-12,
                "t={t}"
            );
            raw = raw.max((h.step(&mut raw_state, v) - v).abs());
            u_prev = u;
        }
        (err, raw)
    };
    let (e1, raw) = max_err(2e-4);
    let (e2, _) = max_err(1e-4);
    assert!(e1 < 0.01 * raw, "FF error {e1} vs uncompensated {raw}");
    assert!((e2 / e1 - 0.5).abs() < 0.05, "ratio {}", e2 / e1);
}

#[test]
fn direct_inverse_is_the_modified_pi_on_the_desired_displacement() {
    let m = ModifiedPrandtlIshlinskii::new(
        -0.002,
        0.9,
        vec![0.0, 0.1, 0.2, 0.3],
        vec![0.3, -0.1, -0.05, -0.02],
    )
    .unwrap();
    let mut di = DirectInverse::new(m.clone());
    let yd: Vec<f64> = (0..500)
        .map(|k| 0.5 + 0.5 * (0.05 * k as f64).sin())
        .collect();
    // Hand evaluation of 001 eqs 2-3.
    let mut w = [0.0; 4];
    let r = [0.0, 0.1, 0.2, 0.3];
    let p = [0.3, -0.1, -0.05, -0.02];
    for &y in &yd {
        let mut v = -0.002 * y * y * y + 0.9 * y;
        for i in 0..4 {
            w[i] = (y - r[i]).max(y.min(w[i]));
            v += p[i] * w[i];
        }
        assert!((di.apply(y) - v).abs() < 1e-12);
    }
    di.reset();
    assert_eq!(di.apply(yd[0]), m.evaluate(&yd[..1])[0]);
}

#[test]
fn open_loop_inverts_the_gain_then_the_compensator() {
    let h = PrandtlIshlinskii::ming2018_table1();
    let mut plain = OpenLoop::new(0.84, None).unwrap();
    assert!((plain.step(&[4.2], 0.0) - 5.0).abs() < 1e-12);
    let ff = InverseMultiplicativeFf::new(h.clone()).unwrap();
    let mut with_ff = OpenLoop::new(0.84, Some(ff.clone().into())).unwrap();
    let mut reference = ff;
    for k in 0..100 {
        let r = 3.0 + (0.1 * k as f64).sin();
        assert!((with_ff.step(&[r], 123.0) - reference.apply(r / 0.84)).abs() < 1e-12);
    }
}

// ---------------------------------------------------------------- PI

#[test]
fn pi_matches_hand_computation() {
    // kp = 0.7, ki·Ts = 1000·5e-5 = 0.05; u(k) = 0.7 e(k) + 0.05 Σ_{j<=k} e(j).
    let mut pi = Pi::new(PiConfig::new(0.7, 1000.0, TS_001).unwrap());
    for (e, want) in [(1.0, 0.75), (1.0, 0.8), (0.5, 0.475), (-1.0, -0.625)] {
        let u = pi.update(e);
        assert!((u - want).abs() < 1e-12, "{u} vs {want}");
    }
    // In a loop around y(k) = 0.5 u(k−1) with r = 1 (hand-iterated):
    // k=0: e=1,    u=0.75;     k=1: y=0.375, e=0.625, u=0.7·0.625 + 0.05·1.625 = 0.51875
    // k=2: y=0.259375, e=0.740625, u=0.7·0.740625 + 0.05·2.365625 = 0.63671875
    let g = DiscreteSs::new(vec![vec![0.0]], vec![1.0], vec![0.5], 0.0, TS_001).unwrap();
    let mut ctrl = PiLoop::new(
        Pi::new(PiConfig::new(0.7, 1000.0, TS_001).unwrap()),
        None,
        None,
        None,
    )
    .unwrap();
    let (y, u) = run(&mut ctrl, &mut Plant::new(g, None), &[1.0, 1.0, 1.0]);
    for (got, want) in u.iter().zip([0.75, 0.51875, 0.63671875]) {
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    }
    assert!((y[2] - 0.259375).abs() < 1e-12);
}

// ---------------------------------------------------------------- ZV shaper

fn pm_mode() -> (f64, f64) {
    let wn = 1.393e8f64.sqrt();
    (wn / (2.0 * PI), 1005.0 / (2.0 * wn))
}

#[test]
fn zv_design_matches_001_eq20() {
    let (f, zeta) = pm_mode();
    assert!((f - 1878.0).abs() < 1.0 && (zeta - 0.0426).abs() < 1e-4);
    let d = ZvShaperDesign::from_mode(f, zeta).unwrap();
    assert!((d.a1() - 0.5334).abs() < 5e-5, "A1 = {}", d.a1());
    assert!((d.a2() - 0.4666).abs() < 5e-5, "A2 = {}", d.a2());
    // 4 significant digits; eq 20 prints 2.6641e-4, the formula gives 2.66421e-4.
    assert!((d.t2_s() - 2.664e-4).abs() < 0.5e-7, "t2 = {}", d.t2_s());
    // Eq 4 holds: zero residual of the continuous mode at t2.
    let wd = 2.0 * PI * f * (1.0 - zeta * zeta).sqrt();
    let e = (zeta * 2.0 * PI * f * d.t2_s()).exp();
    assert!((d.a1() + d.a2() * e * (wd * d.t2_s()).cos()).abs() < 1e-12);
    assert!((d.a2() * e * (wd * d.t2_s()).sin()).abs() < 1e-12);
}

#[test]
fn discrete_shaper_impulse_response_and_unit_dc_gain() {
    let (f, zeta) = pm_mode();
    let d = ZvShaperDesign::from_mode(f, zeta).unwrap();
    let delay = d.t2_s() / TS_001;
    assert!((delay - 5.328).abs() < 1e-3, "delay {delay}");
    let frac = delay - 5.0;
    for (mode, taps) in [
        (
            DelayMode::Interpolate,
            vec![(0, d.a1()), (5, d.a2() * (1.0 - frac)), (6, d.a2() * frac)],
        ),
        (DelayMode::Round, vec![(0, d.a1()), (5, d.a2())]),
    ] {
        let mut s = ZvShaper::new(d, TS_001, mode).unwrap();
        let h: Vec<f64> = (0..20)
            .map(|k| s.apply(if k == 0 { 1.0 } else { 0.0 }))
            .collect();
        let mut want = [0.0; 20];
        for (j, w) in taps {
            want[j] = w;
        }
        for k in 0..20 {
            assert!(
                (h[k] - want[k]).abs() < 1e-15,
                "{mode:?} h[{k}] = {} vs {}",
                h[k],
                want[k]
            );
        }
        assert_eq!(&s.impulse_response()[..], &h[..s.impulse_response().len()]);
        s.reset();
        let step: Vec<f64> = (0..30).map(|_| s.apply(2.5)).collect();
        assert!(
            step[7..].iter().all(|v| (v - 2.5).abs() < 1e-14),
            "{mode:?}"
        );
    }
}

#[test]
fn shaper_cancels_the_residual_vibration_of_the_mode() {
    // A lightly damped mode ωn²/(s² + 2ζωn s + ωn²) of P_m, ZOH at 20 kHz. After the
    // shaper's last tap the step response's vibration is 2 Re(c p^k), p the discrete
    // pole; the shaper multiplies c by S(p) = Σ h_j p^(−j), computed here from the
    // design formulas.
    let (f, zeta) = pm_mode();
    let wn = 2.0 * PI * f;
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -wn * wn, -2.0 * zeta * wn]);
    let g = zoh(
        &a,
        &DVector::from_column_slice(&[0.0, wn * wn]),
        &DVector::from_column_slice(&[1.0, 0.0]),
        0.0,
        TS_001,
    );
    let s_pole = Complex::new(-zeta * wn, wn * (1.0 - zeta * zeta).sqrt());
    let p = (s_pole * TS_001).exp();
    let modal = |y: &[f64], k: usize| -> Complex<f64> {
        // e(k) = 2 Re(c p^k) = 2 (cr Re p^k − ci Im p^k): two samples fix c.
        let (pk, pk1) = (p.powi(k as i32), p.powi(k as i32 + 1));
        let m = nalgebra::Matrix2::new(2.0 * pk.re, -2.0 * pk.im, 2.0 * pk1.re, -2.0 * pk1.im);
        let rhs = nalgebra::Vector2::new(y[k] - 1.0, y[k + 1] - 1.0);
        let c = m.lu().solve(&rhs).unwrap();
        Complex::new(c[0], c[1])
    };
    let d = ZvShaperDesign::from_mode(f, zeta).unwrap();
    let step = |shaper: Option<DelayMode>| -> Vec<f64> {
        let mut s = shaper.map(|m| ZvShaper::new(d, TS_001, m).unwrap());
        let mut plant = Plant::new(g.clone(), None);
        (0..400)
            .map(|_| {
                let y = plant.output();
                plant.apply(s.as_mut().map_or(1.0, |s| s.apply(1.0)));
                y
            })
            .collect()
    };
    let c0 = modal(&step(None), 100);
    let frac = d.t2_s() / TS_001 - 5.0;
    for (mode, s_of_p) in [
        (
            DelayMode::Interpolate,
            d.a1() + d.a2() * ((1.0 - frac) * p.powi(-5) + frac * p.powi(-6)),
        ),
        (DelayMode::Round, d.a1() + d.a2() * p.powi(-5)),
    ] {
        let y = step(Some(mode));
        let ratio = modal(&y, 100) / c0;
        assert!(
            (ratio - s_of_p).norm() < 1e-9,
            "{mode:?}: {ratio} vs {s_of_p}"
        );
        // The amplitude left after the shaper, relative to the unshaped response
        // (|S(p)| = 0.0204 interpolated, 0.1028 rounded).
        let bound = if mode == DelayMode::Interpolate {
            0.025
        } else {
            0.11
        };
        assert!(
            ratio.norm() < bound,
            "{mode:?}: residual ratio {}",
            ratio.norm()
        );
        let late_unshaped = step(None)[20..120]
            .iter()
            .map(|v| (v - 1.0).abs())
            .fold(0.0, f64::max);
        let late_shaped = y[20..120]
            .iter()
            .map(|v| (v - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(late_shaped < bound * late_unshaped * 1.01, "{mode:?}");
    }
}

// ---------------------------------------------------------------- Smith predictor and 001 loops

#[test]
fn smith_predictor_with_exact_model_equals_the_shaped_nominal_loop() {
    // 001 eq 13 in discrete time: with P = P_m, T = C P/(1 + C P) · IS, i.e. the
    // output of PI+IS+SP equals the undelayed PI loop's output passed through the shaper.
    let pm = pm_model();
    assert!(pm.d().abs() > 0.01, "P_m keeps its feedthrough after ZOH");
    let (f, zeta) = pm_mode();
    let d = ZvShaperDesign::from_mode(f, zeta).unwrap();
    let cfg = PiConfig::new(1.2, 3500.0, TS_001).unwrap();
    let r: Vec<f64> = (0..2000)
        .map(|k| {
            if k < 10 {
                0.0
            } else {
                1.0 + 0.3 * (2.0 * PI * 200.0 * k as f64 * TS_001).sin()
            }
        })
        .collect();
    let mut sp_loop = PiLoop::new(
        Pi::new(cfg),
        None,
        Some(ZvShaper::new(d, TS_001, DelayMode::Interpolate).unwrap()),
        Some(SmithPredictor::new(pm.clone())),
    )
    .unwrap();
    let (y_sp, _) = run(&mut sp_loop, &mut Plant::new(pm.clone(), None), &r);
    let mut nominal = PiLoop::new(Pi::new(cfg), None, None, None).unwrap();
    let (y0, _) = run(&mut nominal, &mut Plant::new(pm.clone(), None), &r);
    // The shaper by hand from eq 5: A1 y0(k) + A2 ((1−f) y0(k−5) + f y0(k−6)).
    let frac = d.t2_s() / TS_001 - 5.0;
    let at = |k: isize| if k < 0 { 0.0 } else { y0[k as usize] };
    let scale = y0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for k in 0..r.len() {
        let ki = k as isize;
        let want = d.a1() * at(ki) + d.a2() * ((1.0 - frac) * at(ki - 5) + frac * at(ki - 6));
        assert!(
            (y_sp[k] - want).abs() < 1e-9 * scale,
            "k={k}: {} vs {want}",
            y_sp[k]
        );
    }
}

#[test]
fn pi_hc_is_sp_loop_settles_on_the_001_plant() {
    let pm = pm_model();
    let (f, zeta) = pm_mode();
    let d = ZvShaperDesign::from_mode(f, zeta).unwrap();
    // An identity "direct inverse" (a2 = 1, one zero-weight operator) keeps the plant linear.
    let hc = || -> Option<HysteresisCompensator> {
        let m = ModifiedPrandtlIshlinskii::new(0.0, 1.0, vec![0.0], vec![0.0]).unwrap();
        Some(DirectInverse::new(m).into())
    };
    let cfg = PiConfig::new(1.2, 3500.0, TS_001).unwrap();
    let loops = [
        (
            "PI+HC+IS",
            PiLoop::new(
                Pi::new(cfg),
                hc(),
                Some(ZvShaper::new(d, TS_001, DelayMode::Interpolate).unwrap()),
                None,
            )
            .unwrap(),
        ),
        (
            "PI+HC+IS+SP",
            PiLoop::new(
                Pi::new(cfg),
                hc(),
                Some(ZvShaper::new(d, TS_001, DelayMode::Interpolate).unwrap()),
                Some(SmithPredictor::new(pm.clone())),
            )
            .unwrap(),
        ),
    ];
    let mut overshoot = Vec::new();
    for (name, mut ctrl) in loops {
        let (y, _) = run(
            &mut ctrl,
            &mut Plant::new(pm.clone(), None),
            &vec![1.0; 1000],
        );
        assert!(
            y[800..].iter().all(|v| (v - 1.0).abs() < 1e-3),
            "{name}: final {}",
            y[999]
        );
        overshoot.push(y.iter().fold(0.0f64, |m, v| m.max(*v)) - 1.0);
        // Reset reproduces the run exactly.
        ctrl.reset();
        let (y2, _) = run(
            &mut ctrl,
            &mut Plant::new(pm.clone(), None),
            &vec![1.0; 1000],
        );
        assert_eq!(y, y2, "{name}");
    }
    // 001 Table 1: the Smith predictor cuts the overshoot of PI+HC+IS.
    println!("overshoot PI+HC+IS, PI+HC+IS+SP: {overshoot:?}");
    assert!(overshoot[1] < overshoot[0], "overshoot {overshoot:?}");
}

#[test]
fn ff_mpc_i_tracks_the_hysteretic_000_plant_better_than_mpc_alone() {
    let g = ming_model();
    let h = PrandtlIshlinskii::ming2018_table1();
    let r: Vec<f64> = (0..10000)
        .map(|k| 4.0 - 3.5 * (2.0 * PI * 1.0 * k as f64 * TS_000).cos())
        .collect();
    let rmse = |ctrl: &mut MpcLoop| -> f64 {
        let (y, _) = run(ctrl, &mut Plant::new(g.clone(), Some(h.clone())), &r);
        let n = 5000;
        (y[n..]
            .iter()
            .zip(&r[n..])
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            / n as f64)
            .sqrt()
    };
    let mpc = || Mpc::new(&g, paper_mpc_config(), None).unwrap();
    let mut mpc_only = MpcLoop::new(mpc(), None, None).unwrap();
    let integral = IntegralCompensator::new(IntegralConfig::new(350.0, TS_000).unwrap());
    let ff: HysteresisCompensator = InverseMultiplicativeFf::new(h.clone()).unwrap().into();
    let mut full = MpcLoop::new(mpc(), Some(integral), Some(ff)).unwrap();
    let (e_mpc, e_full) = (rmse(&mut mpc_only), rmse(&mut full));
    println!("1 Hz sine RMSE: MPC {e_mpc:.3e}, FF+MPC+I {e_full:.3e}");
    assert!(e_full < 0.5 * e_mpc, "FF+MPC+I {e_full} vs MPC {e_mpc}");
    assert!(e_full < 0.01, "FF+MPC+I rmse {e_full}");
}

#[test]
fn short_reference_window_holds_its_last_value() {
    // A caller that cannot preview passes fewer samples; the MPC then assumes the
    // reference stays at the last one given, i.e. a constant window.
    let g = ming_model();
    for cons in [None, Some(bench_constraints())] {
        let mk =
            || MpcLoop::new(Mpc::new(&g, paper_mpc_config(), cons).unwrap(), None, None).unwrap();
        let (mut full, mut short) = (mk(), mk());
        let (mut p1, mut p2) = (Plant::new(g.clone(), None), Plant::new(g.clone(), None));
        for k in 0..500 {
            let r = if k < 100 {
                1.0
            } else {
                3.0 + (0.02 * k as f64).sin()
            };
            let u1 = full.step(&[r, 2.0, 2.0, 2.0, 2.0], p1.output());
            let u2 = short.step(&[r, 2.0], p2.output());
            assert!(
                (u1 - u2).abs() < 1e-10 * (1.0 + u1.abs()),
                "k={k}: {u1} vs {u2}"
            );
            p1.apply(u1);
            p2.apply(u2);
        }
    }
}

#[test]
fn smith_loop_frequency_response_matches_the_eq13_transfer_function() {
    // Simulated PI+IS+SP around P = P_m against T(z) = C P/(1 + C P)·IS(z), built
    // from the linear module's discrete PI and ZV transfer functions (the forms the
    // margins are computed with) and P_m as the loop sees it (D·z^-1).
    let pm = pm_model();
    let (f, zeta) = pm_mode();
    let d = ZvShaperDesign::from_mode(f, zeta).unwrap();
    let c_tf = DiscretePiTf::new(1.2, 3500.0, TS_001).unwrap();
    let is_tf = ZvTf::new(d.a1(), d.a2(), d.t2_s())
        .unwrap()
        .discretise(TS_001)
        .unwrap();
    for freq_hz in [50.0, 400.0, 1878.0, 3000.0] {
        let mut ctrl = PiLoop::new(
            Pi::new(PiConfig::new(1.2, 3500.0, TS_001).unwrap()),
            None,
            Some(ZvShaper::new(d, TS_001, DelayMode::Interpolate).unwrap()),
            Some(SmithPredictor::new(pm.clone())),
        )
        .unwrap();
        let w = 2.0 * PI * freq_hz * TS_001;
        let r: Vec<f64> = (0..6000).map(|k| (w * k as f64).sin()).collect();
        let (y, _) = run(&mut ctrl, &mut Plant::new(pm.clone(), None), &r);
        // Least-squares fit y ≈ a sin + b cos + c over the settled part.
        let ks: Vec<usize> = (3000..6000).collect();
        let m = DMatrix::from_fn(ks.len(), 3, |i, j| {
            let k = ks[i] as f64;
            [(w * k).sin(), (w * k).cos(), 1.0][j]
        });
        let rhs = DVector::from_iterator(ks.len(), ks.iter().map(|&k| y[k]));
        let coef = m.clone().svd(true, true).solve(&rhs, 1e-12).unwrap();
        // sin(ωk) through T gives |T| sin(ωk + ∠T) = Re T · sin + Im T · cos.
        let measured = Complex::new(coef[0], coef[1]);
        let z = Complex::from_polar(1.0, w);
        let (c, p, is) = (c_tf.eval(z), pm.eval_z_sensor(z), is_tf.eval(z));
        let t = c * p / (1.0 + c * p) * is;
        assert!(
            (measured - t).norm() < 1e-6 * (1.0 + t.norm()),
            "{freq_hz} Hz: {measured} vs {t}"
        );
    }
}
