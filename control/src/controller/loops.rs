//! The controllers of both papers as compositions behind [`Controller`].
//!
//! Each loop is a concrete struct whose optional parts are `Option`s of concrete
//! types (no boxed trait objects), so the per-sample path inlines:
//!
//! | 000 | construction |
//! |---|---|
//! | open loop / FF | [`OpenLoop`] without / with the inverse multiplicative FF |
//! | MPC, MPC+I, FF+MPC, FF+MPC+I (constrained or not) | [`MpcLoop`] |
//!
//! | 001 | construction |
//! |---|---|
//! | PI, PI+HC, PI+HC+IS, PI+HC+IS+SP | [`PiLoop`] with the parts present |
//!
//! Any other combination (MPC with the direct inverse, PI with the
//! multiplicative FF, a shaper without a Smith predictor, …) is built the same way.

use thiserror::Error;

use super::Controller;
use super::feedforward::HysteresisCompensator;
use super::integral::IntegralCompensator;
use super::mpc::Mpc;
use super::pi::Pi;
use super::shaper::ZvShaper;
use super::smith::SmithPredictor;

/// Relative tolerance on sample times that must agree between the parts of a loop.
const TS_REL_TOL: f64 = 1e-9;

fn same_ts(a: f64, b: f64) -> bool {
    (a - b).abs() <= TS_REL_TOL * a.abs().max(b.abs())
}

/// Why an [`OpenLoop`] was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum OpenLoopError {
    /// The gain is zero or not finite.
    #[error("field `gain`: {0} is not allowed (allowed: finite and != 0)")]
    Gain(f64),
}

/// Open loop: `u = r(k)/gain`, optionally through a hysteresis compensator.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenLoop {
    inv_gain: f64,
    comp: Option<HysteresisCompensator>,
}

impl OpenLoop {
    /// Inverts the static `gain` from command to output (e.g. the plant's DC gain), then `comp` if given.
    pub fn new(gain: f64, comp: Option<HysteresisCompensator>) -> Result<Self, OpenLoopError> {
        if !(gain.is_finite() && gain != 0.0) {
            return Err(OpenLoopError::Gain(gain));
        }
        Ok(Self {
            inv_gain: 1.0 / gain,
            comp,
        })
    }

    /// The hysteresis compensator, if any.
    pub fn compensator(&self) -> Option<&HysteresisCompensator> {
        self.comp.as_ref()
    }
}

impl Controller for OpenLoop {
    #[inline]
    fn step(&mut self, r: &[f64], _y: f64) -> f64 {
        let v = r.first().copied().unwrap_or(0.0) * self.inv_gain;
        match &mut self.comp {
            Some(c) => c.apply(v),
            None => v,
        }
    }

    fn reset(&mut self) {
        if let Some(c) = &mut self.comp {
            c.reset();
        }
    }
}

/// Why an [`MpcLoop`] was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum MpcLoopError {
    /// The integral compensation runs at another sample time than the MPC's model.
    #[error(
        "field `integral.ts_s`: {got} is not allowed (allowed: the MPC model's ts_s = {expected})"
    )]
    SampleTime {
        /// The integral's sample time.
        got: f64,
        /// The model's sample time.
        expected: f64,
    },
}

/// 000's loop (Fig. 6, Fig. 8b): MPC [+ integral compensation] [+ hysteresis compensator].
///
/// The MPC and the integral produce `v(k) = u_mpc(k) + u_i(k)`, the desired
/// hysteresis output (eq 29); the compensator, if any, turns it into the
/// actuator input `u(k)` (eq 6). The MPC's model copy is driven by `v`, the input
/// of the linear part it models. With constraints, the bounds of eq 25 apply to `v`,
/// the input of the MPC's model (the integral's current value is held over the
/// horizon; the move bounds apply to the MPC's own moves). With the feedforward the
/// actuator voltage `u` differs from `v` by the hysteresis inversion, so bounds on
/// the voltage itself belong to the actuator, not to eq 25. The integral has no
/// anti-windup (000 has none): while `v` sits on a bound it keeps integrating, and
/// a jump of `K_i·Ts·e` larger than `Δu_max` can make the QP infeasible, which the
/// MPC then counts as a fallback.
#[derive(Debug, Clone)]
pub struct MpcLoop {
    mpc: Mpc,
    integral: Option<IntegralCompensator>,
    comp: Option<HysteresisCompensator>,
    v: f64,
}

impl MpcLoop {
    /// Composes the parts; the integral must run at the MPC model's sample time.
    pub fn new(
        mpc: Mpc,
        integral: Option<IntegralCompensator>,
        comp: Option<HysteresisCompensator>,
    ) -> Result<Self, MpcLoopError> {
        if let Some(i) = &integral
            && !same_ts(i.config().ts_s(), mpc.ts_s())
        {
            return Err(MpcLoopError::SampleTime {
                got: i.config().ts_s(),
                expected: mpc.ts_s(),
            });
        }
        Ok(Self {
            mpc,
            integral,
            comp,
            v: 0.0,
        })
    }

    /// The MPC (its counters, last QP status, gains).
    pub fn mpc(&self) -> &Mpc {
        &self.mpc
    }

    /// The integral compensation, if any.
    pub fn integral(&self) -> Option<&IntegralCompensator> {
        self.integral.as_ref()
    }

    /// The hysteresis compensator, if any.
    pub fn compensator(&self) -> Option<&HysteresisCompensator> {
        self.comp.as_ref()
    }

    /// `v(k)` of the last step: the command before the hysteresis compensator.
    pub fn last_command(&self) -> f64 {
        self.v
    }
}

impl Controller for MpcLoop {
    fn preview(&self) -> usize {
        self.mpc.config().np()
    }

    #[inline]
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        let (r0, rs) = match r.split_first() {
            Some((r0, rs)) => (*r0, rs),
            None => (0.0, r),
        };
        let bias = match &mut self.integral {
            Some(i) => i.update(r0, y),
            None => 0.0,
        };
        let v = self.mpc.compute(rs, y, bias) + bias;
        self.mpc.apply_input(v);
        self.v = v;
        match &mut self.comp {
            Some(c) => c.apply(v),
            None => v,
        }
    }

    fn reset(&mut self) {
        self.mpc.reset();
        if let Some(i) = &mut self.integral {
            i.reset();
        }
        if let Some(c) = &mut self.comp {
            c.reset();
        }
        self.v = 0.0;
    }
}

/// Why a [`PiLoop`] was refused.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum PiLoopError {
    /// A part runs at another sample time than the PI controller.
    #[error(
        "field `{field}`: {got} is not allowed (allowed: the PI controller's ts_s = {expected})"
    )]
    SampleTime {
        /// `shaper.ts_s` or `smith.model.ts_s`.
        field: &'static str,
        /// Its sample time.
        got: f64,
        /// The PI controller's sample time.
        expected: f64,
    },
}

/// 001's loop (Fig. 8): PI [+ ZV shaper inside the loop] [+ Smith predictor] [+ hysteresis compensator].
///
/// Per sample: `e = r − y − y_sp`, `u_c = PI(e)`, `u_s = IS[u_c]` (or `u_c`), the
/// Smith predictor is fed `(u_c, u_s)`, and the compensator (001's direct inverse)
/// turns `u_s` into the actuator voltage. Without a shaper, `u_s = u_c` and the
/// predictor's correction stays zero.
#[derive(Debug, Clone)]
pub struct PiLoop {
    pi: Pi,
    comp: Option<HysteresisCompensator>,
    shaper: Option<ZvShaper>,
    smith: Option<SmithPredictor>,
}

impl PiLoop {
    /// Composes the parts; the shaper and the predictor's model must run at the PI's sample time.
    pub fn new(
        pi: Pi,
        comp: Option<HysteresisCompensator>,
        shaper: Option<ZvShaper>,
        smith: Option<SmithPredictor>,
    ) -> Result<Self, PiLoopError> {
        let expected = pi.config().ts_s();
        if let Some(s) = &shaper
            && !same_ts(s.ts_s(), expected)
        {
            return Err(PiLoopError::SampleTime {
                field: "shaper.ts_s",
                got: s.ts_s(),
                expected,
            });
        }
        if let Some(s) = &smith
            && !same_ts(s.model().ts_s(), expected)
        {
            return Err(PiLoopError::SampleTime {
                field: "smith.model.ts_s",
                got: s.model().ts_s(),
                expected,
            });
        }
        Ok(Self {
            pi,
            comp,
            shaper,
            smith,
        })
    }

    /// The PI controller.
    pub fn pi(&self) -> &Pi {
        &self.pi
    }

    /// The input shaper, if any.
    pub fn shaper(&self) -> Option<&ZvShaper> {
        self.shaper.as_ref()
    }

    /// The Smith predictor, if any.
    pub fn smith(&self) -> Option<&SmithPredictor> {
        self.smith.as_ref()
    }

    /// The hysteresis compensator, if any.
    pub fn compensator(&self) -> Option<&HysteresisCompensator> {
        self.comp.as_ref()
    }
}

impl Controller for PiLoop {
    #[inline]
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        let r0 = r.first().copied().unwrap_or(0.0);
        let y_sp = self.smith.as_ref().map_or(0.0, |s| s.correction());
        let u_c = self.pi.update(r0 - y - y_sp);
        let u_s = match &mut self.shaper {
            Some(s) => s.apply(u_c),
            None => u_c,
        };
        if let Some(s) = &mut self.smith {
            s.advance(u_c, u_s);
        }
        match &mut self.comp {
            Some(c) => c.apply(u_s),
            None => u_s,
        }
    }

    fn reset(&mut self) {
        self.pi.reset();
        if let Some(c) = &mut self.comp {
            c.reset();
        }
        if let Some(s) = &mut self.shaper {
            s.reset();
        }
        if let Some(s) = &mut self.smith {
            s.reset();
        }
    }
}
