//! The controller a configuration builds: one enum over the three loops, so the
//! per-sample call is a match and an inlined loop step, and a parameter swap can hand
//! the running loop's state to its replacement.

use crate::controller::{
    AdoptError, Adoption, Controller, Handover, HysteresisCompensator, MpcLoop, OpenLoop, PiLoop,
};
use crate::qp::QpStatus;
use crate::stage::Amplifier;

/// A runnable controller built by [`ControllerConfig::build`](super::ControllerConfig::build).
///
/// The variants hold the loops inline, not boxed: the MPC loop (about 1.3 kB, most of
/// it the QP's inline bookkeeping) is much larger than the others, but a box would add
/// a pointer chase to every sample, and the controller is built once per swap.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum ConfiguredController {
    /// Open loop, optionally with a compensator (000's "Without" and FF).
    OpenLoop(OpenLoop),
    /// 000's MPC family.
    Mpc(MpcLoop),
    /// 001's PI family.
    Pi(PiLoop),
}

impl ConfiguredController {
    /// The `controller.kind` it was built from: `open_loop`, `mpc` or `pi`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::OpenLoop(_) => "open_loop",
            Self::Mpc(_) => "mpc",
            Self::Pi(_) => "pi",
        }
    }

    /// Whether it predicts with an internal model of the stage (the MPC, and the PI
    /// loop with its Smith predictor): the model's linear chain
    /// ([`crate::stage::linear_chain_ss`]).
    pub fn has_internal_model(&self) -> bool {
        match self {
            Self::OpenLoop(_) => false,
            Self::Mpc(_) => true,
            Self::Pi(c) => c.smith().is_some(),
        }
    }

    /// The hysteresis compensator in front of the stage, if any.
    pub fn compensator(&self) -> Option<&HysteresisCompensator> {
        match self {
            Self::OpenLoop(c) => c.compensator(),
            Self::Mpc(c) => c.compensator(),
            Self::Pi(c) => c.compensator(),
        }
    }

    /// The amplifier the MPC or the PI loop limits its command to, with anti-windup
    /// (`None` for the open loop, whose feedforward has its own limits).
    pub fn amplifier(&self) -> Option<&Amplifier> {
        match self {
            Self::Mpc(c) => Some(c.amplifier()),
            Self::Pi(c) => Some(c.amplifier()),
            Self::OpenLoop(_) => None,
        }
    }

    /// The sample time it was built for, seconds (`None` for the open loop, which has no dynamics).
    pub fn ts_s(&self) -> Option<f64> {
        match self {
            Self::OpenLoop(_) => None,
            Self::Mpc(c) => Some(c.mpc().ts_s()),
            Self::Pi(c) => Some(c.pi().config().ts_s()),
        }
    }

    /// How many constrained-MPC steps fell back to the clamped closed form (QP not solved).
    ///
    /// Counted since construction or [`Controller::reset`], and continued across
    /// [`ConfiguredController::adopt_state`]; 0 without constraints.
    pub fn qp_fallbacks(&self) -> u64 {
        match self {
            Self::Mpc(c) => c.mpc().fallbacks(),
            _ => 0,
        }
    }

    /// The status of the last step's QP, or `None` without constraints.
    pub fn last_qp_status(&self) -> Option<QpStatus> {
        match self {
            Self::Mpc(c) => c.mpc().last_qp_status(),
            _ => None,
        }
    }

    /// The input range `[u_min, u_max]` the constrained MPC assumes (000 eq 25), or `None`.
    ///
    /// The bounds apply to the MPC's manipulated variable `v`, the input of its model
    /// of the dynamics; with a hysteresis compensator the actuator voltage differs
    /// from `v` by the compensation, and its safe range is the model's `input`.
    pub fn assumed_input_range(&self) -> Option<(f64, f64)> {
        match self {
            Self::Mpc(c) => c.mpc().constraints().map(|k| (k.u_min(), k.u_max())),
            _ => None,
        }
    }

    /// The bounds the controller itself puts on the command it writes, V, if any: the
    /// constrained MPC's `[u_min, u_max]` (000 eq 25) when its output is the command
    /// (no integral added after it, no compensator turning it into another voltage).
    /// The loop clamps every command to these as well as to the stage's limits.
    pub fn command_bounds(&self) -> Option<(f64, f64)> {
        match self {
            Self::Mpc(c) if c.integral().is_none() && c.compensator().is_none() => {
                self.assumed_input_range()
            }
            _ => None,
        }
    }

    /// Takes over the dynamic state of the running controller `old` for a bumpless
    /// parameter swap at a sample boundary: call it on the new controller (built
    /// outside the loop) between two steps, then step the new one. No allocation.
    ///
    /// Within one loop kind, the loop's `adopt_state` ([`MpcLoop::adopt_state`],
    /// [`PiLoop::adopt_state`], [`OpenLoop::adopt_state`]) takes over each part whose
    /// state means the same in both; the result says per part what was taken over and
    /// what starts from rest. Across kinds nothing is: the new controller is reset and
    /// every part it has is reported as [`Handover::Reset`]. Loops with different
    /// sample times refuse. The preview (`np` for the MPC) may change: the caller's
    /// reference window follows [`Controller::preview`].
    pub fn adopt_state(&mut self, old: &ConfiguredController) -> Result<Adoption, AdoptError> {
        match (self, old) {
            (Self::OpenLoop(new), Self::OpenLoop(old)) => Ok(new.adopt_state(old)),
            (Self::Mpc(new), Self::Mpc(old)) => new.adopt_state(old),
            (Self::Pi(new), Self::Pi(old)) => new.adopt_state(old),
            (new, old) => {
                if let (Some(a), Some(b)) = (new.ts_s(), old.ts_s())
                    && (a - b).abs() > 1e-9 * a.abs().max(b.abs())
                {
                    return Err(AdoptError::SampleTime {
                        new_ts_s: a,
                        old_ts_s: b,
                    });
                }
                new.reset();
                Ok(new.parts_at_rest())
            }
        }
    }

    /// Every part this controller has, reported as starting from rest.
    fn parts_at_rest(&self) -> Adoption {
        let at_rest = |present: bool| {
            if present {
                Handover::Reset
            } else {
                Handover::Absent
            }
        };
        match self {
            Self::OpenLoop(c) => Adoption {
                compensator: at_rest(c.compensator().is_some()),
                ..Adoption::NONE
            },
            Self::Mpc(c) => Adoption {
                mpc_command: Handover::Reset,
                mpc_model: Handover::Reset,
                integral: at_rest(c.integral().is_some()),
                compensator: at_rest(c.compensator().is_some()),
                ..Adoption::NONE
            },
            Self::Pi(c) => Adoption {
                pi: Handover::Reset,
                shaper: at_rest(c.shaper().is_some()),
                smith: at_rest(c.smith().is_some()),
                compensator: at_rest(c.compensator().is_some()),
                ..Adoption::NONE
            },
        }
    }
}

// The dispatch is a compare and a jump to the loop's own `step`: forced inline so the
// caller's loop holds one call per sample, as it would with the loop itself.
impl Controller for ConfiguredController {
    #[inline(always)]
    fn preview(&self) -> usize {
        match self {
            Self::OpenLoop(c) => c.preview(),
            Self::Mpc(c) => c.preview(),
            Self::Pi(c) => c.preview(),
        }
    }

    #[inline(always)]
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        match self {
            Self::OpenLoop(c) => c.step(r, y),
            Self::Mpc(c) => c.step(r, y),
            Self::Pi(c) => c.step(r, y),
        }
    }

    fn reset(&mut self) {
        match self {
            Self::OpenLoop(c) => c.reset(),
            Self::Mpc(c) => c.reset(),
            Self::Pi(c) => c.reset(),
        }
    }
}

// The loop thread receives the controller from the thread that built it.
const _: () = {
    const fn assert_send<T: Send + 'static>() {}
    assert_send::<ConfiguredController>();
};
