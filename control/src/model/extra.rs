//! The text forms of "extra physics" (extensions added to a model to form a true
//! stage) for command lines: a JSON array of the model file's extension objects, or
//! the inline form `kind:key=value,key=value;kind:...`, e.g.
//! `creep:tau_s=2,gain=0.05;sensor_noise:rms=0.01,seed=1;input_delay:samples=3`.
//!
//! The keys are the JSON field names; a list (`log_creep`'s `gains`, `cross_coupling`'s
//! `num` and `den`) is written as
//! numbers separated by spaces, e.g. `log_creep:tau_min_s=0.01,tau_max_s=100,gains=0.01
//! 0.01 0.01`, and a matrix (`cross_coupling_state_space`'s `a`) as such rows separated
//! by `/`. Parsing checks the syntax, the keys and the
//! number formats, naming the item, the key and what is allowed; the ranges are
//! checked when the list is added to a model ([`super::Model::with_extra`]), where
//! the sample rate and the input range are known. Printing gives text that parses
//! back to the same list (`f64`'s `Display` is the shortest exact decimal).
//!
//! ```
//! use control::model::extra::{format_extra_physics, parse_extra_physics};
//! let list = parse_extra_physics("creep:tau_s=2,gain=0.05;input_delay:samples=3").unwrap();
//! assert_eq!(list.len(), 2);
//! assert_eq!(format_extra_physics(&list), "creep:tau_s=2,gain=0.05;input_delay:samples=3");
//! ```

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

use super::{ExtensionSpec, ModelError};

/// Every kind of the inline form, as listed in errors.
pub const KINDS: &str = "input_delay, output_offset, creep, unmodeled_resonance, input_saturation, \
     slew_rate_limit, sensor_drift, sensor_noise, gain_error, rate_dependent_hysteresis, \
     asymmetric_hysteresis, initial_hysteresis_state, structural_mode, output_asymmetry, log_creep, sensor_nonlinearity, \
     cross_coupling, cross_coupling_state_space";

/// Why the inline form of extra physics was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ParseExtraPhysicsError {
    /// An item has no `kind:` prefix.
    #[error(
        "extra physics item {item}: `{text}` has no kind (allowed: `kind:key=value,...`, kinds: {KINDS})"
    )]
    NoKind {
        /// 0-based index of the item among the `;`-separated items.
        item: usize,
        /// The item's text.
        text: String,
    },
    /// The kind is not an extension kind.
    #[error("extra physics item {item}: kind `{kind}` is not allowed (allowed: {KINDS})")]
    UnknownKind {
        /// 0-based index of the item.
        item: usize,
        /// The kind given.
        kind: String,
    },
    /// A part of an item is not `key=value`.
    #[error("extra physics item {item} (`{kind}`): `{text}` is not allowed (allowed: key=value)")]
    NotAPair {
        /// 0-based index of the item.
        item: usize,
        /// The item's kind.
        kind: &'static str,
        /// The offending text.
        text: String,
    },
    /// A key this kind does not have.
    #[error(
        "extra physics item {item} (`{kind}`): key `{key}` is not allowed (allowed: {allowed})"
    )]
    UnknownKey {
        /// 0-based index of the item.
        item: usize,
        /// The item's kind.
        kind: &'static str,
        /// The key given.
        key: String,
        /// The kind's keys.
        allowed: &'static str,
    },
    /// A key given twice.
    #[error("extra physics item {item} (`{kind}`): key `{key}` is given twice (allowed: once)")]
    DuplicateKey {
        /// 0-based index of the item.
        item: usize,
        /// The item's kind.
        kind: &'static str,
        /// The repeated key.
        key: &'static str,
    },
    /// A required key is absent.
    #[error("extra physics item {item} (`{kind}`): key `{key}` is missing (required: {required})")]
    MissingKey {
        /// 0-based index of the item.
        item: usize,
        /// The item's kind.
        kind: &'static str,
        /// The missing key.
        key: &'static str,
        /// The kind's required keys.
        required: &'static str,
    },
    /// A value that does not parse as the key's type.
    #[error(
        "extra physics item {item} (`{kind}`): key `{key}`: `{value}` is not allowed (allowed: {allowed})"
    )]
    BadValue {
        /// 0-based index of the item.
        item: usize,
        /// The item's kind.
        kind: &'static str,
        /// The key.
        key: &'static str,
        /// The text given.
        value: String,
        /// What the key accepts.
        allowed: &'static str,
    },
}

/// A kind's name, its keys (`true`: required) and their listing for errors.
struct Kind {
    name: &'static str,
    keys: &'static [(&'static str, bool)],
    listing: &'static str,
    required: &'static str,
}

const fn kind(
    name: &'static str,
    keys: &'static [(&'static str, bool)],
    listing: &'static str,
    required: &'static str,
) -> Kind {
    Kind {
        name,
        keys,
        listing,
        required,
    }
}

const ALL: [Kind; 18] = [
    kind("input_delay", &[("samples", true)], "samples", "samples"),
    kind("output_offset", &[("value", true)], "value", "value"),
    kind(
        "creep",
        &[("tau_s", true), ("gain", true)],
        "tau_s, gain",
        "tau_s, gain",
    ),
    kind(
        "unmodeled_resonance",
        &[("freq_hz", true), ("zeta", true), ("gain", true)],
        "freq_hz, zeta, gain",
        "freq_hz, zeta, gain",
    ),
    kind(
        "input_saturation",
        &[("min", true), ("max", true)],
        "min, max",
        "min, max",
    ),
    kind(
        "slew_rate_limit",
        &[("v_per_s", true)],
        "v_per_s",
        "v_per_s",
    ),
    kind(
        "sensor_drift",
        &[("um_per_s", true), ("initial_um", false)],
        "um_per_s, initial_um",
        "um_per_s",
    ),
    kind(
        "sensor_noise",
        &[("rms", true), ("seed", true)],
        "rms, seed",
        "rms, seed",
    ),
    kind("gain_error", &[("factor", true)], "factor", "factor"),
    kind(
        "rate_dependent_hysteresis",
        &[("rate_s", true)],
        "rate_s",
        "rate_s",
    ),
    kind(
        "asymmetric_hysteresis",
        &[("centre_v", true), ("quadratic", true), ("cubic", true)],
        "centre_v, quadratic, cubic",
        "centre_v, quadratic, cubic",
    ),
    kind(
        "initial_hysteresis_state",
        &[("rest_v", true)],
        "rest_v",
        "rest_v",
    ),
    kind(
        "structural_mode",
        &[
            ("freq_hz", true),
            ("zeta", true),
            ("zero_freq_hz", true),
            ("zero_zeta", true),
        ],
        "freq_hz, zeta, zero_freq_hz, zero_zeta",
        "freq_hz, zeta, zero_freq_hz, zero_zeta",
    ),
    kind(
        "output_asymmetry",
        &[("centre", true), ("quadratic", true), ("cubic", true)],
        "centre, quadratic, cubic",
        "centre, quadratic, cubic",
    ),
    kind(
        "log_creep",
        &[("tau_min_s", true), ("tau_max_s", true), ("gains", true)],
        "tau_min_s, tau_max_s, gains",
        "tau_min_s, tau_max_s, gains",
    ),
    kind(
        "sensor_nonlinearity",
        &[("centre", true), ("quadratic", true), ("cubic", true)],
        "centre, quadratic, cubic",
        "centre, quadratic, cubic",
    ),
    kind(
        "cross_coupling",
        &[("channel", true), ("num", true), ("den", true)],
        "channel, num, den",
        "channel, num, den",
    ),
    kind(
        "cross_coupling_state_space",
        &[
            ("channel", true),
            ("a", true),
            ("b", true),
            ("c", true),
            ("d", true),
        ],
        "channel, a, b, c, d",
        "channel, a, b, c, d",
    ),
];

/// The checked `key=value` pairs of one item.
struct Fields<'a> {
    item: usize,
    kind: &'static Kind,
    pairs: Vec<(&'static str, &'a str)>,
}

impl<'a> Fields<'a> {
    fn new(
        item: usize,
        kind: &'static Kind,
        body: &'a str,
    ) -> Result<Self, ParseExtraPhysicsError> {
        let mut pairs: Vec<(&'static str, &'a str)> = Vec::new();
        for part in body.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (key, value) =
                part.split_once('=')
                    .ok_or_else(|| ParseExtraPhysicsError::NotAPair {
                        item,
                        kind: kind.name,
                        text: part.to_string(),
                    })?;
            let key = key.trim();
            let known = kind.keys.iter().find(|(k, _)| *k == key).ok_or_else(|| {
                ParseExtraPhysicsError::UnknownKey {
                    item,
                    kind: kind.name,
                    key: key.to_string(),
                    allowed: kind.listing,
                }
            })?;
            if pairs.iter().any(|(k, _)| *k == known.0) {
                return Err(ParseExtraPhysicsError::DuplicateKey {
                    item,
                    kind: kind.name,
                    key: known.0,
                });
            }
            pairs.push((known.0, value.trim()));
        }
        for &(key, required) in kind.keys {
            if required && !pairs.iter().any(|(k, _)| *k == key) {
                return Err(ParseExtraPhysicsError::MissingKey {
                    item,
                    kind: kind.name,
                    key,
                    required: kind.required,
                });
            }
        }
        Ok(Self { item, kind, pairs })
    }

    fn raw(&self, key: &'static str) -> Option<&'a str> {
        debug_assert!(self.kind.keys.iter().any(|(k, _)| *k == key));
        self.pairs.iter().find(|(k, _)| *k == key).map(|(_, v)| *v)
    }

    fn parsed<T: FromStr>(
        &self,
        key: &'static str,
        default: T,
        allowed: &'static str,
    ) -> Result<T, ParseExtraPhysicsError> {
        match self.raw(key) {
            None => Ok(default),
            Some(v) => v
                .parse::<T>()
                .map_err(|_| ParseExtraPhysicsError::BadValue {
                    item: self.item,
                    kind: self.kind.name,
                    key,
                    value: v.to_string(),
                    allowed,
                }),
        }
    }

    fn num(&self, key: &'static str) -> Result<f64, ParseExtraPhysicsError> {
        self.parsed(key, 0.0, "a decimal number")
    }

    /// A list of decimal numbers separated by spaces (`gains=0.01 0.02 0.01`).
    fn nums(&self, key: &'static str) -> Result<Vec<f64>, ParseExtraPhysicsError> {
        let raw = self.raw(key).unwrap_or("");
        raw.split_whitespace()
            .map(|v| {
                v.parse::<f64>()
                    .map_err(|_| ParseExtraPhysicsError::BadValue {
                        item: self.item,
                        kind: self.kind.name,
                        key,
                        value: raw.to_string(),
                        allowed: "decimal numbers separated by spaces",
                    })
            })
            .collect()
    }
}

impl Fields<'_> {
    /// Rows of decimal numbers, the rows separated by `/` and the numbers by spaces
    /// (`a=0.9 0.1/-0.1 0.9`).
    fn rows(&self, key: &'static str) -> Result<Vec<Vec<f64>>, ParseExtraPhysicsError> {
        let raw = self.raw(key).unwrap_or("");
        raw.split('/')
            .map(|row| {
                row.split_whitespace()
                    .map(|v| v.parse::<f64>())
                    .collect::<Result<Vec<f64>, _>>()
                    .map_err(|_| ParseExtraPhysicsError::BadValue {
                        item: self.item,
                        kind: self.kind.name,
                        key,
                        value: raw.to_string(),
                        allowed: "rows of decimal numbers separated by spaces, the rows by `/`",
                    })
            })
            .collect()
    }
}

/// Parses one item `kind:key=value,...`; `item` is its index, for errors.
fn parse_item(item: usize, text: &str) -> Result<ExtensionSpec, ParseExtraPhysicsError> {
    let (name, body) = text
        .split_once(':')
        .ok_or_else(|| ParseExtraPhysicsError::NoKind {
            item,
            text: text.to_string(),
        })?;
    let name = name.trim();
    let kind =
        ALL.iter()
            .find(|k| k.name == name)
            .ok_or_else(|| ParseExtraPhysicsError::UnknownKind {
                item,
                kind: name.to_string(),
            })?;
    let f = Fields::new(item, kind, body)?;
    // Required keys are present (checked by Fields::new), so their default is unused.
    Ok(match kind.name {
        "input_delay" => ExtensionSpec::InputDelay {
            samples: f.parsed("samples", 0, "an integer 0..=20000")?,
        },
        "output_offset" => ExtensionSpec::OutputOffset {
            value: f.num("value")?,
        },
        "creep" => ExtensionSpec::Creep {
            tau_s: f.num("tau_s")?,
            gain: f.num("gain")?,
        },
        "unmodeled_resonance" => ExtensionSpec::UnmodeledResonance {
            freq_hz: f.num("freq_hz")?,
            zeta: f.num("zeta")?,
            gain: f.num("gain")?,
        },
        "input_saturation" => ExtensionSpec::InputSaturation {
            min: f.num("min")?,
            max: f.num("max")?,
        },
        "slew_rate_limit" => ExtensionSpec::SlewRateLimit {
            v_per_s: f.num("v_per_s")?,
        },
        "sensor_drift" => ExtensionSpec::SensorDrift {
            um_per_s: f.num("um_per_s")?,
            initial_um: f.num("initial_um")?,
        },
        "sensor_noise" => ExtensionSpec::SensorNoise {
            rms: f.num("rms")?,
            seed: f.parsed("seed", 0, "an integer 0..=18446744073709551615")?,
        },
        "rate_dependent_hysteresis" => ExtensionSpec::RateDependentHysteresis {
            rate_s: f.num("rate_s")?,
        },
        "asymmetric_hysteresis" => ExtensionSpec::AsymmetricHysteresis {
            centre_v: f.num("centre_v")?,
            quadratic: f.num("quadratic")?,
            cubic: f.num("cubic")?,
        },
        "initial_hysteresis_state" => ExtensionSpec::InitialHysteresisState {
            rest_v: f.num("rest_v")?,
        },
        "structural_mode" => ExtensionSpec::StructuralMode {
            freq_hz: f.num("freq_hz")?,
            zeta: f.num("zeta")?,
            zero_freq_hz: f.num("zero_freq_hz")?,
            zero_zeta: f.num("zero_zeta")?,
        },
        "output_asymmetry" => ExtensionSpec::OutputAsymmetry {
            centre: f.num("centre")?,
            quadratic: f.num("quadratic")?,
            cubic: f.num("cubic")?,
        },
        "log_creep" => ExtensionSpec::LogCreep {
            tau_min_s: f.num("tau_min_s")?,
            tau_max_s: f.num("tau_max_s")?,
            gains: f.nums("gains")?,
        },
        "sensor_nonlinearity" => ExtensionSpec::SensorNonlinearity {
            centre: f.num("centre")?,
            quadratic: f.num("quadratic")?,
            cubic: f.num("cubic")?,
        },
        "cross_coupling" => ExtensionSpec::CrossCoupling {
            channel: f.parsed("channel", 1, "an integer >= 1")?,
            num: f.nums("num")?,
            den: f.nums("den")?,
        },
        "cross_coupling_state_space" => ExtensionSpec::CrossCouplingStateSpace {
            channel: f.parsed("channel", 1, "an integer >= 1")?,
            a: f.rows("a")?,
            b: f.nums("b")?,
            c: f.nums("c")?,
            d: f.num("d")?,
        },
        // The kinds above are matched by name, so only `gain_error` is left.
        _ => ExtensionSpec::GainError {
            factor: f.num("factor")?,
        },
    })
}

/// Parses the inline form: items `kind:key=value,...` separated by `;` (empty items
/// are skipped, so empty text is the empty list).
pub fn parse_extra_physics(text: &str) -> Result<Vec<ExtensionSpec>, ParseExtraPhysicsError> {
    text.split(';')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .enumerate()
        .map(|(i, item)| parse_item(i, item))
        .collect()
}

/// The inline form of `extra`; [`parse_extra_physics`] reads it back to the same list.
pub fn format_extra_physics(extra: &[ExtensionSpec]) -> String {
    let items: Vec<String> = extra.iter().map(ExtensionSpec::to_string).collect();
    items.join(";")
}

/// Parses a JSON array of extension objects (the model file's `extensions` entries);
/// errors name the path, e.g. `[1].tau_s`.
pub fn extra_physics_from_json(text: &str) -> Result<Vec<ExtensionSpec>, ModelError> {
    super::parse_json(text)
}

/// `extra` as a pretty-printed JSON array, as [`extra_physics_from_json`] reads it.
pub fn extra_physics_to_json(extra: &[ExtensionSpec]) -> String {
    // Enums of numbers always serialise.
    serde_json::to_string_pretty(extra).expect("extensions serialise")
}

/// A list of numbers written separated by single spaces.
struct Spaced<'a>(&'a [f64]);

impl fmt::Display for Spaced<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, v) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{v}")?;
        }
        Ok(())
    }
}

/// One item of the inline form; parses back to the same extension.
impl FromStr for ExtensionSpec {
    type Err = ParseExtraPhysicsError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        parse_item(0, s.trim())
    }
}

/// Writes the inline form of one extension, every key included.
impl fmt::Display for ExtensionSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InputDelay { samples } => write!(f, "input_delay:samples={samples}"),
            Self::OutputOffset { value } => write!(f, "output_offset:value={value}"),
            Self::Creep { tau_s, gain } => write!(f, "creep:tau_s={tau_s},gain={gain}"),
            Self::UnmodeledResonance {
                freq_hz,
                zeta,
                gain,
            } => write!(
                f,
                "unmodeled_resonance:freq_hz={freq_hz},zeta={zeta},gain={gain}"
            ),
            Self::InputSaturation { min, max } => {
                write!(f, "input_saturation:min={min},max={max}")
            }
            Self::SlewRateLimit { v_per_s } => write!(f, "slew_rate_limit:v_per_s={v_per_s}"),
            Self::SensorDrift {
                um_per_s,
                initial_um,
            } => write!(
                f,
                "sensor_drift:um_per_s={um_per_s},initial_um={initial_um}"
            ),
            Self::SensorNoise { rms, seed } => write!(f, "sensor_noise:rms={rms},seed={seed}"),
            Self::GainError { factor } => write!(f, "gain_error:factor={factor}"),
            Self::RateDependentHysteresis { rate_s } => {
                write!(f, "rate_dependent_hysteresis:rate_s={rate_s}")
            }
            Self::AsymmetricHysteresis {
                centre_v,
                quadratic,
                cubic,
            } => write!(
                f,
                "asymmetric_hysteresis:centre_v={centre_v},quadratic={quadratic},cubic={cubic}"
            ),
            Self::InitialHysteresisState { rest_v } => {
                write!(f, "initial_hysteresis_state:rest_v={rest_v}")
            }
            Self::StructuralMode {
                freq_hz,
                zeta,
                zero_freq_hz,
                zero_zeta,
            } => write!(
                f,
                "structural_mode:freq_hz={freq_hz},zeta={zeta},zero_freq_hz={zero_freq_hz},zero_zeta={zero_zeta}"
            ),
            Self::OutputAsymmetry {
                centre,
                quadratic,
                cubic,
            } => write!(
                f,
                "output_asymmetry:centre={centre},quadratic={quadratic},cubic={cubic}"
            ),
            Self::LogCreep {
                tau_min_s,
                tau_max_s,
                gains,
            } => write!(
                f,
                "log_creep:tau_min_s={tau_min_s},tau_max_s={tau_max_s},gains={}",
                Spaced(gains)
            ),
            Self::SensorNonlinearity {
                centre,
                quadratic,
                cubic,
            } => write!(
                f,
                "sensor_nonlinearity:centre={centre},quadratic={quadratic},cubic={cubic}"
            ),
            Self::CrossCoupling { channel, num, den } => write!(
                f,
                "cross_coupling:channel={channel},num={},den={}",
                Spaced(num),
                Spaced(den)
            ),
            Self::CrossCouplingStateSpace {
                channel,
                a,
                b,
                c,
                d,
            } => {
                write!(f, "cross_coupling_state_space:channel={channel},a=")?;
                for (i, row) in a.iter().enumerate() {
                    if i > 0 {
                        f.write_str("/")?;
                    }
                    write!(f, "{}", Spaced(row))?;
                }
                write!(f, ",b={},c={},d={d}", Spaced(b), Spaced(c))
            }
        }
    }
}
