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
//!
//! Parameter swaps: each loop's `adopt_state` lets a loop built with new gains take
//! over a running loop's dynamic state at a sample boundary, without allocating, and
//! reports per part what it took over ([`Adoption`]). The state is taken over only
//! where it means the same in both loops: a loop with another compensator kind (or
//! one with and one without) feeds its parts in other units (voltage or desired
//! displacement), so it starts from rest.

use thiserror::Error;

use super::Controller;
use super::creep::CreepCompensator;
use super::feedforward::HysteresisCompensator;
use super::integral::IntegralCompensator;
use super::mpc::Mpc;
use super::pi::Pi;
use super::shaper::ZvShaper;
use super::smith::SmithPredictor;
use crate::stage::Amplifier;

/// What happened to one part of a loop in a parameter swap (`adopt_state`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handover {
    /// The new loop has no such part.
    Absent,
    /// The part took over the running loop's state.
    Adopted,
    /// The part took over what the running loop's state could give; the rest was set as if the input had been steady.
    Partial,
    /// The part starts from rest: the running loop had no state that fits it.
    Reset,
}

/// Per-part result of a parameter swap: which state the new loop took over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Adoption {
    /// The MPC's previous output `u(k−1)` and applied command `v(k−1)` (000 eq 27).
    pub mpc_command: Handover,
    /// The MPC's model copy `Δx̂` (000 eq 19), kept only with the same `Ad`, `Bd`.
    pub mpc_model: Handover,
    /// The integral `u_i` of 000 eqs 28-29.
    pub integral: Handover,
    /// The PI integrator (001), set for a bumpless transfer.
    pub pi: Handover,
    /// The ZV shaper's delay line (001 eq 20).
    pub shaper: Handover,
    /// The Smith predictor's two model copies (001 eq 10).
    pub smith: Handover,
    /// The hysteresis compensator's play operators (000 eq 6, 001 eq 3).
    pub compensator: Handover,
}

impl Adoption {
    /// Every part absent.
    pub const NONE: Adoption = Adoption {
        mpc_command: Handover::Absent,
        mpc_model: Handover::Absent,
        integral: Handover::Absent,
        pi: Handover::Absent,
        shaper: Handover::Absent,
        smith: Handover::Absent,
        compensator: Handover::Absent,
    };

    /// The parts by name, in declaration order.
    pub fn parts(&self) -> [(&'static str, Handover); 7] {
        [
            ("mpc_command", self.mpc_command),
            ("mpc_model", self.mpc_model),
            ("integral", self.integral),
            ("pi", self.pi),
            ("shaper", self.shaper),
            ("smith", self.smith),
            ("compensator", self.compensator),
        ]
    }

    /// Whether every part of the new loop took over its whole state.
    pub fn is_complete(&self) -> bool {
        self.parts()
            .iter()
            .all(|(_, h)| matches!(h, Handover::Absent | Handover::Adopted))
    }
}

/// Why a loop refused another loop's state.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum AdoptError {
    /// The two loops run at different sample times, so their states do not correspond.
    #[error(
        "field `ts_s`: {new_ts_s} is not allowed (allowed: the running controller's ts_s = {old_ts_s})"
    )]
    SampleTime {
        /// The new loop's sample time.
        new_ts_s: f64,
        /// The running loop's sample time.
        old_ts_s: f64,
    },
}

fn present(part: bool) -> Handover {
    if part {
        Handover::Reset
    } else {
        Handover::Absent
    }
}

/// Both without a compensator, or both with one of the same kind.
fn same_compensator(a: &Option<HysteresisCompensator>, b: &Option<HysteresisCompensator>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => a.same_kind(b),
        _ => false,
    }
}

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

    /// Takes over `old`'s compensator state for a parameter swap (no allocation).
    pub fn adopt_state(&mut self, old: &OpenLoop) -> Adoption {
        let mut a = Adoption::NONE;
        if let Some(c) = &mut self.comp {
            a.compensator = match &old.comp {
                Some(o) => c.adopt_state(o),
                None => {
                    c.reset();
                    Handover::Reset
                }
            };
        }
        a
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
/// the voltage itself belong to the actuator, not to eq 25.
///
/// Without an amplifier ([`MpcLoop::with_amplifier`]) the integral has no
/// anti-windup (000 has none): while `v` sits on a bound it keeps integrating, and
/// a jump of `K_i·Ts·e` larger than `Δu_max` can make the QP infeasible, which the
/// MPC then counts as a fallback. With one (a model whose stage saturates or is slew
/// limited), the command stays within the amplifier's rails and slew step; where
/// it is limited, the command the stage got is carried back (`v_a = v − c·(u − u_a)`,
/// `c` the feedforward's command gain, 1 without it: the creep compensator and
/// eq 6 have slope 1 and `1/c` in `v` at the current sample), the
/// MPC's `u(k)` and model copy take `v_a`, and the integral holds while the error
/// pushes further into the limit (conditional integration).
#[derive(Debug, Clone)]
pub struct MpcLoop {
    mpc: Mpc,
    integral: Option<IntegralCompensator>,
    comp: Option<HysteresisCompensator>,
    /// The found creep, inverted between `v` and the compensator ([`MpcLoop::with_creep`]).
    creep: Option<CreepCompensator>,
    /// The stage's amplifier the command is limited to ([`MpcLoop::with_amplifier`]).
    limit: CommandLimit,
    /// `Ψ F_2 + K_i·Ts`: without constraints, `v(k) = v_0(k) − y_gain·y(k)` (see [`MpcLoop::step`]).
    y_gain: f64,
    v: f64,
}

/// The stage's amplifier a loop limits its command to, with the last command it
/// passed and how many it cut ([`MpcLoop`], [`PiLoop`]).
#[derive(Debug, Clone, Copy, Default)]
struct CommandLimit {
    amplifier: Amplifier,
    /// `u(k−1)`, the last command after the amplifier's limits.
    u_last: f64,
    /// Samples at which the amplifier limited the command.
    limited: u64,
}

impl CommandLimit {
    /// `u_raw` as the amplifier passes it after the last command.
    #[inline]
    fn output(&self, u_raw: f64) -> f64 {
        self.amplifier.output(u_raw, self.u_last)
    }

    /// Records `u`, the command the stage got; `cut` when the limits changed it.
    #[inline]
    fn passed(&mut self, u: f64, cut: bool) {
        if cut {
            self.limited += 1;
        }
        self.u_last = u;
    }

    /// Back at rest.
    fn reset(&mut self) {
        self.u_last = 0.0;
        self.limited = 0;
    }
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
        let y_gain = mpc.psi_f2() + integral.as_ref().map_or(0.0, |i| i.ki_ts());
        Ok(Self {
            mpc,
            integral,
            comp,
            creep: None,
            limit: CommandLimit::default(),
            y_gain,
            v: 0.0,
        })
    }

    /// The loop limiting its command to `amplifier` (the stage's rails and slew
    /// limit), with the anti-windup of the type's docs.
    pub fn with_amplifier(mut self, amplifier: Amplifier) -> Self {
        self.limit.amplifier = amplifier;
        self
    }

    /// The amplifier the command is limited to (ideal unless given).
    pub fn amplifier(&self) -> &Amplifier {
        &self.limit.amplifier
    }

    /// Samples at which the amplifier limited the command since rest.
    pub fn limited_samples(&self) -> u64 {
        self.limit.limited
    }

    /// The loop with `creep` inverting the stage's creep on the command `v`, before
    /// the hysteresis compensator; the MPC's model is then the chain without creep.
    pub fn with_creep(mut self, creep: CreepCompensator) -> Self {
        self.creep = Some(creep);
        self
    }

    /// The creep compensator, if any.
    pub fn creep(&self) -> Option<&CreepCompensator> {
        self.creep.as_ref()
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

    /// Takes over `old`'s dynamic state for a parameter swap at a sample boundary (no allocation).
    ///
    /// With the same kind of compensator (or none in both): the MPC's state as
    /// [`Mpc::adopt_state`] describes, the integral `u_i` (so its contribution to `v`
    /// is continuous; a new integral starts at 0, and a removed one is folded into
    /// the MPC's `u(k−1)`), and the compensator's operators. Otherwise `v` means
    /// something else in the two loops and everything starts from rest.
    pub fn adopt_state(&mut self, old: &MpcLoop) -> Result<Adoption, AdoptError> {
        if !same_ts(self.mpc.ts_s(), old.mpc.ts_s()) {
            return Err(AdoptError::SampleTime {
                new_ts_s: self.mpc.ts_s(),
                old_ts_s: old.mpc.ts_s(),
            });
        }
        if !same_compensator(&self.comp, &old.comp) {
            self.reset();
            return Ok(Adoption {
                mpc_command: Handover::Reset,
                mpc_model: Handover::Reset,
                integral: present(self.integral.is_some()),
                compensator: present(self.comp.is_some()),
                ..Adoption::NONE
            });
        }
        let mut a = Adoption {
            mpc_command: Handover::Adopted,
            mpc_model: if self.mpc.adopt_state(&old.mpc) {
                Handover::Adopted
            } else {
                Handover::Reset
            },
            ..Adoption::NONE
        };
        match (&mut self.integral, &old.integral) {
            (Some(i), Some(o)) => {
                i.set_value(o.value());
                a.integral = Handover::Adopted;
            }
            (Some(i), None) => {
                i.reset();
                a.integral = Handover::Reset;
            }
            (None, Some(o)) => self
                .mpc
                .set_previous_output(old.mpc.previous_output() + o.value()),
            (None, None) => {}
        }
        if let (Some(c), Some(o)) = (&mut self.comp, &old.comp) {
            a.compensator = c.adopt_state(o);
        }
        match (&mut self.creep, &old.creep) {
            (Some(c), Some(o)) => {
                c.adopt_state(o);
            }
            (Some(c), None) => c.reset(),
            _ => {}
        }
        self.v = old.v;
        self.limit.u_last = old.limit.u_last;
        Ok(a)
    }
}

impl MpcLoop {
    /// The unconstrained step as one affine map of `y(k)` (see [`MpcLoop::step`]).
    #[inline(always)]
    fn step_affine(&mut self, r0: f64, rs: &[f64], y: f64) -> f64 {
        let free = self.mpc.free_increment(rs);
        let (ui, ki_ts) = match &self.integral {
            Some(i) => (i.value(), i.ki_ts()),
            None => (0.0, 0.0),
        };
        let v0 = (self.mpc.previous_output() + free) + (ui + ki_ts * r0);
        let gy = self.y_gain * y;
        let v = v0 - gy;
        let (over, u) = match (&mut self.comp, &mut self.creep) {
            (Some(HysteresisCompensator::InverseMultiplicative(ff)), None) => {
                let k = ff.inv_command_gain();
                ff.deliver((v0 * k + ff.offset()) - gy * k)
            }
            _ => self.command(v),
        };
        self.mpc.commit_increment(free - self.mpc.psi_f2() * y);
        self.finish(r0, y, v, over, u)
    }

    /// The actuator input `u_a` for `v`, through the creep compensator and the
    /// hysteresis compensator and within the amplifier's limits, and by how much the
    /// limits cut it, in units of `v`: `(over, u_a)`.
    #[inline(always)]
    fn command(&mut self, v: f64) -> (f64, f64) {
        let w = self.creep.as_mut().map_or(v, |c| c.apply(v));
        match &mut self.comp {
            Some(HysteresisCompensator::InverseMultiplicative(ff)) => {
                ff.deliver(w * ff.inv_command_gain() + ff.offset())
            }
            Some(c) => {
                let u_raw = c.apply(w);
                let u = self.limit.output(u_raw);
                (u_raw - u, u)
            }
            None => {
                let u = self.limit.output(w);
                (w - u, u)
            }
        }
    }

    /// After the MPC's move: the integral, the command carried back by `over` where
    /// it was limited, the model copy; returns `u_a`.
    #[inline(always)]
    fn finish(&mut self, r0: f64, y: f64, v: f64, over: f64, u: f64) -> f64 {
        let e = r0 - y;
        let v_a = if over == 0.0 {
            if let Some(i) = &mut self.integral {
                i.update(r0, y);
            }
            v
        } else {
            if let Some(i) = &mut self.integral
                && over * e < 0.0
            {
                i.update(r0, y);
            }
            let v_a = v - over;
            let ui = self.integral.as_ref().map_or(0.0, |i| i.value());
            self.mpc.set_previous_output(v_a - ui);
            v_a
        };
        self.mpc.apply_input(v_a);
        self.v = v_a;
        self.limit.passed(u, over != 0.0);
        u
    }
}

impl Controller for MpcLoop {
    fn preview(&self) -> usize {
        self.mpc.config().np()
    }

    /// Without constraints, eqs 26 and 29 (and eq 6 of the inverse multiplicative
    /// feedforward) are affine in the reading: `v(k) = v_0(k) − (Ψ F_2 + K_i·Ts) y(k)`
    /// with `v_0 = u(k−1) + Ψ R_s − Ψ F_1 Δx̂(k) + u_i(k−1) + K_i·Ts·r(k)`, and
    /// `u(k) = (v_0(k) + u(k−1) − H[u](k−1)) − (Ψ F_2 + K_i·Ts) y(k)`. Everything but
    /// the last product and difference is formed before `y(k)` is needed, so the
    /// command waits on two operations after the reading. The parts' own states
    /// (`u(k)` of the MPC, `u_i(k)`) are updated as their equations say, off that
    /// path; the results differ from evaluating the parts one after the other by
    /// rounding only.
    #[inline]
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        let (r0, rs) = match r.split_first() {
            Some((r0, rs)) => (*r0, rs),
            None => (0.0, r),
        };
        if !self.mpc.is_constrained() {
            return self.step_affine(r0, rs, y);
        }
        // u_i(k) as eq 28 would give it, committed by `finish` unless held.
        let bias = match &self.integral {
            Some(i) => i.value() + i.ki_ts() * (r0 - y),
            None => 0.0,
        };
        let v = self.mpc.compute(rs, y, bias) + bias;
        let (over, u) = self.command(v);
        self.finish(r0, y, v, over, u)
    }

    fn reset(&mut self) {
        self.mpc.reset();
        if let Some(c) = &mut self.creep {
            c.reset();
        }
        if let Some(i) = &mut self.integral {
            i.reset();
        }
        if let Some(c) = &mut self.comp {
            c.reset();
        }
        self.v = 0.0;
        self.limit.reset();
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
///
/// With an amplifier ([`PiLoop::with_amplifier`], a model whose stage saturates or
/// is slew limited) the voltage stays within its rails and slew step, and where it
/// is limited the integral holds while the error pushes further into the limit
/// (conditional integration; the compensator, the shaper and the PI all raise the
/// voltage with `u_c`, so the error's sign says which way it pushes). 001 has none.
#[derive(Debug, Clone)]
pub struct PiLoop {
    pi: Pi,
    comp: Option<HysteresisCompensator>,
    shaper: Option<ZvShaper>,
    smith: Option<SmithPredictor>,
    /// The stage's amplifier the voltage is limited to ([`PiLoop::with_amplifier`]).
    limit: CommandLimit,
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
            limit: CommandLimit::default(),
        })
    }

    /// The loop limiting its voltage to `amplifier` (the stage's rails and slew
    /// limit), with the anti-windup of the type's docs.
    pub fn with_amplifier(mut self, amplifier: Amplifier) -> Self {
        self.limit.amplifier = amplifier;
        self
    }

    /// The amplifier the voltage is limited to (ideal unless given).
    pub fn amplifier(&self) -> &Amplifier {
        &self.limit.amplifier
    }

    /// Samples at which the amplifier limited the voltage since rest.
    pub fn limited_samples(&self) -> u64 {
        self.limit.limited
    }

    /// The stage got `old`'s last voltage, whatever the loop does with its parts:
    /// the slew step is counted from it, and the limited samples go on.
    fn carry_amplifier(&mut self, old: &PiLoop) {
        self.limit.u_last = old.limit.u_last;
        self.limit.limited = old.limit.limited;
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

    /// Takes over `old`'s dynamic state for a parameter swap at a sample boundary (no allocation).
    ///
    /// With the same kind of compensator (or none in both): the PI integrator by
    /// bumpless transfer ([`Pi::adopt_state`]), the shaper's past inputs
    /// ([`ZvShaper::adopt_history`]; a shaper new to the loop is filled with the
    /// last PI output), the Smith predictor's model copies if the nominal model is
    /// the same, and the compensator's operators. Otherwise the PI output means
    /// something else in the two loops (voltage or desired displacement) and
    /// everything starts from rest.
    pub fn adopt_state(&mut self, old: &PiLoop) -> Result<Adoption, AdoptError> {
        let (new_ts_s, old_ts_s) = (self.pi.config().ts_s(), old.pi.config().ts_s());
        if !same_ts(new_ts_s, old_ts_s) {
            return Err(AdoptError::SampleTime { new_ts_s, old_ts_s });
        }
        if !same_compensator(&self.comp, &old.comp) {
            self.reset();
            self.carry_amplifier(old);
            return Ok(Adoption {
                pi: Handover::Reset,
                shaper: present(self.shaper.is_some()),
                smith: present(self.smith.is_some()),
                compensator: present(self.comp.is_some()),
                ..Adoption::NONE
            });
        }
        self.pi.adopt_state(&old.pi);
        self.carry_amplifier(old);
        let mut a = Adoption {
            pi: Handover::Adopted,
            ..Adoption::NONE
        };
        if let Some(s) = &mut self.shaper {
            a.shaper = match &old.shaper {
                Some(o) => {
                    if s.adopt_history(o) {
                        Handover::Adopted
                    } else {
                        Handover::Partial
                    }
                }
                None => {
                    s.fill_history(old.pi.last_output());
                    Handover::Partial
                }
            };
        }
        if let Some(s) = &mut self.smith {
            a.smith = match &old.smith {
                // With another nominal model `adopt_state` leaves the copies at rest.
                Some(o) => {
                    if s.adopt_state(o) {
                        Handover::Adopted
                    } else {
                        Handover::Reset
                    }
                }
                None => {
                    s.reset();
                    Handover::Reset
                }
            };
        }
        if let (Some(c), Some(o)) = (&mut self.comp, &old.comp) {
            a.compensator = c.adopt_state(o);
        }
        Ok(a)
    }
}

impl Controller for PiLoop {
    #[inline]
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        let r0 = r.first().copied().unwrap_or(0.0);
        let y_sp = self.smith.as_ref().map_or(0.0, |s| s.correction());
        let e = r0 - y - y_sp;
        let u_c = self.pi.update(e);
        let u_s = match &mut self.shaper {
            Some(s) => s.apply(u_c),
            None => u_c,
        };
        if let Some(s) = &mut self.smith {
            s.advance(u_c, u_s);
        }
        let u_raw = match &mut self.comp {
            Some(c) => c.apply(u_s),
            None => u_s,
        };
        let u = self.limit.output(u_raw);
        let over = u_raw - u;
        if over * e > 0.0 {
            self.pi.hold(e);
        }
        self.limit.passed(u, over != 0.0);
        u
    }

    fn reset(&mut self) {
        self.pi.reset();
        self.limit.reset();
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
