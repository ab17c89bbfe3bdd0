//! The loop transfer function `L(z)` of a built controller on the model's linear
//! chain, for gain and phase margins.
//!
//! Both loops are linear once the hysteresis compensator is taken as a perfect
//! inverse (the margins are those of the linear part) and the MPC's bounds are
//! inactive. With `P(z)` the chain as the sensor sees it
//! ([`DiscreteSs::eval_z_sensor`]) and negative feedback `u = −C y` (reference at 0):
//!
//! - 000's MPC (eq 26) with the integral of eq 29: `Δv(k) = −(Ψ F_2 + K_i T_s) y(k)
//!   − Ψ F_1 Δx̂(k)`, with the model copy `Δx̂(k+1) = A_d Δx̂(k) + B_d Δv(k)`. With
//!   `G_1(z) = Ψ F_1 (zI − A_d)⁻¹ B_d`, `C(z) = (Ψ F_2 + K_i T_s) / ((1 − z⁻¹)(1 + G_1(z)))`.
//! - 001's PI loop (Fig. 8): `u_c = C_PI (r − y − y_sp)`, `u_s = IS u_c`,
//!   `y_sp = P_0 u_c − P u_s` with the Smith predictor (`P_0` the chain without its
//!   input delay), 0 without; so `L = IS C_PI P / (1 + C_PI (P_0 − P IS))` with the
//!   predictor and `IS C_PI P` without (`IS = 1` without a shaper).

use nalgebra::Complex;
use thiserror::Error;

use crate::controller_config::ConfiguredController;
use crate::linear::{
    DiscretePiTf, DiscreteSs, FreqGrid, LoopPartError, MarginError, Margins, SsError,
    discrete_loop_margins,
};
use crate::model::Model;
use crate::stage::{linear_chain_ss, linear_chain_ss_without_delay};

/// Why the margins of a loop could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum LoopError {
    /// The model's linear chain could not be realised as one state space.
    #[error("in the model's linear chain: {0}")]
    Chain(#[from] SsError),
    /// A loop element was refused.
    #[error("in the loop: {0}")]
    Part(#[from] LoopPartError),
    /// The margin search was refused.
    #[error("margins: {0}")]
    Margins(#[from] MarginError),
}

/// The lowest frequency the margins look at, Hz: below a tenth of the slowest
/// crossover of any piezo loop, above the integrators' pole at `z = 1`.
const F_MIN_HZ: f64 = 0.01;

/// Grid density on the way to the Nyquist frequency.
const POINTS_PER_DECADE: usize = 200;

/// Gain and phase margins of `c` on `model`'s linear chain; `None` for the open loop
/// (no feedback, nothing to lose).
pub fn loop_margins(c: &ConfiguredController, model: &Model) -> Result<Option<Margins>, LoopError> {
    let p = linear_chain_ss(model)?;
    let ts_s = p.ts_s();
    let grid = FreqGrid::new(F_MIN_HZ, 0.5 / ts_s, POINTS_PER_DECADE)?;
    let one = Complex::new(1.0, 0.0);
    match c {
        ConfiguredController::OpenLoop(_) => Ok(None),
        ConfiguredController::Mpc(m) => {
            let mpc = m.mpc();
            let psi_f = mpc.psi_f();
            let (psi_f1, psi_f2) = psi_f.split_at(psi_f.len() - 1);
            let g1 = copy_output(&p, psi_f1)?;
            let k = psi_f2[0] + m.integral().map_or(0.0, |i| i.ki_ts());
            let l = |z: Complex<f64>| {
                let c = k / ((one - one / z) * (one + g1.eval_z(z)));
                c * p.eval_z_sensor(z)
            };
            Ok(Some(discrete_loop_margins(l, ts_s, &grid)?))
        }
        ConfiguredController::Pi(pl) => {
            let cfg = pl.pi().config();
            let pi = DiscretePiTf::new(cfg.kp(), cfg.ki(), cfg.ts_s())?;
            let taps = pl.shaper().map(|s| s.impulse_response());
            let shaper = |z: Complex<f64>| match &taps {
                None => one,
                Some(h) => h
                    .iter()
                    .enumerate()
                    .map(|(i, &hi)| hi * z.powi(-(i as i32)))
                    .sum(),
            };
            let p0 = match pl.smith() {
                Some(_) => Some(linear_chain_ss_without_delay(model)?),
                None => None,
            };
            let l = |z: Complex<f64>| {
                let (c, is, pz) = (pi.eval(z), shaper(z), p.eval_z_sensor(z));
                match &p0 {
                    Some(p0) => is * c * pz / (one + c * (p0.eval_z_sensor(z) - pz * is)),
                    None => is * c * pz,
                }
            };
            Ok(Some(discrete_loop_margins(l, ts_s, &grid)?))
        }
    }
}

/// `Ψ F_1 (zI − A_d)⁻¹ B_d` as a state space: the MPC's model copy read through `Ψ F_1`.
fn copy_output(p: &DiscreteSs, psi_f1: &[f64]) -> Result<DiscreteSs, SsError> {
    let n = p.order();
    let rows = p.a_flat().chunks_exact(n).map(<[f64]>::to_vec).collect();
    DiscreteSs::new(rows, p.b_flat().to_vec(), psi_f1.to_vec(), 0.0, p.ts_s())
}
