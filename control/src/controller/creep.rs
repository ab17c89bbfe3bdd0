//! Creep compensation in the command path: the found creep lags, inverted.
//!
//! The model's creep (`creep` and `log_creep`) is a bank of first-order lags in
//! parallel with the dynamics, `y = (G + Σ C_i)[w]` with `C_i = g_i (1 − a_i)/(z − a_i)`
//! (`a_i = e^{−T_s/τ_i}`). The compensator runs the same lags, scaled by the DC gain
//! `G(1)` of the rest of the chain, on its own output and subtracts them:
//! `w_c(k) = v(k) − Σ x_i(k)/G(1)`, `x_i(k+1) = a_i x_i(k) + (1 − a_i) g_i w_c(k)`. So
//! `w_c = v/(1 + Σ C_i/G(1))` and the stage sees `(G + Σ C_i)/(1 + Σ C_i/G(1))`, which
//! is `G(1)` at DC and `G` wherever the lags have settled: the creep leaves the
//! command path, and the controller's model is the chain without it. The lags are
//! strictly proper, so there is no algebraic loop. No allocation after `new`.

/// One lag of the bank: `x(k+1) = a x(k) + (1 − a) g w(k)`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Lag {
    a: f64,
    gain: f64,
    x: f64,
}

/// The inverse of a model's creep lags, in front of the hysteresis compensator.
#[derive(Debug, Clone, PartialEq)]
pub struct CreepCompensator {
    lags: Vec<Lag>,
    inv_dc_gain: f64,
}

impl CreepCompensator {
    /// Lags `(τ_i, g_i)` (s, output unit per unit of `w`) at `ts_s`, against the DC gain
    /// `dc_gain` of the chain without them; `None` without lags, or for a DC gain
    /// that is zero or not finite (nothing to scale by).
    pub fn new(lags: &[(f64, f64)], ts_s: f64, dc_gain: f64) -> Option<Self> {
        if lags.is_empty() || !(dc_gain.is_finite() && dc_gain != 0.0) {
            return None;
        }
        let lags = lags
            .iter()
            .map(|&(tau_s, gain)| Lag {
                a: (-ts_s / tau_s).exp(),
                gain,
                x: 0.0,
            })
            .collect();
        Some(Self {
            lags,
            inv_dc_gain: 1.0 / dc_gain,
        })
    }

    /// How many lags it inverts.
    pub fn lags(&self) -> usize {
        self.lags.len()
    }

    /// `w_c(k)` for the command `v(k)`, and the lags advanced.
    #[inline]
    pub fn apply(&mut self, v: f64) -> f64 {
        let c: f64 = self.lags.iter().map(|l| l.x).sum();
        let w = v - c * self.inv_dc_gain;
        for l in &mut self.lags {
            l.x = l.a * l.x + (1.0 - l.a) * l.gain * w;
        }
        w
    }

    /// Takes over `old`'s lag states when it inverts as many lags (a parameter swap;
    /// no allocation); otherwise starts from rest. Whether it took them over.
    pub fn adopt_state(&mut self, old: &CreepCompensator) -> bool {
        if old.lags.len() != self.lags.len() {
            self.reset();
            return false;
        }
        for (l, o) in self.lags.iter_mut().zip(&old.lags) {
            l.x = o.x;
        }
        true
    }

    /// The lags at rest.
    pub fn reset(&mut self) {
        for l in &mut self.lags {
            l.x = 0.0;
        }
    }
}
