//! The one-line text form of a reference, `kind:key=value,key=value`, as typed on
//! a command line: parsing with errors that name the key, and printing that
//! parses back to the same reference.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

use super::{
    BandLimitedNoise, ComplexSignal, MultiTriangle, Reference, ReferenceError, Sine, Step, Sweep,
    SweepLaw,
};

const KINDS: &str = "sine, cs, step, triangle, sweep, noise";

/// Why a reference's text form was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ParseReferenceError {
    /// No `kind:` prefix.
    #[error("`{0}` has no kind (expected `kind:key=value,...`, kinds: {KINDS})")]
    NoKind(String),
    /// The kind is not one of the known references.
    #[error("kind `{0}` is not allowed (allowed: {KINDS})")]
    UnknownKind(String),
    /// An item is not `key=value`.
    #[error("`{0}` is not allowed (allowed: key=value)")]
    NotAPair(String),
    /// A key that this kind does not have.
    #[error("key `{key}` is not allowed for `{kind}` (allowed: {allowed})")]
    UnknownKey {
        /// The reference kind.
        kind: &'static str,
        /// The rejected key.
        key: String,
        /// The kind's keys.
        allowed: &'static str,
    },
    /// A key given twice.
    #[error("key `{0}` is given twice (allowed: once)")]
    DuplicateKey(String),
    /// A required key is absent.
    #[error("key `{key}` is required for `{kind}`")]
    MissingKey {
        /// The reference kind.
        kind: &'static str,
        /// The missing key.
        key: &'static str,
    },
    /// A value that does not parse.
    #[error("key `{key}`: `{value}` is not allowed (allowed: {allowed})")]
    BadValue {
        /// The key.
        key: &'static str,
        /// The text given.
        value: String,
        /// What the key accepts.
        allowed: &'static str,
    },
    /// The values parse but are out of range.
    #[error(transparent)]
    Invalid(#[from] ReferenceError),
}

/// A kind's name and its keys; `true` marks a required key.
struct Kind {
    name: &'static str,
    keys: &'static [(&'static str, bool)],
    listing: &'static str,
}

const SINE: Kind = Kind {
    name: "sine",
    keys: &[
        ("amp_um", true),
        ("freq_hz", true),
        ("offset_um", false),
        ("phase_rad", false),
    ],
    listing: "amp_um, freq_hz, offset_um, phase_rad",
};
const CS: Kind = Kind {
    name: "cs",
    keys: &[("f_max_hz", true), ("scale", false)],
    listing: "f_max_hz, scale",
};
const STEP: Kind = Kind {
    name: "step",
    keys: &[("time_s", false), ("initial_um", false), ("final_um", true)],
    listing: "time_s, initial_um, final_um",
};
const TRIANGLE: Kind = Kind {
    name: "triangle",
    keys: &[("amps_um", true), ("freq_hz", true), ("offset_um", false)],
    listing: "amps_um (a/b/c), freq_hz, offset_um",
};
const SWEEP: Kind = Kind {
    name: "sweep",
    keys: &[
        ("f0_hz", true),
        ("f1_hz", true),
        ("duration_s", true),
        ("amp_um", true),
        ("offset_um", false),
        ("law", false),
    ],
    listing: "f0_hz, f1_hz, duration_s, amp_um, offset_um, law (lin|log)",
};
const NOISE: Kind = Kind {
    name: "noise",
    keys: &[
        ("band_hz", true),
        ("rms_um", true),
        ("seed", false),
        ("offset_um", false),
    ],
    listing: "band_hz, rms_um, seed, offset_um",
};

/// The checked `key=value` pairs of one reference.
struct Fields<'a> {
    kind: &'static Kind,
    pairs: Vec<(&'static str, &'a str)>,
}

impl<'a> Fields<'a> {
    fn new(kind: &'static Kind, body: &'a str) -> Result<Self, ParseReferenceError> {
        let mut pairs: Vec<(&'static str, &'a str)> = Vec::new();
        for item in body.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (key, value) = item
                .split_once('=')
                .ok_or_else(|| ParseReferenceError::NotAPair(item.to_string()))?;
            let key = key.trim();
            let known = kind.keys.iter().find(|(k, _)| *k == key).ok_or_else(|| {
                ParseReferenceError::UnknownKey {
                    kind: kind.name,
                    key: key.to_string(),
                    allowed: kind.listing,
                }
            })?;
            if pairs.iter().any(|(k, _)| *k == known.0) {
                return Err(ParseReferenceError::DuplicateKey(key.to_string()));
            }
            pairs.push((known.0, value.trim()));
        }
        for &(key, required) in kind.keys {
            if required && !pairs.iter().any(|(k, _)| *k == key) {
                return Err(ParseReferenceError::MissingKey {
                    kind: kind.name,
                    key,
                });
            }
        }
        Ok(Self { kind, pairs })
    }

    fn raw(&self, key: &'static str) -> Option<&'a str> {
        debug_assert!(self.kind.keys.iter().any(|(k, _)| *k == key));
        self.pairs.iter().find(|(k, _)| *k == key).map(|(_, v)| *v)
    }

    fn num(&self, key: &'static str, default: f64) -> Result<f64, ParseReferenceError> {
        match self.raw(key) {
            None => Ok(default),
            Some(v) => parse_number(key, v),
        }
    }
}

fn parse_number(key: &'static str, v: &str) -> Result<f64, ParseReferenceError> {
    v.parse::<f64>().map_err(|_| ParseReferenceError::BadValue {
        key,
        value: v.to_string(),
        allowed: "a decimal number",
    })
}

impl FromStr for Reference {
    type Err = ParseReferenceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (kind, body) = s
            .trim()
            .split_once(':')
            .ok_or_else(|| ParseReferenceError::NoKind(s.to_string()))?;
        let kind = match kind.trim() {
            "sine" => &SINE,
            "cs" => &CS,
            "step" => &STEP,
            "triangle" => &TRIANGLE,
            "sweep" => &SWEEP,
            "noise" => &NOISE,
            other => return Err(ParseReferenceError::UnknownKind(other.to_string())),
        };
        let f = Fields::new(kind, body)?;
        // Required keys are present (checked by Fields::new), so their default is unused.
        Ok(match kind.name {
            "sine" => Reference::Sine(Sine::new(
                f.num("amp_um", 0.0)?,
                f.num("freq_hz", 0.0)?,
                f.num("offset_um", 0.0)?,
                f.num("phase_rad", 0.0)?,
            )?),
            "cs" => Reference::ComplexSignal(ComplexSignal::new(
                f.num("f_max_hz", 0.0)?,
                f.num("scale", 1.0)?,
            )?),
            "step" => Reference::Step(Step::new(
                f.num("time_s", 0.0)?,
                f.num("initial_um", 0.0)?,
                f.num("final_um", 0.0)?,
            )?),
            "triangle" => {
                let amps = f
                    .raw("amps_um")
                    .unwrap_or("")
                    .split('/')
                    .map(|a| parse_number("amps_um", a.trim()))
                    .collect::<Result<Vec<f64>, _>>()?;
                Reference::Triangle(MultiTriangle::new(
                    amps,
                    f.num("freq_hz", 0.0)?,
                    f.num("offset_um", 0.0)?,
                )?)
            }
            "sweep" => {
                let law = match f.raw("law") {
                    None | Some("lin") => SweepLaw::Linear,
                    Some("log") => SweepLaw::Logarithmic,
                    Some(other) => {
                        return Err(ParseReferenceError::BadValue {
                            key: "law",
                            value: other.to_string(),
                            allowed: "lin or log",
                        });
                    }
                };
                Reference::Sweep(Sweep::new(
                    f.num("f0_hz", 0.0)?,
                    f.num("f1_hz", 0.0)?,
                    f.num("duration_s", 0.0)?,
                    f.num("amp_um", 0.0)?,
                    f.num("offset_um", 0.0)?,
                    law,
                )?)
            }
            // The kinds above are matched by name, so only `noise` is left.
            _ => {
                let seed = match f.raw("seed") {
                    None => 0,
                    Some(v) => v
                        .parse::<u64>()
                        .map_err(|_| ParseReferenceError::BadValue {
                            key: "seed",
                            value: v.to_string(),
                            allowed: "an integer 0 ..= 18446744073709551615",
                        })?,
                };
                Reference::Noise(BandLimitedNoise::new(
                    f.num("band_hz", 0.0)?,
                    f.num("rms_um", 0.0)?,
                    seed,
                    f.num("offset_um", 0.0)?,
                )?)
            }
        })
    }
}

/// Writes the text form; `f64`'s `Display` is the shortest exact decimal, so it parses back unchanged.
impl fmt::Display for Reference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reference::Sine(s) => write!(
                f,
                "sine:amp_um={},freq_hz={},offset_um={},phase_rad={}",
                s.amp_um, s.freq_hz, s.offset_um, s.phase_rad
            ),
            Reference::ComplexSignal(s) => {
                write!(f, "cs:f_max_hz={},scale={}", s.f_max_hz, s.scale)
            }
            Reference::Step(s) => write!(
                f,
                "step:time_s={},initial_um={},final_um={}",
                s.time_s, s.initial_um, s.final_um
            ),
            Reference::Triangle(s) => {
                let amps: Vec<String> = s.amps_um.iter().map(f64::to_string).collect();
                write!(
                    f,
                    "triangle:amps_um={},freq_hz={},offset_um={}",
                    amps.join("/"),
                    s.freq_hz,
                    s.offset_um
                )
            }
            Reference::Sweep(s) => write!(
                f,
                "sweep:f0_hz={},f1_hz={},duration_s={},amp_um={},offset_um={},law={}",
                s.f0_hz,
                s.f1_hz,
                s.duration_s,
                s.amp_um,
                s.offset_um,
                match s.law {
                    SweepLaw::Linear => "lin",
                    SweepLaw::Logarithmic => "log",
                }
            ),
            Reference::Noise(s) => write!(
                f,
                "noise:band_hz={},rms_um={},seed={},offset_um={}",
                s.band_hz, s.rms_um, s.seed, s.offset_um
            ),
        }
    }
}
