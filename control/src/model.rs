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
//! Reading is strict: unknown keys, unknown `kind`s, a wrong `format` and every
//! inconsistent value are errors that name the field's path (`hysteresis.weights[3]`).
//! This module parses and formats text only; reading and writing files is the caller's.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::hysteresis::{
    Hysteresis, HysteresisError, ModifiedPrandtlIshlinskii, PlayState, PrandtlIshlinskii,
};
use crate::linear::{C2dError, DiscreteSs, PaddedSs, SsError, TfError, TransferFunction, c2d_zoh};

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
        /// What serde found wrong, e.g. ``unknown variant `creep`, expected `input_delay` ``.
        message: String,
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
    fn new_state(&self) -> PlayState {
        match self {
            Self::Classical(h) => h.new_state(),
            Self::Modified(h) => h.new_state(),
        }
    }

    fn step(&self, s: &mut PlayState, u: f64) -> f64 {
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
    input_delay: usize,
    output_offset: f64,
}

fn value_error(field: impl Into<String>, value: f64, allowed: &'static str) -> ModelError {
    ModelError::Value {
        field: field.into(),
        value: value.to_string(),
        allowed,
    }
}

impl ModelFile {
    /// Parses the JSON text of a model file (shape only; [`Model::new`] validates values).
    pub fn from_json(text: &str) -> Result<Self, ModelError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let parsed: Result<Self, _> = serde_path_to_error::deserialize(de);
        parsed.map_err(|e| {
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
        let mut input_delay = 0;
        let mut output_offset = 0.0;
        for (i, e) in file.extensions.iter().enumerate() {
            match e {
                ExtensionSpec::InputDelay { samples } => {
                    if *samples > MAX_INPUT_DELAY_SAMPLES {
                        return Err(ModelError::Value {
                            field: format!("extensions[{i}].samples"),
                            value: samples.to_string(),
                            allowed: "0..=20000",
                        });
                    }
                    input_delay += samples;
                }
                ExtensionSpec::OutputOffset { value } => {
                    if !value.is_finite() {
                        return Err(value_error(
                            format!("extensions[{i}].value"),
                            *value,
                            "finite",
                        ));
                    }
                    output_offset += value;
                }
            }
        }
        if input_delay > MAX_INPUT_DELAY_SAMPLES {
            return Err(ModelError::Value {
                field: "extensions".into(),
                value: format!("{input_delay} samples of input delay in all"),
                allowed: "at most 20000 in all",
            });
        }
        Ok(Self {
            file,
            hysteresis,
            dynamics,
            input_delay,
            output_offset,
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

    /// Input delay in samples (sum of the `input_delay` extensions).
    pub fn input_delay_samples(&self) -> usize {
        self.input_delay
    }

    /// The constant added to the output (sum of the `output_offset` extensions).
    pub fn output_offset(&self) -> f64 {
        self.output_offset
    }

    /// Sample rate, Hz.
    pub fn sample_rate_hz(&self) -> f64 {
        self.file.sample_rate_hz
    }

    /// The safe input range `(min, max)`.
    pub fn input_range(&self) -> (f64, f64) {
        (self.file.input.min, self.file.input.max)
    }

    /// The model's response `y` to the input `u` from the zero state.
    ///
    /// The input is not clamped to the safe range: this is the model, not the stage.
    pub fn simulate(&self, u: &[f64]) -> Result<Vec<f64>, ModelError> {
        if let Some(index) = u.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::InputNotFinite { index });
        }
        let mut play = self.hysteresis.as_ref().map(HysteresisModel::new_state);
        let mut x = self.dynamics.zero_state();
        // Up to order 8 the fixed-size kernel runs the same recursion with unrolled loops.
        let mut padded = PaddedSs::new(&self.dynamics);
        let d_gain = self.dynamics.d();
        let d = self.input_delay;
        // A ring of the last `d` hysteresis outputs, zero before the first sample.
        let mut ring = vec![0.0; d];
        let mut y = Vec::with_capacity(u.len());
        for (k, &uk) in u.iter().enumerate() {
            let w = match (&self.hysteresis, &mut play) {
                (Some(h), Some(s)) => h.step(s, uk),
                _ => uk,
            };
            let w_in = if d == 0 {
                w
            } else {
                let slot = k % d;
                std::mem::replace(&mut ring[slot], w)
            };
            let yk = match &mut padded {
                Some(p) => {
                    let yk = p.output_strict() + d_gain * w_in;
                    p.advance(w_in);
                    yk
                }
                None => self.dynamics.step(&mut x, w_in),
            };
            y.push(yk + self.output_offset);
        }
        Ok(y)
    }
}
