//! Smith predictor around an inside-the-loop input shaper (001 eq 10, Fig. 7).
//!
//! With `C_s = P_m (1 − IS)` the correction `y_sp(k) = P_m[u_c](k) − P_m[u_s](k)`,
//! `u_s = IS[u_c]`, is subtracted from the feedback (`e = r − y − y_sp`), so that for
//! `P = P_m` the loop sees `P_m[u_c]`, the shaper's delay leaves the
//! characteristic equation and `T = C·P/(1 + C·P)·IS` (001 eq 13).
//!
//! With a stage delay `z⁻ᵈ` in the model (`P_m = z⁻ᵈ P_0`), the copy driven by `u_c`
//! runs the delay-free `P_0` (the classical Smith predictor, Smith 1957): the
//! correction `P_0[u_c] − P_m[u_s]` takes the shaper's delay and the stage's out of the
//! loop together, which then sees `P_0[u_c]`.
//!
//! Both copies of the nominal model follow the closed-loop timing convention: the
//! model output at sample `k` is `C x(k) + D·input(k−1)`, read before the new
//! command is known, so the correction never forms an algebraic loop.

use crate::linear::{DiscreteSs, SsState};

/// Two copies of the nominal model `P_m`, one driven by `u_c` (without the stage's
/// delay) and one by `u_s = IS[u_c]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SmithPredictor {
    model: DiscreteSs,
    /// The model the `u_c` copy runs: `model` without its delay (`model` itself when
    /// it has none).
    direct_model: DiscreteSs,
    direct: SsState,
    shaped: SsState,
    uc_prev: f64,
    us_prev: f64,
}

impl SmithPredictor {
    /// A predictor for the nominal model `model` (the discretised `P_m` of 001 eq 19), at rest.
    pub fn new(model: DiscreteSs) -> Self {
        Self::with_delay(model.clone(), model)
    }

    /// A predictor for `model = z⁻ᵈ delay_free` (a stage with a delay), at rest: the
    /// `u_c` copy runs `delay_free`, the `u_s` copy `model`.
    pub fn with_delay(model: DiscreteSs, delay_free: DiscreteSs) -> Self {
        let direct = delay_free.zero_state();
        let shaped = model.zero_state();
        Self {
            model,
            direct_model: delay_free,
            direct,
            shaped,
            uc_prev: 0.0,
            us_prev: 0.0,
        }
    }

    /// The nominal model.
    pub fn model(&self) -> &DiscreteSs {
        &self.model
    }

    /// `y_sp(k) = P_0[u_c](k) − P_m[u_s](k)`, from the inputs up to sample `k − 1`
    /// (`P_0 = P_m` without a stage delay).
    #[inline]
    pub fn correction(&self) -> f64 {
        let (d0, d) = (self.direct_model.d(), self.model.d());
        (self.direct_model.output_strict(&self.direct) + d0 * self.uc_prev)
            - (self.model.output_strict(&self.shaped) + d * self.us_prev)
    }

    /// Feeds sample `k`'s controller output `u_c` and shaped command `u_s` to the two copies.
    #[inline]
    pub fn advance(&mut self, u_c: f64, u_s: f64) {
        self.direct_model.advance(&mut self.direct, u_c);
        self.model.advance(&mut self.shaped, u_s);
        self.uc_prev = u_c;
        self.us_prev = u_s;
    }

    /// Takes over `old`'s two model copies if it holds the same nominal model; returns whether it did.
    ///
    /// With another model the copies are set to rest: both equal, so the correction
    /// starts at zero and by linearity grows only with `P_m[u_c − u_s]`. No allocation.
    pub fn adopt_state(&mut self, old: &SmithPredictor) -> bool {
        if self.model != old.model || self.direct_model != old.direct_model {
            self.reset();
            return false;
        }
        self.direct.x.copy_from_slice(&old.direct.x);
        self.shaped.x.copy_from_slice(&old.shaped.x);
        self.uc_prev = old.uc_prev;
        self.us_prev = old.us_prev;
        true
    }

    /// Returns both model copies to rest.
    pub fn reset(&mut self) {
        self.direct.x.fill(0.0);
        self.shaped.x.fill(0.0);
        self.uc_prev = 0.0;
        self.us_prev = 0.0;
    }
}
