//! The controller configuration file `piezolab.controller/1`: which controller of the
//! two papers (or which combination of their parts) runs, with which gains.
//!
//! The file is JSON (documented in `docs/controller-config.md`, with a JSON Schema in
//! `docs/controller.schema.json`). [`ControllerFile`] mirrors it field for field;
//! [`ControllerConfig`] is the validated form, and [`ControllerConfig::build`] turns it
//! and a [`Model`] (the stage's `piezolab.model/1` file) into a runnable
//! [`ConfiguredController`]. The model supplies the sample time (`sample_rate_hz`),
//! the internal model of the MPC and of the Smith predictor (`dynamics`), the P-I
//! model of the inverse multiplicative feedforward (`hysteresis`) and a shaper's
//! `from_model` vibration mode; every gain is in the file, and none has a default.
//!
//! Reading is strict, as for the model file: unknown keys, unknown kinds, a wrong
//! `format` and every out-of-range value are errors that name the field's path and
//! the allowed range. This module parses and formats text only; reading and writing
//! files is the caller's.
//!
//! ```
//! use control::controller::Controller;
//! use control::controller_config::ControllerConfig;
//! use control::model::Model;
//!
//! let model = Model::from_json(r#"{"format": "piezolab.model/1", "sample_rate_hz": 5000.0,
//!   "input": {"unit": "V", "min": 0.0, "max": 10.0}, "output": {"unit": "V"},
//!   "dynamics": {"kind": "discrete_state_space", "a": [[0.5]], "b": [0.5], "c": [1.0], "d": 0.0}}"#)
//! .unwrap();
//! let config = ControllerConfig::from_json(r#"{"format": "piezolab.controller/1",
//!   "controller": {"kind": "mpc", "np": 4, "nc": 3, "q0": 1.0, "r0": 0.1,
//!                  "integral": {"ki": 350.0}}}"#)
//! .unwrap();
//! let mut c = config.build(&model).unwrap();
//! assert_eq!(c.preview(), 4);
//! let u = c.step(&[1.0; 5], 0.0);
//! assert!(u > 0.0);
//! ```

mod configured;

pub use configured::ConfiguredController;

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

use crate::controller::{
    DelayMode, DirectInverse, FfFront, HysteresisCompensator, IntegralCompensator, IntegralConfig,
    IntegralConfigError, InverseMultiplicativeFf, InverseMultiplicativeFfError, Mpc, MpcConfig,
    MpcConfigError, MpcConstraints, MpcConstraintsError, MpcError, MpcLoop, MpcLoopError, OpenLoop,
    OpenLoopError, Pi, PiConfig, PiConfigError, PiLoop, PiLoopError, QpBackend, SmithPredictor,
    ZvShaper, ZvShaperDesign, ZvShaperDesignError, ZvShaperError,
};
use crate::hysteresis::{HysteresisError, ModifiedPrandtlIshlinskii};
use crate::linear::{EigError, Mode, SsError, TfError, TransferFunction};
use crate::model::{DynamicsSpec, HysteresisModel, Model};
use crate::stage::{Amplifier, Shapes};

/// The format tag every controller file carries.
pub const CONTROLLER_FORMAT: &str = "piezolab.controller/1";

/// The controller file as written: a field-for-field mirror of the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerFile {
    /// Always [`CONTROLLER_FORMAT`].
    pub format: String,
    /// Free text saying what the configuration is for; not interpreted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The controller and its gains.
    pub controller: ControllerSpec,
}

/// The controller: one of the three loop structures, with its optional parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ControllerSpec {
    /// `u = r(k)/gain`, then the compensator if any: 000's "Without" and FF columns.
    OpenLoop {
        /// The static gain from command to output that is inverted (a number, or the model's DC gain).
        gain: GainSpec,
        /// Hysteresis compensator after the gain.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        compensator: Option<CompensatorSpec>,
    },
    /// 000's MPC (eqs 17-25) [+ integral compensation (eqs 28-29)] [+ compensator (eq 6)].
    Mpc {
        /// `N_p` of 000 eq 21, prediction horizon in samples.
        np: usize,
        /// `N_c` of 000 eq 21, number of future moves.
        nc: usize,
        /// `Q_0` of 000 eq 22, weight on each predicted error (1/output unit²).
        q0: f64,
        /// `R_0` of 000 eq 22, weight on each move Δu (1/input unit²).
        r0: f64,
        /// The bounds of 000 eq 25; absent for the closed form of eq 24.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        constraints: Option<ConstraintsSpec>,
        /// Integral error compensation (000 eqs 28-29).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        integral: Option<IntegralSpec>,
        /// Hysteresis compensator after the MPC (000: the inverse multiplicative FF).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        compensator: Option<CompensatorSpec>,
        /// The safe input range of the model (`input`, which the loop clamps every
        /// command to) also bounds the controller's own limiter: the anti-windup of
        /// the integral and the moves, and the FF's model. Off by default, so the
        /// papers' controllers run as published; `piezolab retune` turns it on.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        input_range_rails: bool,
    },
    /// 001's PI (Table 1) [+ hysteresis compensator] [+ ZV shaper] [+ Smith predictor].
    Pi {
        /// `K_p` of 001 Table 1.
        kp: f64,
        /// `K_i` of 001 Table 1, 1/s.
        ki: f64,
        /// Hysteresis compensator after the shaper (001: the direct inverse, eq 3).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        compensator: Option<CompensatorSpec>,
        /// ZV input shaper inside the loop (001 eqs 4-6, 20).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        shaper: Option<ShaperSpec>,
        /// Smith predictor around the shaper (001 eq 10), with the model's `dynamics` as `P_m`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        smith_predictor: Option<bool>,
        /// The safe input range of the model (`input`, which the loop clamps every
        /// command to) also bounds the controller's own limiter: the anti-windup of
        /// the integral and the moves, and the FF's model. Off by default, so the
        /// papers' controllers run as published; `piezolab retune` turns it on.
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        input_range_rails: bool,
    },
}

impl ControllerSpec {
    /// The same controller with `input_range_rails` on (a feedback loop's limiter
    /// bounded by the model's safe input range too); the open loop as it is.
    pub fn with_input_range_rails(&self) -> Self {
        let mut out = self.clone();
        match &mut out {
            Self::Mpc {
                input_range_rails, ..
            }
            | Self::Pi {
                input_range_rails, ..
            } => *input_range_rails = true,
            Self::OpenLoop { .. } => {}
        }
        out
    }
}

/// The open loop's gain: a number, or `"model_dc_gain"` for the DC gain of the model's dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GainSpec {
    /// This gain (output unit per command unit).
    Value(f64),
    /// `G(1)` of the model's `dynamics` (000: 0.84).
    ModelDcGain,
}

const MODEL_DC_GAIN: &str = "model_dc_gain";

impl Serialize for GainSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Value(v) => s.serialize_f64(*v),
            Self::ModelDcGain => s.serialize_str(MODEL_DC_GAIN),
        }
    }
}

impl<'de> Deserialize<'de> for GainSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct GainVisitor;
        impl Visitor<'_> for GainVisitor {
            type Value = GainSpec;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "a number or \"{MODEL_DC_GAIN}\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<GainSpec, E> {
                Ok(GainSpec::Value(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<GainSpec, E> {
                Ok(GainSpec::Value(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<GainSpec, E> {
                Ok(GainSpec::Value(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<GainSpec, E> {
                if v == MODEL_DC_GAIN {
                    Ok(GainSpec::ModelDcGain)
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(GainVisitor)
    }
}

/// The bounds of 000 eq 25 on the MPC's manipulated variable, and the QP solver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintsSpec {
    /// `u_min` of eq 25 (input unit).
    pub u_min: f64,
    /// `u_max` of eq 25 (input unit).
    pub u_max: f64,
    /// `Δu_min` of eq 25, per sample (≤ 0).
    pub du_min: f64,
    /// `Δu_max` of eq 25, per sample (≥ 0).
    pub du_max: f64,
    /// The QP solver; absent: `active_set`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qp_backend: Option<QpBackendSpec>,
    /// Active-set iteration limit; absent: `3·(4·nc) + 10`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<usize>,
}

/// Which solver handles the QP of 000 eq 25.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpBackendSpec {
    /// The allocation-free dual active-set solver (for the real-time loop).
    ActiveSet,
    /// clarabel's interior-point method (the reference; allocates every sample).
    Clarabel,
}

/// Integral error compensation of 000 eqs 28-29: `u_i(k) = u_i(k−1) + K_i·Ts·e(k)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegralSpec {
    /// `K_i` of 000 eq 28, 1/s.
    pub ki: f64,
}

/// A hysteresis compensator between the controller's command and the actuator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CompensatorSpec {
    /// 000 eq 6 with the model's classical P-I `hysteresis`.
    InverseMultiplicative {},
    /// 001 eq 3: `v = a1 y³ + a2 y + Σ p_i F_{r_i}[y]` on the desired displacement `y`,
    /// identified separately (e.g. by `piezolab identify inverse`).
    DirectInverse {
        /// `a1` (command unit per output unit³).
        cubic: f64,
        /// `a2` (command unit per output unit).
        linear: f64,
        /// `r_i` (output unit): at least one, ≥ 0, strictly increasing.
        thresholds: Vec<f64>,
        /// `p_i` (command unit per output unit), one per threshold.
        weights: Vec<f64>,
    },
}

/// The ZV input shaper of 001 and where its vibration mode comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShaperSpec {
    /// The least-damped complex pole pair of the model's `dynamics` (001: P_m's 1878 Hz mode).
    FromModel {
        /// How the fractional delay `t2/Ts` is realised; absent: `interpolate`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fractional_delay: Option<DelaySpec>,
    },
    /// A mode given by its natural frequency and damping (001 eq 4).
    Explicit {
        /// `ω_n/2π`, Hz.
        freq_hz: f64,
        /// `ζ`, in `[0, 1)`.
        zeta: f64,
        /// How the fractional delay `t2/Ts` is realised; absent: `interpolate`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fractional_delay: Option<DelaySpec>,
    },
}

/// How the shaper's fractional delay is realised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DelaySpec {
    /// Linear interpolation between the two neighbouring samples.
    Interpolate,
    /// The nearest whole sample (001 Remark 2).
    Round,
}

/// Why a controller file was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigError {
    /// The text is not JSON of the controller file's shape (unknown key, unknown kind, wrong type, …).
    #[error("controller file: at `{path}` (line {line}, column {column}): {message}")]
    Syntax {
        /// Path of the offending element, e.g. `controller.kind`.
        path: String,
        /// 1-based line of the text.
        line: usize,
        /// 1-based column of the text.
        column: usize,
        /// What serde found wrong.
        message: String,
    },
    /// `format` is not [`CONTROLLER_FORMAT`].
    #[error("field `format`: \"{0}\" is not allowed (allowed: \"piezolab.controller/1\")")]
    Format(String),
    /// A `kind` or `mode` given as a number (serde would read it as the variant's index).
    #[error("field `{path}`: {value} is not allowed (allowed: a name, as a string)")]
    Tag {
        /// Path of the tag, e.g. `controller.shaper.mode`.
        path: String,
        /// The value found.
        value: String,
    },
    /// A number is out of its range.
    #[error("field `{field}`: {value} is not allowed (allowed: {allowed})")]
    Value {
        /// Path of the field.
        field: &'static str,
        /// The value found.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// The open loop's gain is refused.
    #[error("in `controller`: {0}")]
    OpenLoop(#[from] OpenLoopError),
    /// Horizons or weights of the MPC are refused.
    #[error("in `controller`: {0}")]
    Mpc(#[from] MpcConfigError),
    /// The bounds of eq 25 are refused.
    #[error("in `controller.constraints`: {0}")]
    Constraints(#[from] MpcConstraintsError),
    /// The integral gain is refused.
    #[error("in `controller.integral`: {0}")]
    Integral(#[from] IntegralConfigError),
    /// The PI gains are refused.
    #[error("in `controller`: {0}")]
    Pi(#[from] PiConfigError),
    /// The explicit shaper mode is refused.
    #[error("in `controller.shaper`: {0}")]
    Shaper(#[from] ZvShaperDesignError),
    /// The direct inverse's thresholds or weights are refused.
    #[error("in `controller.compensator`: {0}")]
    Compensator(#[from] HysteresisError),
    /// A Smith predictor was asked for without a shaper.
    #[error(
        "field `controller.smith_predictor`: true is not allowed without `controller.shaper` (allowed: false or absent, or a shaper: the predictor removes the shaper's delay from the loop, 001 eq 10)"
    )]
    SmithWithoutShaper,
}

/// Why [`ControllerConfig::build`] could not build the controller for a model.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BuildError {
    /// The inverse multiplicative FF needs the model's classical P-I hysteresis.
    #[error(
        "field `controller.compensator.kind`: \"inverse_multiplicative\" is not allowed with this model (allowed: a model whose `hysteresis` is of kind `prandtl_ishlinskii`; this one has {found})"
    )]
    NeedsClassicalHysteresis {
        /// What the model has instead.
        found: &'static str,
    },
    /// The model's P-I cannot be inverted by eq 6.
    #[error("in the model's `hysteresis`, for `controller.compensator`: {0}")]
    Feedforward(#[from] InverseMultiplicativeFfError),
    /// The MPC refuses the model's dynamics with these horizons and weights.
    #[error("in `controller`, with the model's `dynamics`: {0}")]
    Mpc(#[from] MpcError),
    /// The model's linear chain (its dynamics with the linear extensions) could not be
    /// realised as one state space.
    #[error("in the model's linear chain (`dynamics` with its linear `extensions`): {0}")]
    Chain(SsError),
    /// The model's dynamics have no DC gain.
    #[error(
        "field `controller.gain`: \"model_dc_gain\" is not allowed with this model (allowed: a model whose `dynamics` has a DC gain): {0}"
    )]
    DcGain(#[from] SsError),
    /// The open loop's gain (the model's DC gain) is refused.
    #[error("in `controller`: {0}")]
    OpenLoop(#[from] OpenLoopError),
    /// The model's dynamics have no complex pole pair for a `from_model` shaper.
    #[error(
        "field `controller.shaper.mode`: \"from_model\" is not allowed with this model (allowed: a model whose `dynamics` has a complex pole pair)"
    )]
    NoMode,
    /// The poles of the model's dynamics could not be computed.
    #[error("in the model's `dynamics`, for `controller.shaper`: {0}")]
    Poles(#[from] EigError),
    /// The poles of the model's transfer function could not be computed.
    #[error("in the model's `dynamics`, for `controller.shaper`: {0}")]
    TransferFunction(#[from] TfError),
    /// The shaper cannot be designed for the model's least-damped mode.
    #[error(
        "in `controller.shaper`, for the least-damped mode of the model's `dynamics` ({freq_hz} Hz, zeta {zeta}): {source}"
    )]
    ModeDesign {
        /// The mode's natural frequency, Hz.
        freq_hz: f64,
        /// Its damping ratio.
        zeta: f64,
        /// Why the design was refused.
        source: ZvShaperDesignError,
    },
    /// The shaper cannot be realised at the model's sample rate.
    #[error("in `controller.shaper`, at the model's `sample_rate_hz`: {0}")]
    Shaper(#[from] ZvShaperError),
    /// The integral refuses the model's sample time.
    #[error("in `controller.integral`, at the model's `sample_rate_hz`: {0}")]
    Integral(#[from] IntegralConfigError),
    /// The PI refuses the model's sample time.
    #[error("in `controller`, at the model's `sample_rate_hz`: {0}")]
    Pi(#[from] PiConfigError),
    /// The MPC loop's parts disagree.
    #[error("in `controller`: {0}")]
    MpcLoop(#[from] MpcLoopError),
    /// The PI loop's parts disagree.
    #[error("in `controller`: {0}")]
    PiLoop(#[from] PiLoopError),
}

/// A validated compensator.
#[derive(Debug, Clone, PartialEq)]
enum Compensator {
    InverseMultiplicative,
    DirectInverse(ModifiedPrandtlIshlinskii),
}

/// A validated shaper: where its mode comes from and how its delay is realised.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shaper {
    FromModel(DelayMode),
    Explicit(ZvShaperDesign, DelayMode),
}

/// The validated parts of a controller file.
#[derive(Debug, Clone, PartialEq)]
enum Parts {
    OpenLoop {
        gain: GainSpec,
        comp: Option<Compensator>,
    },
    Mpc {
        cfg: MpcConfig,
        constraints: Option<MpcConstraints>,
        ki: Option<f64>,
        comp: Option<Compensator>,
        rails: bool,
    },
    Pi {
        kp: f64,
        ki: f64,
        comp: Option<Compensator>,
        shaper: Option<Shaper>,
        smith: bool,
        rails: bool,
    },
}

/// A validated controller file, ready to be built for a model.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    file: ControllerFile,
    parts: Parts,
}

/// The integral and PI gains are checked by their own constructors, which also need a
/// sample time; the model supplies the real one at build time.
const PLACEHOLDER_TS_S: f64 = 1.0;

impl ControllerFile {
    /// Parses the JSON text of a controller file (shape only; [`ControllerConfig::new`] validates values).
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let parsed: Result<Self, _> = serde_path_to_error::deserialize(de);
        let file = parsed.map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            ConfigError::Syntax {
                path,
                line: inner.line(),
                column: inner.column(),
                message: strip_position(&inner.to_string()),
            }
        })?;
        match crate::tags::numeric_tag(text, &["kind", "mode"]) {
            Some((path, value)) => Err(ConfigError::Tag { path, value }),
            None => Ok(file),
        }
    }

    /// The file as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        // Strings, finite numbers and vectors always serialise; a non-finite number
        // (only reachable through the struct, never from JSON) is written as `null`.
        serde_json::to_string_pretty(self).expect("a controller file serialises")
    }
}

/// serde_json appends " at line L column C"; the error carries them as fields.
fn strip_position(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}

fn compensator(spec: &CompensatorSpec) -> Result<Compensator, ConfigError> {
    match spec {
        CompensatorSpec::InverseMultiplicative {} => Ok(Compensator::InverseMultiplicative),
        CompensatorSpec::DirectInverse {
            cubic,
            linear,
            thresholds,
            weights,
        } => {
            for (field, value) in [
                ("controller.compensator.cubic", *cubic),
                ("controller.compensator.linear", *linear),
            ] {
                if !value.is_finite() {
                    return Err(ConfigError::Value {
                        field,
                        value,
                        allowed: "any finite number",
                    });
                }
            }
            Ok(Compensator::DirectInverse(ModifiedPrandtlIshlinskii::new(
                *cubic,
                *linear,
                thresholds.clone(),
                weights.clone(),
            )?))
        }
    }
}

fn delay_mode(spec: Option<DelaySpec>) -> DelayMode {
    match spec {
        None | Some(DelaySpec::Interpolate) => DelayMode::Interpolate,
        Some(DelaySpec::Round) => DelayMode::Round,
    }
}

impl ControllerConfig {
    /// Validates a parsed file: format, every gain, horizon, bound and compensator parameter.
    pub fn new(file: ControllerFile) -> Result<Self, ConfigError> {
        if file.format != CONTROLLER_FORMAT {
            return Err(ConfigError::Format(file.format));
        }
        let parts = match &file.controller {
            ControllerSpec::OpenLoop {
                gain,
                compensator: c,
            } => {
                if let GainSpec::Value(g) = gain {
                    OpenLoop::new(*g, None)?;
                }
                Parts::OpenLoop {
                    gain: *gain,
                    comp: c.as_ref().map(compensator).transpose()?,
                }
            }
            ControllerSpec::Mpc {
                np,
                nc,
                q0,
                r0,
                constraints,
                integral,
                compensator: c,
                input_range_rails,
            } => {
                let cfg = MpcConfig::new(*np, *nc, *q0, *r0)?;
                let constraints = match constraints {
                    None => None,
                    Some(s) => {
                        let mut m = MpcConstraints::new(s.u_min, s.u_max, s.du_min, s.du_max)?
                            .with_backend(match s.qp_backend {
                                None | Some(QpBackendSpec::ActiveSet) => QpBackend::ActiveSet,
                                Some(QpBackendSpec::Clarabel) => QpBackend::Clarabel,
                            });
                        if let Some(n) = s.max_iterations {
                            m = m.with_max_iterations(n)?;
                        }
                        Some(m)
                    }
                };
                let ki = match integral {
                    None => None,
                    Some(i) => Some(IntegralConfig::new(i.ki, PLACEHOLDER_TS_S)?.ki()),
                };
                Parts::Mpc {
                    cfg,
                    constraints,
                    ki,
                    comp: c.as_ref().map(compensator).transpose()?,
                    rails: *input_range_rails,
                }
            }
            ControllerSpec::Pi {
                kp,
                ki,
                compensator: c,
                shaper,
                smith_predictor,
                input_range_rails,
            } => {
                PiConfig::new(*kp, *ki, PLACEHOLDER_TS_S)?;
                let shaper = match shaper {
                    None => None,
                    Some(ShaperSpec::FromModel { fractional_delay }) => {
                        Some(Shaper::FromModel(delay_mode(*fractional_delay)))
                    }
                    Some(ShaperSpec::Explicit {
                        freq_hz,
                        zeta,
                        fractional_delay,
                    }) => Some(Shaper::Explicit(
                        ZvShaperDesign::from_mode(*freq_hz, *zeta)?,
                        delay_mode(*fractional_delay),
                    )),
                };
                let smith = smith_predictor.unwrap_or(false);
                if smith && shaper.is_none() {
                    return Err(ConfigError::SmithWithoutShaper);
                }
                Parts::Pi {
                    kp: *kp,
                    ki: *ki,
                    comp: c.as_ref().map(compensator).transpose()?,
                    shaper,
                    smith,
                    rails: *input_range_rails,
                }
            }
        };
        Ok(Self { file, parts })
    }

    /// Parses and validates the JSON text of a controller file.
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        Self::new(ControllerFile::from_json(text)?)
    }

    /// The same configuration with `input_range_rails` on
    /// ([`ControllerSpec::with_input_range_rails`]).
    pub fn with_input_range_rails(&self) -> Self {
        let mut out = self.clone();
        out.file.controller = self.file.controller.with_input_range_rails();
        if let Parts::Mpc { rails, .. } | Parts::Pi { rails, .. } = &mut out.parts {
            *rails = true;
        }
        out
    }

    /// The file this configuration was built from, as it will be written.
    pub fn file(&self) -> &ControllerFile {
        &self.file
    }

    /// The configuration as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        self.file.to_json()
    }

    /// Builds the controller for `model`: its sample time, hysteresis, and its linear
    /// chain as the internal model (the dynamics with every linear extension the stage
    /// runs: input delay, structural modes, extra modes, creep, log creep, gain error;
    /// [`crate::stage::linear_chain_ss`]). Allocates; not for the loop's tick.
    pub fn build(&self, model: &Model) -> Result<ConfiguredController, BuildError> {
        let chain = crate::stage::linear_chain_ss(model).map_err(BuildError::Chain)?;
        let dynamics = &chain;
        let ts_s = dynamics.ts_s();
        Ok(match &self.parts {
            Parts::OpenLoop { gain, comp } => {
                let gain = match gain {
                    GainSpec::Value(g) => *g,
                    GainSpec::ModelDcGain => dynamics.dc_gain()?,
                };
                let comp = build_compensator(comp.as_ref(), model, None)?;
                ConfiguredController::OpenLoop(OpenLoop::new(gain, comp)?)
            }
            Parts::Mpc {
                cfg,
                constraints,
                ki,
                comp,
                rails,
            } => {
                let creep = mpc_creep_compensator(model)?;
                let predicts = match creep {
                    Some(_) => crate::stage::linear_chain_ss_without_modes_or_creep(model),
                    None => crate::stage::linear_chain_ss_without_modes(model),
                }
                .map_err(BuildError::Chain)?;
                let mpc = Mpc::new(&predicts, *cfg, *constraints)?;
                let integral = match ki {
                    None => None,
                    Some(ki) => Some(IntegralCompensator::new(IntegralConfig::new(*ki, ts_s)?)),
                };
                let amplifier = loop_amplifier(model, ts_s, *rails);
                let comp = build_compensator(comp.as_ref(), model, Some(amplifier))?;
                let mut l = MpcLoop::new(mpc, integral, comp)?.with_amplifier(amplifier);
                if let Some(c) = creep {
                    l = l.with_creep(c);
                }
                ConfiguredController::Mpc(l)
            }
            Parts::Pi {
                kp,
                ki,
                comp,
                shaper,
                smith,
                rails,
            } => {
                let pi = Pi::new(PiConfig::new(*kp, *ki, ts_s)?);
                let shaper = match shaper {
                    None => None,
                    Some(Shaper::Explicit(design, mode)) => {
                        Some(ZvShaper::new(*design, ts_s, *mode)?)
                    }
                    Some(Shaper::FromModel(mode)) => {
                        let m = least_damped_mode(model)?;
                        let design =
                            ZvShaperDesign::from_mode(m.freq_hz, m.zeta).map_err(|source| {
                                BuildError::ModeDesign {
                                    freq_hz: m.freq_hz,
                                    zeta: m.zeta,
                                    source,
                                }
                            })?;
                        Some(ZvShaper::new(design, ts_s, *mode)?)
                    }
                };
                let smith = match smith {
                    false => None,
                    true => Some(SmithPredictor::with_delay(
                        dynamics.clone(),
                        delay_free_chain(model)?,
                    )),
                };
                let amplifier = loop_amplifier(model, ts_s, *rails);
                let comp = build_compensator(comp.as_ref(), model, Some(amplifier))?;
                ConfiguredController::Pi(
                    PiLoop::new(pi, comp, shaper, smith)?.with_amplifier(amplifier),
                )
            }
        })
    }
}

/// The creep compensator of an MPC on `model`: its creep lags inverted against the DC
/// gain of the chain without them; `None` for a model without creep.
fn mpc_creep_compensator(
    model: &Model,
) -> Result<Option<crate::controller::CreepCompensator>, BuildError> {
    let lags = crate::stage::creep_lags(model);
    if lags.is_empty() {
        return Ok(None);
    }
    let rest =
        crate::stage::linear_chain_ss_without_modes_or_creep(model).map_err(BuildError::Chain)?;
    let ts_s = 1.0 / model.sample_rate_hz();
    Ok(crate::controller::CreepCompensator::new(
        &lags,
        ts_s,
        rest.dc_gain()?,
    ))
}

/// What of `model`'s front the inverse multiplicative FF inverts with its P-I: the
/// amplifier's rails and slew limit, the rate's widening and the output's shapes.
pub fn ff_front(model: &Model) -> FfFront {
    ff_front_in(model, false)
}

/// [`ff_front`] for a FF in open loop or, `in_loop`, after a feedback controller. In a
/// loop the rate's widening is left out: the command's rate there carries the loop's
/// answer to the sensor noise, which widens every threshold, and the feedback corrects
/// the rate-dependent part from the measurement. Measured with
/// `scripts/retune_proof.py --sim --only rate`: with the widening, the retuned FF+MPC+I
/// was 129 % worse at 1 Hz and 33 % worse on CS than before the retune.
pub fn ff_front_in(model: &Model, in_loop: bool) -> FfFront {
    let x = model.extensions();
    let ts_s = 1.0 / model.sample_rate_hz();
    FfFront {
        amplifier: Amplifier::of(x, ts_s),
        widen_per_step: x.rate_s.filter(|_| !in_loop).map(|r| r / ts_s),
        shapes: Shapes::of(x),
    }
}

/// The model's linear chain without its input delay (the Smith predictor's `P_0`).
fn delay_free_chain(model: &Model) -> Result<crate::linear::DiscreteSs, BuildError> {
    crate::stage::linear_chain_ss_without_delay(model).map_err(BuildError::Chain)
}

/// The amplifier a feedback loop on `model` limits its command to: the model's
/// `saturation` and slew limit and, with `rails`, its safe input range too.
fn loop_amplifier(model: &Model, ts_s: f64, rails: bool) -> Amplifier {
    let mut a = Amplifier::of(model.extensions(), ts_s);
    if rails {
        let (lo, hi) = model.input_range();
        a.saturation = Some(match a.saturation {
            Some((s_lo, s_hi)) => (s_lo.max(lo), s_hi.min(hi)),
            None => (lo, hi),
        });
    }
    a
}

/// The compensator of `comp` on `model`; after a feedback controller that limits its
/// command to `in_loop` (whose amplifier the FF's model then steps with), or in open
/// loop for `None`.
fn build_compensator(
    comp: Option<&Compensator>,
    model: &Model,
    in_loop: Option<Amplifier>,
) -> Result<Option<HysteresisCompensator>, BuildError> {
    Ok(match comp {
        None => None,
        Some(Compensator::DirectInverse(m)) => Some(DirectInverse::new(m.clone()).into()),
        Some(Compensator::InverseMultiplicative) => match model.hysteresis() {
            Some(HysteresisModel::Classical(h)) => Some(
                InverseMultiplicativeFf::new(h.clone())?
                    .with_front(
                        FfFront {
                            amplifier: in_loop.unwrap_or_else(|| ff_front(model).amplifier),
                            ..ff_front_in(model, in_loop.is_some())
                        },
                        model.input_range(),
                    )?
                    .into(),
            ),
            Some(HysteresisModel::Modified(_)) => {
                return Err(BuildError::NeedsClassicalHysteresis {
                    found: "a `modified_prandtl_ishlinskii`",
                });
            }
            None => return Err(BuildError::NeedsClassicalHysteresis { found: "none" }),
        },
    })
}

/// The complex pole pair of the model's dynamics, its extra modes
/// (`unmodeled_resonance`) and its structural modes with the smallest damping ratio.
///
/// A continuous transfer function in the file gives its poles directly (as 001's
/// `P_m(s)` does in the reproduction); discrete dynamics give `s = ln(z)/Ts` for each
/// pole with `Im z > 0`, exact for a ZOH-discretised model.
pub fn least_damped_mode(model: &Model) -> Result<Mode, BuildError> {
    let modes = match &model.file().dynamics {
        DynamicsSpec::ContinuousTransferFunction { num, den } => {
            TransferFunction::new(num.clone(), den.clone())?.modes()?
        }
        DynamicsSpec::DiscreteStateSpace { .. } => {
            let dynamics = model.dynamics();
            let ts_s = dynamics.ts_s();
            dynamics
                .poles()?
                .into_iter()
                .filter(|z| z.im > 0.0)
                .map(|z| {
                    let s = z.ln() / ts_s;
                    let wn = s.norm();
                    Mode {
                        freq_hz: wn / (2.0 * std::f64::consts::PI),
                        zeta: -s.re / wn,
                    }
                })
                .collect()
        }
    };
    let x = model.extensions();
    let extra = x
        .resonances
        .iter()
        .map(|r| (r.freq_hz, r.zeta))
        .chain(x.structural_modes.iter().map(|m| (m.freq_hz, m.zeta)))
        .map(|(freq_hz, zeta)| Mode { freq_hz, zeta });
    modes
        .into_iter()
        .chain(extra)
        .min_by(|a, b| a.zeta.total_cmp(&b.zeta))
        .ok_or(BuildError::NoMode)
}
