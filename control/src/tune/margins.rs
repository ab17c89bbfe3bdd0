//! The loop transfer function `L(z)` of a built controller on the model's linear
//! chain, for gain and phase margins.
//!
//! Both loops are linear once the hysteresis compensator is taken as a perfect
//! inverse (the margins are those of the linear part) and the MPC's bounds are
//! inactive. With `P(z)` the chain as the sensor sees it
//! ([`DiscreteSs::eval_z_sensor`]) and negative feedback `u = −C y` (reference at 0):
//!
//! - 000's MPC (eq 26) with the integral of eq 29: `Δv(k) = −(Ψ F_2 + K_i T_s) y(k)
//!   − Ψ F_1 Δx̂(k)`, with the model copy `Δx̂(k+1) = A_d Δx̂(k) + B_d Δv(k)` (the
//!   MPC's prediction model, [`linear_chain_ss_without_modes`]). With
//!   `G_1(z) = Ψ F_1 (zI − A_d)⁻¹ B_d`, `C(z) = (Ψ F_2 + K_i T_s) / ((1 − z⁻¹)(1 + G_1(z)))`.
//! - 001's PI loop (Fig. 8): `u_c = C_PI (r − y − y_sp)`, `u_s = IS u_c`,
//!   `y_sp = P_0 u_c − P u_s` with the Smith predictor (`P_0` the chain without its
//!   input delay), 0 without; so `L = IS C_PI P / (1 + C_PI (P_0 − P IS))` with the
//!   predictor and `IS C_PI P` without (`IS = 1` without a shaper).

use nalgebra::{Complex, DMatrix};
use thiserror::Error;

use crate::controller_config::ConfiguredController;
use crate::linear::{
    DiscretePiTf, DiscreteSs, EigError, FreqGrid, LoopPartError, MarginError, Margins, SsError,
    discrete_loop_margins, eigenvalues,
};
use crate::model::Model;
use crate::stage::{
    creep_lags, linear_chain_ss, linear_chain_ss_without_delay, linear_chain_ss_without_modes,
    linear_chain_ss_without_modes_or_creep,
};

/// Why the margins of a loop could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum LoopError {
    /// The model's linear chain could not be realised as one state space.
    #[error("in the model's linear chain: {0}")]
    Chain(#[from] SsError),
    /// A loop element was refused.
    #[error("in the loop: {0}")]
    Part(#[from] LoopPartError),
    /// The closed loop's poles could not be computed.
    #[error("closed-loop poles: {0}")]
    Poles(#[from] EigError),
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
            let (d, creep) = mpc_model(model, m.creep().is_some())?;
            let g1 = copy_output(&d, psi_f1)?;
            let k = psi_f2[0] + m.integral().map_or(0.0, |i| i.ki_ts());
            let l = |z: Complex<f64>| {
                let c = k / ((one - one / z) * (one + g1.eval_z(z)));
                c * creep.eval(z) * p.eval_z_sensor(z)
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

/// Whether the MPC loop on `model`'s linear chain is stable: every pole of the closed
/// loop strictly inside the unit circle; `None` for the other loops (their margins
/// stand alone). Margins do not see a loop that is unstable with positive margins
/// (a Nyquist plot that encircles −1), which an MPC whose internal model holds a
/// lightly damped mode can give.
///
/// With `w = u(k−1) + u_i(k−1)` (the MPC's last output and the integral), the state
/// `[x_p; Δx̂; w; x_c]` of plant (the whole chain), model copy (the MPC's prediction
/// model, the chain without its found modes, and without its creep when the loop
/// inverts it), command and creep compensator evolves as
/// `Δv = −Ψ F_1 Δx̂ − (Ψ F_2 + K_i T_s) C_p x_p`, `v = w + Δv`,
/// `w_c = v − Σ x_c/G(1)`, `x_p' = A_p x_p + B_p w_c`, `Δx̂' = A_d Δx̂ + B_d Δv`,
/// `w' = v`, `x_c' = a x_c + (1 − a) g w_c`.
pub fn mpc_loop_is_stable(
    c: &ConfiguredController,
    model: &Model,
) -> Result<Option<bool>, LoopError> {
    let ConfiguredController::Mpc(m) = c else {
        return Ok(None);
    };
    let p = linear_chain_ss(model)?;
    let (d, creep) = mpc_model(model, m.creep().is_some())?;
    let (np, nd, ncr) = (p.order(), d.order(), creep.lags.len());
    let psi_f = m.mpc().psi_f();
    let (psi_f1, psi_f2) = psi_f.split_at(psi_f.len() - 1);
    let k = psi_f2[0] + m.integral().map_or(0.0, |i| i.ki_ts());
    let (ap, bp, cp) = (p.a(), p.b_flat(), p.c_flat());
    let (ad, bd) = (d.a(), d.b_flat());
    let size = np + nd + 1 + ncr;
    let iw = np + nd;
    // Rows over the state [x_p; Δx̂; w; x_c]: Δv, v = w + Δv, and the creep
    // compensator's output w_c = v − Σ x_c/G(1), which drives the plant.
    let mut dv = vec![0.0; size];
    for j in 0..np {
        dv[j] = -k * cp[j];
    }
    for j in 0..nd {
        dv[np + j] = -psi_f1[j];
    }
    let mut v = dv.clone();
    v[iw] += 1.0;
    let mut wc = v.clone();
    for i in 0..ncr {
        wc[iw + 1 + i] -= creep.inv_dc_gain;
    }
    let mut a = DMatrix::zeros(size, size);
    for i in 0..np {
        for j in 0..np {
            a[(i, j)] = ap[(i, j)];
        }
        for (j, x) in wc.iter().enumerate() {
            a[(i, j)] += bp[i] * x;
        }
    }
    for i in 0..nd {
        for j in 0..nd {
            a[(np + i, np + j)] = ad[(i, j)];
        }
        for (j, x) in dv.iter().enumerate() {
            a[(np + i, j)] += bd[i] * x;
        }
    }
    for (j, x) in v.iter().enumerate() {
        a[(iw, j)] = *x;
    }
    for (i, &(ai, gi)) in creep.lags.iter().enumerate() {
        let r = iw + 1 + i;
        for (j, x) in wc.iter().enumerate() {
            a[(r, j)] += (1.0 - ai) * gi * x;
        }
        a[(r, r)] += ai;
    }
    let radius = eigenvalues(&a)?
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    Ok(Some(radius < 1.0 - 1e-9))
}

/// The creep lags an MPC loop inverts, as `(a_i, g_i)`, and `1/G(1)` (see
/// [`crate::controller::CreepCompensator`]).
struct CreepLags {
    lags: Vec<(f64, f64)>,
    inv_dc_gain: f64,
}

impl CreepLags {
    /// `1/(1 + Σ C_i(z)/G(1))`, the compensator's transfer function.
    fn eval(&self, z: Complex<f64>) -> Complex<f64> {
        let one = Complex::new(1.0, 0.0);
        let c: Complex<f64> = self
            .lags
            .iter()
            .map(|&(a, g)| g * (1.0 - a) / (z - a))
            .sum();
        one / (one + c * self.inv_dc_gain)
    }
}

/// The MPC's prediction model on `model` and the creep lags it inverts (none unless
/// `with_creep`), as `ControllerConfig::build` makes them.
fn mpc_model(model: &Model, with_creep: bool) -> Result<(DiscreteSs, CreepLags), LoopError> {
    if !with_creep {
        let none = CreepLags {
            lags: Vec::new(),
            inv_dc_gain: 0.0,
        };
        return Ok((linear_chain_ss_without_modes(model)?, none));
    }
    let d = linear_chain_ss_without_modes_or_creep(model)?;
    let ts_s = d.ts_s();
    let lags = creep_lags(model)
        .into_iter()
        .map(|(tau_s, g)| ((-ts_s / tau_s).exp(), g))
        .collect();
    let inv_dc_gain = 1.0 / d.dc_gain()?;
    Ok((d, CreepLags { lags, inv_dc_gain }))
}
