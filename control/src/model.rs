//! The model file `piezolab.model/1`: one stage model that identification writes and
//! the loop, the dashboard and the mismatch finder read.
//!
//! The file is JSON (documented in `docs/model-format.md`, with a JSON Schema in
//! `docs/model.schema.json`). [`ModelFile`] mirrors it field for field; [`Model`] is the
//! validated, ready-to-simulate form. Semantics: `u → hysteresis → w → [input delay] →
//! dynamics → y`, from the zero state (`F_r[u](0) = f_r(u(0), 0)`, `x(0) = 0`), with
//! `y(k) = C x(k) + D w(k)` and `x(k+1) = A x(k) + B w(k)`. A continuous transfer
//! function is discretised by ZOH at `sample_rate_hz` (through a balanced realisation).
//!
//! Extensions ([`ExtensionSpec`]) add the physics the Hammerstein structure lacks, each
//! at a fixed place in the chain: amplifier saturation and slew rate before the
//! hysteresis, shapes of its output, an input delay, structural modes in series, creep
//! and extra modes in parallel with the dynamics, paths from other actuators, a gain
//! error, and the sensor's nonlinearity, offset, drift and noise last; a rest state
//! before sample 0 ([`ExtensionSpec::InitialHysteresisState`]). [`Model::with_extra`]
//! forms a "true stage" (a model plus physics it lacks); [`crate::stage::SimulatedStage`]
//! runs any model sample by sample, and [`Model::simulate`] is that stage in batch.
//! [`extra`] holds the one-line text form of extensions for command lines.
//!
//! Reading is strict: unknown keys, unknown `kind`s, a wrong `format` and every
//! inconsistent value are errors that name the field's path (`hysteresis.weights[3]`).
//! This module parses and formats text only; reading and writing files is the caller's.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::hysteresis::{
    Hysteresis, HysteresisError, ModifiedPrandtlIshlinskii, PlayState, PrandtlIshlinskii,
};
use crate::linear::{C2dError, DiscreteSs, SsError, TfError, TransferFunction, c2d_zoh};
use crate::stage::SimulatedStage;

pub mod extra;

/// The format tag every model file carries.
pub const MODEL_FORMAT: &str = "piezolab.model/1";

/// Largest input delay a model file may state, in samples (one second at 20 kHz).
pub const MAX_INPUT_DELAY_SAMPLES: usize = 20_000;

/// The model file as written: a field-for-field mirror of the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// Sample rate of the dynamics, Hz.
    pub sample_rate_hz: f64,
    /// The command's unit and the stage's safe range.
    pub input: InputSpec,
    /// The measurement's unit.
    pub output: OutputSpec,
    /// The rate-independent hysteresis, or `null` for none (`w = u`).
    pub hysteresis: Option<HysteresisSpec>,
    /// The linear dynamics from `w` to `y`.
    pub dynamics: DynamicsSpec,
    /// Effects beyond the Hammerstein structure (added by the mismatch finder).
    #[serde(default)]
    pub extensions: Vec<ExtensionSpec>,
}

/// The input channel: unit and the safe range `[min, max]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSpec {
    /// Unit of the command, e.g. `V`.
    pub unit: String,
    /// Lowest safe command.
    pub min: f64,
    /// Highest safe command.
    pub max: f64,
}

/// The output channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Unit of the measurement, e.g. `um`.
    pub unit: String,
}

/// The hysteresis part of a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum HysteresisSpec {
    /// Classical P-I, 000 eq 3: `w = Σ q_i F_{r_i}[u]`.
    PrandtlIshlinskii {
        /// `r_i`, increasing, the first ≥ 0.
        thresholds: Vec<f64>,
        /// `q_i`.
        weights: Vec<f64>,
    },
    /// Modified P-I, 001 eq 3: `w = a1 u³ + a2 u + Σ p_i F_{r_i}[u]`.
    ModifiedPrandtlIshlinskii {
        /// `a1`.
        cubic: f64,
        /// `a2`.
        linear: f64,
        /// `r_i`.
        thresholds: Vec<f64>,
        /// `p_i`.
        weights: Vec<f64>,
    },
}

/// The linear part of a model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DynamicsSpec {
    /// `x(k+1) = A x(k) + B w(k)`, `y(k) = C x(k) + D w(k)`.
    DiscreteStateSpace {
        /// `A` as rows (n × n).
        a: Vec<Vec<f64>>,
        /// `B` (n).
        b: Vec<f64>,
        /// `C` (n).
        c: Vec<f64>,
        /// `D`.
        d: f64,
    },
    /// `P(s) = num(s) / den(s)`, coefficients in descending powers of s, ZOH-discretised.
    ContinuousTransferFunction {
        /// Numerator.
        num: Vec<f64>,
        /// Denominator.
        den: Vec<f64>,
    },
}

/// An effect beyond the Hammerstein structure.
///
/// Each acts at a fixed place in the signal chain, whatever the order of the entries
/// (`docs/model-format.md`): `u → input_saturation → slew_rate_limit → hysteresis
/// (widened by rate_dependent_hysteresis) + asymmetric_hysteresis → output_asymmetry →
/// input_delay →
/// structural_mode (in series) → dynamics ∥ unmodeled_resonance ∥ creep ∥ log_creep,
/// + cross_coupling from the other inputs → gain_error → sensor_nonlinearity → output_offset, sensor_drift, sensor_noise → y`. `initial_hysteresis_state` sets where every state starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ExtensionSpec {
    /// A pure delay of whole samples between the hysteresis output and the dynamics.
    InputDelay {
        /// Delay in samples, `0..=MAX_INPUT_DELAY_SAMPLES`.
        samples: usize,
    },
    /// A constant added to the output (sensor bias, and the centre of a loop that the
    /// at-rest play operators do not reach).
    OutputOffset {
        /// The constant, in the output's unit.
        value: f64,
    },
    /// One first-order creep term in parallel with the dynamics: `gain/(tau_s·s + 1)`
    /// from the delayed hysteresis output to the output, ZOH-discretised.
    Creep {
        /// Time constant `τ`, s, `0.005..=1000`.
        tau_s: f64,
        /// Gain `g`, output unit per unit of `w` (finite, either sign).
        gain: f64,
    },
    /// A lightly damped mode in parallel with the dynamics:
    /// `gain·ω²/(s² + 2ζω s + ω²)`, `ω = 2π·freq_hz`, ZOH-discretised.
    UnmodeledResonance {
        /// Natural frequency, Hz, `0 < freq_hz < sample_rate_hz/2`.
        freq_hz: f64,
        /// Damping ratio, `0 < zeta < 1`.
        zeta: f64,
        /// DC gain of the mode, output unit per unit of `w` (finite).
        gain: f64,
    },
    /// The amplifier clips the command to `[min, max]`, inside the input range.
    InputSaturation {
        /// Lower rail, input unit, `input.min <= min < max`.
        min: f64,
        /// Upper rail, input unit, `min < max <= input.max`.
        max: f64,
    },
    /// The amplifier's output moves by at most `v_per_s · T_s` per sample.
    SlewRateLimit {
        /// Largest rate of change, input unit per second, finite and > 0.
        v_per_s: f64,
    },
    /// The sensor's offset drifts linearly: `initial_um + um_per_s · k T_s`.
    SensorDrift {
        /// Drift rate, output unit per second (finite).
        um_per_s: f64,
        /// Offset at sample 0, output unit (finite; absent: 0).
        #[serde(default)]
        initial_um: f64,
    },
    /// White Gaussian sensor noise, one ChaCha8 draw per sample.
    SensorNoise {
        /// Standard deviation, output unit, finite and >= 0.
        rms: f64,
        /// Seed of the ChaCha8 generator: the same seed gives the same noise.
        seed: u64,
    },
    /// A static factor on the output of the linear part (sensor or stroke calibration).
    GainError {
        /// The factor, finite and > 0.
        factor: f64,
    },
    /// Rate-dependent hysteresis: every play threshold widens with the amplifier's
    /// rate, `r_i + rate_s·|v(k) − v(k−1)|/T_s` (0 at the first sample), so the loop
    /// grows wider as the input moves faster.
    RateDependentHysteresis {
        /// Widening per unit of rate, s (input unit per input unit per second), `0..=1`.
        rate_s: f64,
    },
    /// The asymmetry a symmetric P-I lacks: `quadratic·(v − centre_v)² +
    /// cubic·(v − centre_v)³` added to the hysteresis output.
    AsymmetricHysteresis {
        /// Centre of the polynomial, input unit (finite).
        centre_v: f64,
        /// Quadratic coefficient, `w` unit per input unit² (finite).
        quadratic: f64,
        /// Cubic coefficient, `w` unit per input unit³ (finite).
        cubic: f64,
    },
    /// Before sample 0 the input had rested at `rest_v`: every play operator starts at
    /// `rest_v` (what a long rest there leaves), the amplifier's last output is
    /// `rest_v` (clipped to the `input_saturation` rails, if any), and every linear
    /// state starts at its steady state for the hysteresis output at rest, so a
    /// constant `u = rest_v` gives a constant output from sample 0. Absent: rest at 0
    /// with every state zero.
    InitialHysteresisState {
        /// The rest input, input unit, `input.min <= rest_v <= input.max`.
        rest_v: f64,
    },
    /// A shape on the hysteresis output (the envelope of a generalized P-I):
    /// `w' = w + quadratic·(w − centre)² + cubic·(w − centre)³`, after
    /// `asymmetric_hysteresis` and before `input_delay`. Only with a hysteresis.
    OutputAsymmetry {
        /// Centre of the polynomial, `w` unit (finite).
        centre: f64,
        /// Quadratic coefficient, per `w` unit (finite).
        quadratic: f64,
        /// Cubic coefficient, per `w` unit² (finite).
        cubic: f64,
    },
    /// Creep close to logarithmic in time: a bank of first-order lags `g_i/(τ_i s + 1)`
    /// (ZOH as `creep`) in parallel with the dynamics, with `τ_i` log-spaced from
    /// `tau_min_s` to `tau_max_s`: `τ_i = tau_min_s·(tau_max_s/tau_min_s)^(i/(n−1))`,
    /// `n = gains.len()` (one lag at `tau_min_s` for `n = 1`). Equal gains `g`, `m` per
    /// decade, give a step response of about `g·m·log10(t)` + const over the decades
    /// the lags cover.
    LogCreep {
        /// Shortest time constant, s, `0.005 <= tau_min_s <= tau_max_s`.
        tau_min_s: f64,
        /// Longest time constant, s, `tau_min_s <= tau_max_s <= 1000` (equal to
        /// `tau_min_s` for one gain).
        tau_max_s: f64,
        /// `g_i`, output unit per unit of `w`, each finite and `>= 0`; 1..=24 of them.
        gains: Vec<f64>,
    },
    /// A static polynomial on the sensor: `y = y' + quadratic·(y' − centre)² +
    /// cubic·(y' − centre)³` with `y'` the linear part's output after `gain_error`,
    /// before the offset, drift and noise.
    SensorNonlinearity {
        /// Centre, output unit (finite).
        centre: f64,
        /// Quadratic coefficient, per output unit (finite).
        quadratic: f64,
        /// Cubic coefficient, per output unit² (finite).
        cubic: f64,
    },
    /// A linear path from another actuator's command to the output: the continuous
    /// transfer function `num(s)/den(s)` (descending powers of s, proper, checked as
    /// the dynamics' `continuous_transfer_function`), ZOH-discretised at
    /// `sample_rate_hz`, driven by the other input `channel` and added to the linear
    /// part's output before `gain_error`. [`Model::simulate_with_inputs`] feeds it;
    /// [`Model::simulate`] and the realtime loop (one actuator) run it at 0.
    CrossCoupling {
        /// Which other input drives it: 1 for the recording's first input column other
        /// than `u`, 2 for the second, …; an integer >= 1.
        channel: usize,
        /// Numerator, descending powers of s (output unit per other input's unit).
        num: Vec<f64>,
        /// Denominator, descending powers of s.
        den: Vec<f64>,
    },
    /// A `cross_coupling` path given as a discrete state space at `sample_rate_hz`
    /// (`x(k+1) = A x(k) + B u_c(k)`, `y_x(k) = C x(k) + D u_c(k)`, `x(0) = 0`, stable),
    /// as `identify dynamics --other-input` writes it: the path fitted to a measured
    /// response is discrete already, and a discrete model has no exact continuous
    /// transfer function to give instead.
    CrossCouplingStateSpace {
        /// Which other input drives it, as for `cross_coupling`.
        channel: usize,
        /// `A` as rows (n × n), every eigenvalue inside the unit circle.
        a: Vec<Vec<f64>>,
        /// `B` (n).
        b: Vec<f64>,
        /// `C` (n).
        c: Vec<f64>,
        /// `D`.
        d: f64,
    },
    /// A structural mode with its own zero pair, in series ahead of the linear part
    /// (acting on `w_d`, so on the dynamics and every parallel branch), unit DC gain:
    /// `M(s) = (ωp²/ωz²)(s² + 2ζz ωz s + ωz²)/(s² + 2ζp ωp s + ωp²)`,
    /// `ωp = 2π·freq_hz`, `ωz = 2π·zero_freq_hz`, ZOH-discretised. Several cascade.
    StructuralMode {
        /// Pole frequency, Hz, `0 < freq_hz < sample_rate_hz/2`.
        freq_hz: f64,
        /// Pole damping `ζp`, `0 < zeta < 1`.
        zeta: f64,
        /// Zero frequency, Hz, `0 < zero_freq_hz < sample_rate_hz/2`.
        zero_freq_hz: f64,
        /// Zero damping `ζz`, `−1 < zero_zeta < 1` (negative: a non-minimum-phase
        /// zero pair, as a non-collocated sensor gives).
        zero_zeta: f64,
    },
}

/// Why a model file was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// The text is not JSON of the model file's shape (unknown key, unknown kind, wrong type, …).
    #[error("model file: at `{path}` (line {line}, column {column}): {message}")]
    Syntax {
        /// Path of the offending element, e.g. `hysteresis.kind`.
        path: String,
        /// 1-based line of the text.
        line: usize,
        /// 1-based column of the text.
        column: usize,
        /// What serde found wrong, e.g. ``unknown variant `thermal`, expected one of `input_delay`, … ``.
        message: String,
    },
    /// A `kind` given as a number (serde would read it as the variant's index).
    #[error("field `{path}`: {value} is not allowed (allowed: a name, as a string)")]
    Tag {
        /// Path of the tag, e.g. `hysteresis.kind`.
        path: String,
        /// The value found.
        value: String,
    },
    /// `format` is not [`MODEL_FORMAT`].
    #[error("field `format`: \"{0}\" is not allowed (allowed: \"piezolab.model/1\")")]
    Format(String),
    /// A number is out of its range.
    #[error("field `{field}`: {value} is not allowed (allowed: {allowed})")]
    Value {
        /// Path of the field.
        field: String,
        /// The value found.
        value: String,
        /// The allowed range.
        allowed: &'static str,
    },
    /// The hysteresis parameters are inconsistent.
    #[error("in `hysteresis`: {0}")]
    Hysteresis(#[from] HysteresisError),
    /// The state-space matrices are inconsistent.
    #[error("in `dynamics`: {0}")]
    StateSpace(#[from] SsError),
    /// The transfer function is invalid.
    #[error("in `dynamics`: {0}")]
    TransferFunction(#[from] TfError),
    /// The transfer function could not be discretised at `sample_rate_hz`.
    #[error("in `dynamics` at `sample_rate_hz`: {0}")]
    Discretise(#[from] C2dError),
    /// A `cross_coupling` transfer function is invalid (`at` names the entry).
    #[error("in `{at}`: {source}")]
    CrossCoupling {
        /// Path of the entry, e.g. `extensions[3]`.
        at: String,
        /// What is wrong with `num` or `den`.
        source: TfError,
    },
    /// A `cross_coupling` transfer function could not be discretised.
    #[error("in `{at}` at `sample_rate_hz`: {source}")]
    CrossCouplingDiscretise {
        /// Path of the entry.
        at: String,
        /// Why the discretisation failed.
        source: C2dError,
    },
    /// A `cross_coupling_state_space` path is invalid.
    #[error("in `{at}`: {source}")]
    CrossCouplingStateSpace {
        /// Path of the entry.
        at: String,
        /// What is wrong with `a`, `b`, `c` or `d`.
        source: SsError,
    },
    /// A simulation input sample is NaN or infinite.
    #[error("field `u`: sample {index} is not finite (allowed: any finite number)")]
    InputNotFinite {
        /// Index of the first bad sample.
        index: usize,
    },
}

/// The validated hysteresis of a [`Model`].
#[derive(Debug, Clone, PartialEq)]
pub enum HysteresisModel {
    /// Classical P-I (000 eq 3).
    Classical(PrandtlIshlinskii),
    /// Modified P-I (001 eq 3).
    Modified(ModifiedPrandtlIshlinskii),
}

impl HysteresisModel {
    /// A zero state for this model's operators.
    pub fn new_state(&self) -> PlayState {
        match self {
            Self::Classical(h) => h.new_state(),
            Self::Modified(h) => h.new_state(),
        }
    }

    /// The state after a long rest at `rest` (input unit): every operator output `rest`.
    pub fn state_at_rest(&self, rest: f64) -> PlayState {
        match self {
            Self::Classical(h) => h.state_at_rest(rest),
            Self::Modified(h) => h.state_at_rest(rest),
        }
    }

    /// One sample: advances the operators in `s` and returns `w(k)`.
    #[inline]
    pub fn step(&self, s: &mut PlayState, u: f64) -> f64 {
        match self {
            Self::Classical(h) => Hysteresis::step(h, s, u),
            Self::Modified(h) => Hysteresis::step(h, s, u),
        }
    }
}

/// A validated stage model, read from or written to a `piezolab.model/1` file.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    file: ModelFile,
    hysteresis: Option<HysteresisModel>,
    dynamics: DiscreteSs,
    extensions: Extensions,
}

/// Largest number of `creep` terms a model may carry in all.
pub const MAX_CREEP_TERMS: usize = 8;

/// Largest number of `unmodeled_resonance` modes a model may carry in all.
pub const MAX_RESONANCES: usize = 4;

/// One validated creep term: `gain/(tau_s·s + 1)` acting on `w`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CreepTerm {
    /// Time constant, s.
    pub tau_s: f64,
    /// Gain, output unit per unit of `w`.
    pub gain: f64,
}

/// One validated extra mode: `gain·ω²/(s² + 2ζω s + ω²)` acting on `w`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resonance {
    /// Natural frequency, Hz.
    pub freq_hz: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// DC gain, output unit per unit of `w`.
    pub gain: f64,
}

/// Largest number of lags in a `log_creep` bank.
pub const MAX_LOG_CREEP_LAGS: usize = 24;

/// A validated `log_creep` bank.
#[derive(Debug, Clone, PartialEq)]
pub struct LogCreep {
    /// Shortest time constant, s.
    pub tau_min_s: f64,
    /// Longest time constant, s.
    pub tau_max_s: f64,
    /// Gains, output unit per unit of `w`.
    pub gains: Vec<f64>,
}

impl LogCreep {
    /// The `i`-th of `n` log-spaced time constants from `tau_min_s` to `tau_max_s`.
    pub fn tau_s(&self, i: usize) -> f64 {
        let n = self.gains.len();
        if n <= 1 {
            return self.tau_min_s;
        }
        let ratio = self.tau_max_s / self.tau_min_s;
        self.tau_min_s * ratio.powf(i as f64 / (n - 1) as f64)
    }

    /// The bank as first-order lags, shortest first.
    pub fn terms(&self) -> Vec<CreepTerm> {
        self.gains
            .iter()
            .enumerate()
            .map(|(i, &gain)| CreepTerm {
                tau_s: self.tau_s(i),
                gain,
            })
            .collect()
    }
}

/// Largest number of `cross_coupling` paths a model may carry in all.
pub const MAX_CROSS_COUPLINGS: usize = 8;

/// A validated `cross_coupling` or `cross_coupling_state_space` path.
#[derive(Debug, Clone, PartialEq)]
pub struct CrossCoupling {
    /// The other input that drives it, 1-based.
    pub channel: usize,
    /// The path at the model's sample rate (a transfer function ZOH-discretised).
    pub discrete: DiscreteSs,
}

/// Largest number of `structural_mode` entries a model may carry in all.
pub const MAX_STRUCTURAL_MODES: usize = 4;

/// One validated structural mode: `M(s) = (ωp²/ωz²)(s² + 2ζz ωz s + ωz²)/(s² + 2ζp ωp s
/// + ωp²)` in series ahead of the linear part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StructuralMode {
    /// Pole frequency `ωp/2π`, Hz.
    pub freq_hz: f64,
    /// Pole damping `ζp`.
    pub zeta: f64,
    /// Zero frequency `ωz/2π`, Hz.
    pub zero_freq_hz: f64,
    /// Zero damping `ζz`.
    pub zero_zeta: f64,
}

impl StructuralMode {
    /// `(c1, c2)` of `M(s) = 1 + (c2 s² + c1 s)/(s² + 2ζp ωp s + ωp²)`
    /// (see [`structural_mode_coefficients`]).
    pub fn coefficients(&self) -> (f64, f64) {
        structural_mode_coefficients(self.freq_hz, self.zeta, self.zero_freq_hz, self.zero_zeta)
    }
}

/// The coefficients `(c1, c2)` of a structural mode written as
/// `M(s) = 1 + c2·s²/D(s) + c1·s/D(s)`, `D(s) = s² + 2ζp ωp s + ωp²`:
/// `c2 = ωp²/ωz² − 1` (dimensionless) and `c1 = 2ζz ωp²/ωz − 2ζp ωp` (rad/s), with
/// `ωp = 2π·freq_hz`, `ωz = 2π·zero_freq_hz`. Linear in `(c1, c2)`, so a fit of a
/// residual to the regressors `s²/D·w` and `s/D·w` is linear least squares; the
/// inverse is [`structural_mode_zero`].
pub fn structural_mode_coefficients(
    freq_hz: f64,
    zeta: f64,
    zero_freq_hz: f64,
    zero_zeta: f64,
) -> (f64, f64) {
    let wp = 2.0 * std::f64::consts::PI * freq_hz;
    let wz = 2.0 * std::f64::consts::PI * zero_freq_hz;
    let c2 = (wp / wz) * (wp / wz) - 1.0;
    let c1 = 2.0 * zero_zeta * wp * (wp / wz) - 2.0 * zeta * wp;
    (c1, c2)
}

/// The zero pair `(zero_freq_hz, zero_zeta)` of the structural mode of pole
/// `freq_hz`, `zeta` whose coefficients are `(c1, c2)` ([`structural_mode_coefficients`]):
/// `ωz = ωp/√(1 + c2)`, `ζz = (c1 + 2ζp ωp) ωz/(2ωp²)`.
///
/// `None` if an argument is not finite, `freq_hz <= 0`, `1 + c2 <= 0` (no zero pair
/// at a real frequency: `c2 s²` cancels the whole `s²` of the numerator or more) or
/// `|ζz| >= 1` (real zeros, which the extension does not describe). The bound
/// `zero_freq_hz < sample_rate_hz/2` is the model's to check.
pub fn structural_mode_zero(freq_hz: f64, zeta: f64, c1: f64, c2: f64) -> Option<(f64, f64)> {
    if !(freq_hz.is_finite() && freq_hz > 0.0 && zeta.is_finite() && c1.is_finite()) {
        return None;
    }
    if !(c2.is_finite() && 1.0 + c2 > 0.0) {
        return None;
    }
    let wp = 2.0 * std::f64::consts::PI * freq_hz;
    let wz = wp / (1.0 + c2).sqrt();
    let zz = (c1 + 2.0 * zeta * wp) * wz / (2.0 * wp * wp);
    (wz.is_finite() && zz.is_finite() && zz.abs() < 1.0)
        .then_some((wz / (2.0 * std::f64::consts::PI), zz))
}

/// A validated linear sensor drift: `initial_um + um_per_s · t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drift {
    /// Rate, output unit per second.
    pub um_per_s: f64,
    /// Offset at sample 0, output unit.
    pub initial_um: f64,
}

/// Validated white Gaussian sensor noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// Standard deviation, output unit.
    pub rms: f64,
    /// ChaCha8 seed.
    pub seed: u64,
}

/// A validated asymmetry polynomial: `quadratic·(v − centre_v)² + cubic·(v − centre_v)³`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Asymmetry {
    /// Centre, input unit.
    pub centre_v: f64,
    /// Quadratic coefficient.
    pub quadratic: f64,
    /// Cubic coefficient.
    pub cubic: f64,
}

/// A validated static polynomial `x + quadratic·(x − centre)² + cubic·(x − centre)³`
/// (`output_asymmetry` on `w`, `sensor_nonlinearity` on the sensor's reading).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// Centre, in the unit of `x`.
    pub centre: f64,
    /// Quadratic coefficient, per unit of `x`.
    pub quadratic: f64,
    /// Cubic coefficient, per unit of `x` squared.
    pub cubic: f64,
}

impl Shape {
    /// `x + quadratic·(x − centre)² + cubic·(x − centre)³`.
    #[inline]
    pub fn apply(&self, x: f64) -> f64 {
        let d = x - self.centre;
        x + d * d * (self.quadratic + self.cubic * d)
    }
}

/// A model's extensions, validated and grouped by where they act (in signal order).
#[derive(Debug, Clone, PartialEq)]
pub struct Extensions {
    /// Amplifier rails `(min, max)`, input unit.
    pub saturation: Option<(f64, f64)>,
    /// Amplifier slew-rate bound, input unit per second.
    pub slew_v_per_s: Option<f64>,
    /// Widening of the play thresholds per unit of input rate, s.
    pub rate_s: Option<f64>,
    /// Polynomial added to the hysteresis output.
    pub asymmetry: Option<Asymmetry>,
    /// Shape of the hysteresis output (`output_asymmetry`), after `asymmetry`.
    pub output_asymmetry: Option<Shape>,
    /// Delay between hysteresis and dynamics, samples (the sum of the entries).
    pub input_delay: usize,
    /// Structural modes in series ahead of the linear part, in the order of the entries.
    pub structural_modes: Vec<StructuralMode>,
    /// Extra modes in parallel with the dynamics.
    pub resonances: Vec<Resonance>,
    /// Creep terms in parallel with the dynamics.
    pub creep: Vec<CreepTerm>,
    /// A bank of log-spaced creep lags in parallel with the dynamics.
    pub log_creep: Option<LogCreep>,
    /// Paths from the other inputs, added to the linear part's output.
    pub cross_couplings: Vec<CrossCoupling>,
    /// Output gain factor (the product of the entries; 1 without).
    pub gain: f64,
    /// The sensor's static polynomial (`sensor_nonlinearity`), after `gain`.
    pub sensor_nonlinearity: Option<Shape>,
    /// Constant added to the output (the sum of the `output_offset` entries).
    pub output_offset: f64,
    /// Linear drift of the sensor's offset (the entries summed).
    pub drift: Option<Drift>,
    /// Sensor noise.
    pub noise: Option<Noise>,
    /// The input at rest before sample 0 (`initial_hysteresis_state`), input unit.
    pub rest_v: Option<f64>,
}

impl Extensions {
    /// True if no extension is present (the plain Hammerstein model).
    pub fn is_empty(&self) -> bool {
        self.saturation.is_none()
            && self.slew_v_per_s.is_none()
            && self.rate_s.is_none()
            && self.asymmetry.is_none()
            && self.output_asymmetry.is_none()
            && self.input_delay == 0
            && self.structural_modes.is_empty()
            && self.resonances.is_empty()
            && self.creep.is_empty()
            && self.log_creep.is_none()
            && self.cross_couplings.is_empty()
            && self.gain == 1.0
            && self.sensor_nonlinearity.is_none()
            && self.output_offset == 0.0
            && self.drift.is_none()
            && self.noise.is_none()
            && self.rest_v.is_none()
    }

    /// Validates `specs` (each with the path used in errors, e.g. `extensions[2]`) for a
    /// model sampled at `sample_rate_hz` with the input range `input` and the discrete
    /// `dynamics`.
    fn collect<'a>(
        specs: impl IntoIterator<Item = (String, &'a ExtensionSpec)>,
        sample_rate_hz: f64,
        input: (f64, f64),
        has_hysteresis: bool,
        dynamics: &DiscreteSs,
    ) -> Result<Self, ModelError> {
        let mut x = Self {
            saturation: None,
            slew_v_per_s: None,
            rate_s: None,
            asymmetry: None,
            output_asymmetry: None,
            input_delay: 0,
            structural_modes: Vec::new(),
            resonances: Vec::new(),
            creep: Vec::new(),
            log_creep: None,
            cross_couplings: Vec::new(),
            gain: 1.0,
            sensor_nonlinearity: None,
            output_offset: 0.0,
            drift: None,
            noise: None,
            rest_v: None,
        };
        for (at, e) in specs {
            match e {
                ExtensionSpec::InputDelay { samples } => {
                    if *samples > MAX_INPUT_DELAY_SAMPLES {
                        return Err(ModelError::Value {
                            field: format!("{at}.samples"),
                            value: samples.to_string(),
                            allowed: "0..=20000",
                        });
                    }
                    x.input_delay += samples;
                    if x.input_delay > MAX_INPUT_DELAY_SAMPLES {
                        return Err(ModelError::Value {
                            field: format!("{at}.samples"),
                            value: format!("{} samples of input delay in all", x.input_delay),
                            allowed: "at most 20000 in all",
                        });
                    }
                }
                ExtensionSpec::OutputOffset { value } => {
                    finite(&at, "value", *value)?;
                    x.output_offset += value;
                }
                ExtensionSpec::Creep { tau_s, gain } => {
                    if !(0.005..=1000.0).contains(tau_s) {
                        return Err(value_error(format!("{at}.tau_s"), *tau_s, "0.005..=1000"));
                    }
                    finite(&at, "gain", *gain)?;
                    if x.creep.len() == MAX_CREEP_TERMS {
                        return Err(ModelError::Value {
                            field: at,
                            value: "a 9th creep term".into(),
                            allowed: "at most 8 creep terms in all",
                        });
                    }
                    x.creep.push(CreepTerm {
                        tau_s: *tau_s,
                        gain: *gain,
                    });
                }
                ExtensionSpec::UnmodeledResonance {
                    freq_hz,
                    zeta,
                    gain,
                } => {
                    if !(freq_hz.is_finite() && *freq_hz > 0.0 && *freq_hz < sample_rate_hz / 2.0) {
                        return Err(value_error(
                            format!("{at}.freq_hz"),
                            *freq_hz,
                            "0 < freq_hz < sample_rate_hz / 2",
                        ));
                    }
                    if !(*zeta > 0.0 && *zeta < 1.0) {
                        return Err(value_error(format!("{at}.zeta"), *zeta, "0 < zeta < 1"));
                    }
                    finite(&at, "gain", *gain)?;
                    let r = Resonance {
                        freq_hz: *freq_hz,
                        zeta: *zeta,
                        gain: *gain,
                    };
                    if crate::stage::mode_zoh(&r, 1.0 / sample_rate_hz).is_none() {
                        return Err(value_error(
                            format!("{at}.gain"),
                            *gain,
                            "finite, with gain·2π·freq_hz finite and a finite ZOH discretisation",
                        ));
                    }
                    if x.resonances.len() == MAX_RESONANCES {
                        return Err(ModelError::Value {
                            field: at,
                            value: "a 5th mode".into(),
                            allowed: "at most 4 unmodeled_resonance modes in all",
                        });
                    }
                    x.resonances.push(r);
                }
                ExtensionSpec::InputSaturation { min, max } => {
                    if !(min.is_finite() && *min >= input.0 && *min < input.1) {
                        return Err(value_error(
                            format!("{at}.min"),
                            *min,
                            "input.min <= min < input.max",
                        ));
                    }
                    if !(max.is_finite() && *max > *min && *max <= input.1) {
                        return Err(value_error(
                            format!("{at}.max"),
                            *max,
                            "min < max <= input.max",
                        ));
                    }
                    if x.saturation.is_some() {
                        return Err(once(&at, "input_saturation"));
                    }
                    x.saturation = Some((*min, *max));
                }
                ExtensionSpec::SlewRateLimit { v_per_s } => {
                    if !(v_per_s.is_finite() && *v_per_s > 0.0) {
                        return Err(value_error(
                            format!("{at}.v_per_s"),
                            *v_per_s,
                            "finite and > 0",
                        ));
                    }
                    if x.slew_v_per_s.is_some() {
                        return Err(once(&at, "slew_rate_limit"));
                    }
                    x.slew_v_per_s = Some(*v_per_s);
                }
                ExtensionSpec::SensorDrift {
                    um_per_s,
                    initial_um,
                } => {
                    finite(&at, "um_per_s", *um_per_s)?;
                    finite(&at, "initial_um", *initial_um)?;
                    let d = x.drift.get_or_insert(Drift {
                        um_per_s: 0.0,
                        initial_um: 0.0,
                    });
                    d.um_per_s += um_per_s;
                    d.initial_um += initial_um;
                }
                ExtensionSpec::SensorNoise { rms, seed } => {
                    if !(rms.is_finite() && *rms >= 0.0) {
                        return Err(value_error(format!("{at}.rms"), *rms, "finite and >= 0"));
                    }
                    if x.noise.is_some() {
                        return Err(once(&at, "sensor_noise"));
                    }
                    x.noise = Some(Noise {
                        rms: *rms,
                        seed: *seed,
                    });
                }
                ExtensionSpec::GainError { factor } => {
                    if !(factor.is_finite() && *factor > 0.0) {
                        return Err(value_error(
                            format!("{at}.factor"),
                            *factor,
                            "finite and > 0",
                        ));
                    }
                    x.gain *= factor;
                }
                ExtensionSpec::RateDependentHysteresis { rate_s } => {
                    if !(0.0..=1.0).contains(rate_s) {
                        return Err(value_error(format!("{at}.rate_s"), *rate_s, "0..=1"));
                    }
                    if !has_hysteresis {
                        return Err(ModelError::Value {
                            field: at,
                            value: "rate_dependent_hysteresis without a hysteresis model".into(),
                            allowed: "only in a model whose `hysteresis` is not null",
                        });
                    }
                    if x.rate_s.is_some() {
                        return Err(once(&at, "rate_dependent_hysteresis"));
                    }
                    x.rate_s = Some(*rate_s);
                }
                ExtensionSpec::AsymmetricHysteresis {
                    centre_v,
                    quadratic,
                    cubic,
                } => {
                    finite(&at, "centre_v", *centre_v)?;
                    finite(&at, "quadratic", *quadratic)?;
                    finite(&at, "cubic", *cubic)?;
                    if x.asymmetry.is_some() {
                        return Err(once(&at, "asymmetric_hysteresis"));
                    }
                    x.asymmetry = Some(Asymmetry {
                        centre_v: *centre_v,
                        quadratic: *quadratic,
                        cubic: *cubic,
                    });
                }
                ExtensionSpec::InitialHysteresisState { .. }
                | ExtensionSpec::LogCreep { .. }
                | ExtensionSpec::CrossCoupling { .. }
                | ExtensionSpec::CrossCouplingStateSpace { .. } => {
                    x.collect_rest_creep_coupling(at, e, sample_rate_hz, input, dynamics)?
                }
                ExtensionSpec::SensorNonlinearity { .. }
                | ExtensionSpec::OutputAsymmetry { .. }
                | ExtensionSpec::StructuralMode { .. } => {
                    x.collect_shapes_modes(at, e, sample_rate_hz, has_hysteresis)?
                }
            }
        }
        Ok(x)
    }

    /// The start at rest, the log creep bank and the cross-coupling paths of
    /// [`Extensions::collect`], validated into `self`.
    fn collect_rest_creep_coupling(
        &mut self,
        at: String,
        e: &ExtensionSpec,
        sample_rate_hz: f64,
        input: (f64, f64),
        dynamics: &DiscreteSs,
    ) -> Result<(), ModelError> {
        let x = self;
        match e {
            ExtensionSpec::InitialHysteresisState { rest_v } => {
                if !(rest_v.is_finite() && *rest_v >= input.0 && *rest_v <= input.1) {
                    return Err(value_error(
                        format!("{at}.rest_v"),
                        *rest_v,
                        "input.min <= rest_v <= input.max",
                    ));
                }
                if dynamics.dc_gain().is_err() {
                    return Err(value_error(
                        format!("{at}.rest_v"),
                        *rest_v,
                        "only with dynamics that have a steady state (I − A invertible, no pole at z = 1)",
                    ));
                }
                if x.rest_v.is_some() {
                    return Err(once(&at, "initial_hysteresis_state"));
                }
                x.rest_v = Some(*rest_v);
            }
            ExtensionSpec::LogCreep {
                tau_min_s,
                tau_max_s,
                gains,
            } => {
                if !(0.005..=1000.0).contains(tau_min_s) {
                    return Err(value_error(
                        format!("{at}.tau_min_s"),
                        *tau_min_s,
                        "0.005 <= tau_min_s <= tau_max_s <= 1000",
                    ));
                }
                if !(*tau_min_s..=1000.0).contains(tau_max_s) {
                    return Err(value_error(
                        format!("{at}.tau_max_s"),
                        *tau_max_s,
                        "0.005 <= tau_min_s <= tau_max_s <= 1000",
                    ));
                }
                if gains.is_empty() || gains.len() > MAX_LOG_CREEP_LAGS {
                    return Err(ModelError::Value {
                        field: format!("{at}.gains"),
                        value: format!("{} gains", gains.len()),
                        allowed: "1..=24 gains",
                    });
                }
                if gains.len() == 1 && tau_max_s != tau_min_s {
                    return Err(value_error(
                        format!("{at}.tau_max_s"),
                        *tau_max_s,
                        "equal to tau_min_s when `gains` has one entry",
                    ));
                }
                for (i, g) in gains.iter().enumerate() {
                    if !g.is_finite() {
                        return Err(value_error(format!("{at}.gains[{i}]"), *g, "finite"));
                    }
                    if *g < 0.0 {
                        return Err(value_error(format!("{at}.gains[{i}]"), *g, ">= 0"));
                    }
                }
                if x.log_creep.is_some() {
                    return Err(once(&at, "log_creep"));
                }
                x.log_creep = Some(LogCreep {
                    tau_min_s: *tau_min_s,
                    tau_max_s: *tau_max_s,
                    gains: gains.clone(),
                });
            }
            ExtensionSpec::CrossCoupling { channel, num, den } => {
                let tf = TransferFunction::new(num.clone(), den.clone())
                    .and_then(|tf| tf.to_state_space())
                    .map_err(|source| ModelError::CrossCoupling {
                        at: at.clone(),
                        source,
                    })?;
                let discrete = c2d_zoh(&tf.balanced(), 1.0 / sample_rate_hz).map_err(|source| {
                    ModelError::CrossCouplingDiscretise {
                        at: at.clone(),
                        source,
                    }
                })?;
                x.push_coupling(at, *channel, discrete)?;
            }
            ExtensionSpec::CrossCouplingStateSpace {
                channel,
                a,
                b,
                c,
                d,
            } => {
                let discrete =
                    DiscreteSs::new(a.clone(), b.clone(), c.clone(), *d, 1.0 / sample_rate_hz)
                        .map_err(|source| ModelError::CrossCouplingStateSpace {
                            at: at.clone(),
                            source,
                        })?;
                if !discrete.is_stable().unwrap_or(false) {
                    return Err(ModelError::Value {
                        field: format!("{at}.a"),
                        value: "a matrix with an eigenvalue on or outside the unit circle".into(),
                        allowed: "every eigenvalue strictly inside the unit circle (a stable path)",
                    });
                }
                x.push_coupling(at, *channel, discrete)?;
            }
            _ => {}
        }
        Ok(())
    }

    /// Adds a validated coupling path from `channel` (at most [`MAX_CROSS_COUPLINGS`]).
    fn push_coupling(
        &mut self,
        at: String,
        channel: usize,
        discrete: DiscreteSs,
    ) -> Result<(), ModelError> {
        if channel == 0 {
            return Err(ModelError::Value {
                field: format!("{at}.channel"),
                value: "0".into(),
                allowed: "an integer >= 1 (1 = the first other input)",
            });
        }
        if self.cross_couplings.len() == MAX_CROSS_COUPLINGS {
            return Err(ModelError::Value {
                field: at,
                value: "a 9th cross_coupling path".into(),
                allowed: "at most 8 cross_coupling paths in all",
            });
        }
        self.cross_couplings
            .push(CrossCoupling { channel, discrete });
        Ok(())
    }

    /// The shapes (sensor nonlinearity, output asymmetry) and the structural modes of
    /// [`Extensions::collect`], validated into `self`.
    fn collect_shapes_modes(
        &mut self,
        at: String,
        e: &ExtensionSpec,
        sample_rate_hz: f64,
        has_hysteresis: bool,
    ) -> Result<(), ModelError> {
        let x = self;
        match e {
            ExtensionSpec::SensorNonlinearity {
                centre,
                quadratic,
                cubic,
            } => {
                finite(&at, "centre", *centre)?;
                finite(&at, "quadratic", *quadratic)?;
                finite(&at, "cubic", *cubic)?;
                if x.sensor_nonlinearity.is_some() {
                    return Err(once(&at, "sensor_nonlinearity"));
                }
                x.sensor_nonlinearity = Some(Shape {
                    centre: *centre,
                    quadratic: *quadratic,
                    cubic: *cubic,
                });
            }
            ExtensionSpec::OutputAsymmetry {
                centre,
                quadratic,
                cubic,
            } => {
                finite(&at, "centre", *centre)?;
                finite(&at, "quadratic", *quadratic)?;
                finite(&at, "cubic", *cubic)?;
                if !has_hysteresis {
                    return Err(ModelError::Value {
                        field: at,
                        value: "output_asymmetry without a hysteresis model".into(),
                        allowed: "only in a model whose `hysteresis` is not null",
                    });
                }
                if x.output_asymmetry.is_some() {
                    return Err(once(&at, "output_asymmetry"));
                }
                x.output_asymmetry = Some(Shape {
                    centre: *centre,
                    quadratic: *quadratic,
                    cubic: *cubic,
                });
            }
            ExtensionSpec::StructuralMode {
                freq_hz,
                zeta,
                zero_freq_hz,
                zero_zeta,
            } => {
                let nyquist = sample_rate_hz / 2.0;
                if !(freq_hz.is_finite() && *freq_hz > 0.0 && *freq_hz < nyquist) {
                    return Err(value_error(
                        format!("{at}.freq_hz"),
                        *freq_hz,
                        "0 < freq_hz < sample_rate_hz / 2",
                    ));
                }
                if !(*zeta > 0.0 && *zeta < 1.0) {
                    return Err(value_error(format!("{at}.zeta"), *zeta, "0 < zeta < 1"));
                }
                if !(zero_freq_hz.is_finite() && *zero_freq_hz > 0.0 && *zero_freq_hz < nyquist) {
                    return Err(value_error(
                        format!("{at}.zero_freq_hz"),
                        *zero_freq_hz,
                        "0 < zero_freq_hz < sample_rate_hz / 2",
                    ));
                }
                if !(*zero_zeta > -1.0 && *zero_zeta < 1.0) {
                    return Err(value_error(
                        format!("{at}.zero_zeta"),
                        *zero_zeta,
                        "-1 < zero_zeta < 1",
                    ));
                }
                let m = StructuralMode {
                    freq_hz: *freq_hz,
                    zeta: *zeta,
                    zero_freq_hz: *zero_freq_hz,
                    zero_zeta: *zero_zeta,
                };
                if crate::stage::structural_zoh(&m, 1.0 / sample_rate_hz).is_none() {
                    return Err(value_error(
                        format!("{at}.zero_freq_hz"),
                        *zero_freq_hz,
                        "a mode with a finite ZOH discretisation (freq_hz / zero_freq_hz not so large that it overflows)",
                    ));
                }
                if x.structural_modes.len() == MAX_STRUCTURAL_MODES {
                    return Err(ModelError::Value {
                        field: at,
                        value: "a 5th structural mode".into(),
                        allowed: "at most 4 structural_mode entries in all",
                    });
                }
                x.structural_modes.push(m);
            }
            _ => {}
        }
        Ok(())
    }
}

/// A second entry of a kind the model may carry once.
fn once(at: &str, kind: &'static str) -> ModelError {
    ModelError::Value {
        field: at.to_string(),
        value: format!("a second `{kind}`"),
        allowed: "at most one of each of input_saturation, slew_rate_limit, sensor_noise, rate_dependent_hysteresis, asymmetric_hysteresis, initial_hysteresis_state, output_asymmetry, log_creep, sensor_nonlinearity",
    }
}

fn finite(at: &str, key: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(value_error(format!("{at}.{key}"), v, "finite"))
    }
}

fn value_error(field: impl Into<String>, value: f64, allowed: &'static str) -> ModelError {
    ModelError::Value {
        field: field.into(),
        value: value.to_string(),
        allowed,
    }
}

/// Parses JSON text into `T`; an error names the path of the offending value and its
/// line and column.
pub(crate) fn parse_json<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, ModelError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        ModelError::Syntax {
            path,
            line: inner.line(),
            column: inner.column(),
            message: strip_position(&inner.to_string()),
        }
    })
}

impl ModelFile {
    /// Parses the JSON text of a model file (shape only; [`Model::new`] validates values).
    pub fn from_json(text: &str) -> Result<Self, ModelError> {
        let file = parse_json(text)?;
        match crate::tags::numeric_tag(text, &["kind"]) {
            Some((path, value)) => Err(ModelError::Tag { path, value }),
            None => Ok(file),
        }
    }

    /// The file as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        // A struct of strings, numbers and vectors always serialises.
        serde_json::to_string_pretty(self).expect("a model file serialises")
    }
}

/// serde_json appends " at line L column C"; the error carries them as fields.
fn strip_position(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) => message[..i].to_string(),
        None => message.to_string(),
    }
}

impl Model {
    /// Validates a parsed file: format, ranges, hysteresis, dynamics (discretised if
    /// continuous) and extensions.
    pub fn new(file: ModelFile) -> Result<Self, ModelError> {
        if file.format != MODEL_FORMAT {
            return Err(ModelError::Format(file.format));
        }
        let fs = file.sample_rate_hz;
        if !(fs.is_finite() && fs > 0.0) {
            return Err(value_error("sample_rate_hz", fs, "finite and > 0"));
        }
        let ts_s = 1.0 / fs;
        let (lo, hi) = (file.input.min, file.input.max);
        if !lo.is_finite() {
            return Err(value_error("input.min", lo, "finite"));
        }
        if !(hi.is_finite() && hi > lo) {
            return Err(value_error("input.max", hi, "finite and > input.min"));
        }
        let hysteresis = match &file.hysteresis {
            None => None,
            Some(HysteresisSpec::PrandtlIshlinskii {
                thresholds,
                weights,
            }) => Some(HysteresisModel::Classical(PrandtlIshlinskii::new(
                thresholds.clone(),
                weights.clone(),
            )?)),
            Some(HysteresisSpec::ModifiedPrandtlIshlinskii {
                cubic,
                linear,
                thresholds,
                weights,
            }) => Some(HysteresisModel::Modified(ModifiedPrandtlIshlinskii::new(
                *cubic,
                *linear,
                thresholds.clone(),
                weights.clone(),
            )?)),
        };
        let dynamics = match &file.dynamics {
            DynamicsSpec::DiscreteStateSpace { a, b, c, d } => {
                DiscreteSs::new(a.clone(), b.clone(), c.clone(), *d, ts_s)?
            }
            DynamicsSpec::ContinuousTransferFunction { num, den } => {
                let tf = TransferFunction::new(num.clone(), den.clone())?;
                c2d_zoh(&tf.to_state_space()?.balanced(), ts_s)?
            }
        };
        let extensions = Extensions::collect(
            file.extensions
                .iter()
                .enumerate()
                .map(|(i, e)| (format!("extensions[{i}]"), e)),
            fs,
            (lo, hi),
            hysteresis.is_some(),
            &dynamics,
        )?;
        Ok(Self {
            file,
            hysteresis,
            dynamics,
            extensions,
        })
    }

    /// The "true stage": this model with the entries of `extra` appended to its
    /// extensions (errors in them name `extra[j]`).
    pub fn with_extra(&self, extra: &[ExtensionSpec]) -> Result<Model, ModelError> {
        let own = self
            .file
            .extensions
            .iter()
            .enumerate()
            .map(|(i, e)| (format!("extensions[{i}]"), e));
        let added = extra
            .iter()
            .enumerate()
            .map(|(j, e)| (format!("extra[{j}]"), e));
        let extensions = Extensions::collect(
            own.chain(added),
            self.sample_rate_hz(),
            self.input_range(),
            self.hysteresis.is_some(),
            &self.dynamics,
        )?;
        let mut file = self.file.clone();
        file.extensions.extend_from_slice(extra);
        Ok(Self {
            file,
            hysteresis: self.hysteresis.clone(),
            dynamics: self.dynamics.clone(),
            extensions,
        })
    }

    /// Parses and validates the JSON text of a model file.
    pub fn from_json(text: &str) -> Result<Self, ModelError> {
        Self::new(ModelFile::from_json(text)?)
    }

    /// The file this model was built from, as it will be written.
    pub fn file(&self) -> &ModelFile {
        &self.file
    }

    /// The model as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        self.file.to_json()
    }

    /// The hysteresis, if any.
    pub fn hysteresis(&self) -> Option<&HysteresisModel> {
        self.hysteresis.as_ref()
    }

    /// The discrete dynamics (discretised if the file gives a transfer function).
    pub fn dynamics(&self) -> &DiscreteSs {
        &self.dynamics
    }

    /// The validated extensions, grouped by where they act.
    pub fn extensions(&self) -> &Extensions {
        &self.extensions
    }

    /// Input delay in samples (sum of the `input_delay` extensions).
    pub fn input_delay_samples(&self) -> usize {
        self.extensions.input_delay
    }

    /// The constant added to the output (sum of the `output_offset` extensions).
    pub fn output_offset(&self) -> f64 {
        self.extensions.output_offset
    }

    /// Sample rate, Hz.
    pub fn sample_rate_hz(&self) -> f64 {
        self.file.sample_rate_hz
    }

    /// The safe input range `(min, max)`.
    pub fn input_range(&self) -> (f64, f64) {
        (self.file.input.min, self.file.input.max)
    }

    /// The model's response `y` to the input `u` from the zero state, extensions
    /// included: `y(k) = C x(k) + D w(k)` and the rest of the chain.
    ///
    /// The input is not clamped to the safe range: this is the model, not the stage.
    /// Runs [`SimulatedStage::respond`], so it gives the per-sample stage's bits.
    pub fn simulate(&self, u: &[f64]) -> Result<Vec<f64>, ModelError> {
        if let Some(index) = u.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::InputNotFinite { index });
        }
        let mut stage = SimulatedStage::new(self);
        Ok(u.iter().map(|&uk| stage.respond(uk)).collect())
    }

    /// The linear part's input `w_lin(k)` over `u` (other inputs at 0): what every
    /// parallel branch (`creep`, `unmodeled_resonance`, `log_creep`) is driven by.
    pub fn linear_input(&self, u: &[f64]) -> Result<Vec<f64>, ModelError> {
        if let Some(index) = u.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::InputNotFinite { index });
        }
        let mut stage = SimulatedStage::new(self);
        Ok(u.iter().map(|&uk| stage.linear_input(uk)).collect())
    }

    /// As [`Model::simulate`], with the other actuators' commands: `others[c − 1]`
    /// drives every `cross_coupling` path of `channel` c (each as long as `u`).
    /// Channels beyond the paths' are not read. [`Model::simulate`] is this with
    /// every other input 0.
    pub fn simulate_with_inputs(
        &self,
        u: &[f64],
        others: &[&[f64]],
    ) -> Result<Vec<f64>, ModelError> {
        if let Some(index) = u.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::InputNotFinite { index });
        }
        for (j, o) in others.iter().enumerate() {
            if o.len() != u.len() {
                return Err(ModelError::Value {
                    field: format!("others[{j}]"),
                    value: format!("{} samples for {} of `u`", o.len(), u.len()),
                    allowed: "as many samples as `u`",
                });
            }
            if let Some(i) = o.iter().position(|v| !v.is_finite()) {
                return Err(ModelError::Value {
                    field: format!("others[{j}]"),
                    value: format!("sample {i} = {}", o[i]),
                    allowed: "any finite number",
                });
            }
        }
        let needed = self
            .extensions
            .cross_couplings
            .iter()
            .map(|c| c.channel)
            .max()
            .unwrap_or(0);
        if needed > others.len() {
            return Err(ModelError::Value {
                field: "others".into(),
                value: format!(
                    "{} other input(s) for a cross_coupling of channel {needed}",
                    others.len()
                ),
                allowed: "one other input for each channel up to the highest cross_coupling channel",
            });
        }
        let mut stage = SimulatedStage::new(self);
        let mut row = vec![0.0; others.len()];
        Ok(u.iter()
            .enumerate()
            .map(|(k, &uk)| {
                for (r, o) in row.iter_mut().zip(others) {
                    *r = o[k];
                }
                stage.respond_with_inputs(uk, &row)
            })
            .collect())
    }
}
