//! MATLAB `.mat` recordings (level 5, as `save` writes by default from MATLAB 7 on):
//! numeric vectors found by variable name.
//!
//! Reading uses the `matfile` crate: compressed or not, either byte order, and
//! variables of other types (char, struct, cell, sparse) are skipped. A variable may
//! be double, single or integer, a row or a column vector; values become `f64`.
//! `matfile` 0.5 rejects any file holding an `int32` array (it takes the int32 class
//! for uint32); such a file is read with `mat5` instead, which does not skip other
//! types, so it must hold numeric variables only. Not readable: v7.3 files (HDF5
//! containers, `save -v7.3`), reported as [`MatError::V73`].
//!
//! # A cap on compressed elements
//! A compressed element (zlib, `miCOMPRESSED`) can inflate a thousand times over, so
//! a small crafted file could make `matfile` allocate gigabytes (a zip bomb). Before
//! either crate sees the file, every top-level element is inflated once, into nothing,
//! through a bounded reader: a file whose compressed elements together inflate to more
//! than [`MAX_INFLATED_BYTES`] (1 GiB, 45 M samples of three double columns, two and a
//! half hours at 5 kHz), or that holds more than [`MAX_ELEMENTS`] top-level elements,
//! is refused with [`MatError::Inflated`] or [`MatError::TooManyElements`]. A stream
//! that is not valid zlib is left to `matfile` to report.
//!
//! Writing uses the `mat5` crate: one double column vector (N×1) per column, named
//! after the column, each zlib-compressed as MATLAB does; MATLAB 7 and later, Octave
//! and SciPy read it.

use std::path::Path;

use matfile::NumericData;
use thiserror::Error;

use super::{
    Column, Mapping, Recording, RecordingError, TimeBase, TimeError, WriteError, check_time_name,
    uniform_time_base,
};

/// Most bytes the compressed elements of one file may inflate to, all together (1 GiB).
pub const MAX_INFLATED_BYTES: u64 = 1 << 30;

/// Most top-level data elements (variables) one file may hold.
pub const MAX_ELEMENTS: usize = 4096;

/// Why MAT content is not a valid recording.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MatError {
    /// A v7.3 file (HDF5), which is a different container.
    #[error(
        "a MATLAB v7.3 (HDF5) file is not supported (allowed: level 5 files; in MATLAB save with -v7)"
    )]
    V73,
    /// Not a readable level-5 file.
    #[error("not a readable MATLAB level-5 MAT-file: {0}")]
    Parse(String),
    /// No numeric variable of the mapped name.
    #[error("no numeric variable `{name}` for the {role} (numeric variables: {})", available.join(", "))]
    MissingVariable {
        /// `time`, `input` or `output`.
        role: &'static str,
        /// The name the mapping asks for.
        name: String,
        /// The file's numeric variables.
        available: Vec<String>,
    },
    /// A complex array.
    #[error("variable `{0}`: complex values are not allowed (allowed: real)")]
    Complex(String),
    /// An array that is not a vector.
    #[error(
        "variable `{name}`: size {} is not allowed (allowed: a 1×N or N×1 vector)",
        size.iter().map(ToString::to_string).collect::<Vec<_>>().join("×")
    )]
    NotVector {
        /// The variable.
        name: String,
        /// Its dimensions.
        size: Vec<usize>,
    },
    /// Fewer than two samples.
    #[error("variable `{name}`: {len} samples are not allowed (allowed: 2 or more)")]
    TooFewSamples {
        /// The variable.
        name: String,
        /// Its number of elements.
        len: usize,
    },
    /// Variables of different lengths.
    #[error(
        "variable `{name}`: {len} samples, but `{first}` has {expected} (allowed: equal lengths)"
    )]
    LengthMismatch {
        /// The variable.
        name: String,
        /// Its number of elements.
        len: usize,
        /// The variable it is compared with.
        first: String,
        /// That variable's number of elements.
        expected: usize,
    },
    /// NaN or an infinite value.
    #[error(
        "variable `{name}`, element {element}: {value} is not allowed (allowed: finite numbers)"
    )]
    NonFinite {
        /// The variable.
        name: String,
        /// 1-based element, as MATLAB counts.
        element: usize,
        /// The value.
        value: f64,
    },
    /// Time that does not increase.
    #[error(
        "variable `{name}`, element {element}: time {value} is not greater than the previous {previous} (allowed: increasing time)"
    )]
    NotIncreasing {
        /// The time variable.
        name: String,
        /// 1-based element.
        element: usize,
        /// Its time.
        value: f64,
        /// The time of the element before.
        previous: f64,
    },
    /// A time step that differs from the median step by more than 1 %.
    #[error(
        "variable `{name}`, element {element}: time step {step} differs from the median step {median} by more than 1 % (allowed: uniform sampling; missing samples make a gap)"
    )]
    NonUniform {
        /// The time variable.
        name: String,
        /// 1-based element ending the step.
        element: usize,
        /// The step, in the variable's unit.
        step: f64,
        /// The median step.
        median: f64,
    },
    /// Compressed elements that inflate to more than the limit (a zip bomb, or far
    /// more data than a recording holds).
    #[error(
        "data element {element}: compressed data inflating beyond {limit} bytes (allowed: at most {limit} bytes inflated, all compressed elements together)"
    )]
    Inflated {
        /// 1-based top-level element at which the inflated total passes the limit.
        element: usize,
        /// The limit, bytes ([`MAX_INFLATED_BYTES`]).
        limit: u64,
    },
    /// More top-level data elements than a recording could need.
    #[error("more than {limit} data elements (allowed: at most {limit} variables)")]
    TooManyElements {
        /// The limit ([`MAX_ELEMENTS`]).
        limit: usize,
    },
    /// The variables do not make a valid recording (e.g. input and output are one variable).
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

/// A numeric variable of the file: name, dimensions, and its values as `f64` (`None`
/// when complex), column-major.
struct Variable {
    name: String,
    size: Vec<usize>,
    real: Option<Vec<f64>>,
}

/// Parses the file into its numeric variables.
///
/// `matfile` reads first; a file it rejects is tried with `mat5`, which reads the
/// int32 arrays `matfile` 0.5 cannot (but fails on any char, struct or cell variable).
/// Both crates' arithmetic on crafted sizes can overflow, so a panic inside them is
/// turned into an error rather than taking the caller down.
fn parse(bytes: &[u8]) -> Result<Vec<Variable>, MatError> {
    if bytes.starts_with(b"MATLAB 7.3 MAT-file") {
        return Err(MatError::V73);
    }
    if bytes.len() < 128 {
        return Err(MatError::Parse(format!(
            "{} bytes are shorter than the 128-byte header",
            bytes.len()
        )));
    }
    check_elements(bytes)?;
    let first = match std::panic::catch_unwind(|| matfile::MatFile::parse(bytes)) {
        Ok(Ok(file)) => {
            return Ok(file
                .arrays()
                .iter()
                .map(|a| Variable {
                    name: a.name().to_owned(),
                    size: a.size().clone(),
                    real: real_f64(a.data()),
                })
                .collect());
        }
        Ok(Err(e)) => e.to_string(),
        Err(_) => "malformed data element".to_owned(),
    };
    match std::panic::catch_unwind(|| mat5::MatFile::read_bytes(bytes)) {
        Ok(Ok(file)) => file
            .arrays
            .into_iter()
            .filter_map(|a| match a.matrix {
                mat5::Matrix::Dense(d) => Some((a.name, d)),
                mat5::Matrix::Sparse(_) => None,
            })
            .map(|(name, d)| {
                let real = d.values.to_f64();
                if d.rows.checked_mul(d.cols) == Some(real.len()) {
                    Ok(Variable {
                        name,
                        size: vec![d.rows, d.cols],
                        real: Some(real),
                    })
                } else {
                    Err(MatError::Parse(format!(
                        "variable `{name}`: {} values for size {}×{}",
                        real.len(),
                        d.rows,
                        d.cols
                    )))
                }
            })
            .collect(),
        _ => Err(MatError::Parse(first)),
    }
}

/// Walks the top-level data elements (8-byte tag: type, byte count; uncompressed ones
/// padded to 8 bytes) and checks that they end where the file does: `matfile` stops
/// quietly at a cut-off element, which would make a truncated file look whole. Also
/// applies [`MAX_ELEMENTS`] and [`MAX_INFLATED_BYTES`].
fn check_elements(bytes: &[u8]) -> Result<(), MatError> {
    check_elements_within(bytes, MAX_INFLATED_BYTES, MAX_ELEMENTS)
}

/// [`check_elements`] with the limits as parameters (the tests use small ones).
fn check_elements_within(
    bytes: &[u8],
    max_inflated: u64,
    max_elements: usize,
) -> Result<(), MatError> {
    const MI_COMPRESSED: u32 = 15;
    let little_endian = match bytes.get(126..128) {
        Some(b"IM") => true,
        Some(b"MI") => false,
        _ => {
            return Err(MatError::Parse(
                "no byte-order mark at bytes 126-127 (allowed: IM or MI)".to_owned(),
            ));
        }
    };
    let word = |at: usize| -> Option<u32> {
        let b: [u8; 4] = bytes.get(at..at + 4)?.try_into().ok()?;
        Some(if little_endian {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    };
    let mut at = 128usize;
    let mut element = 1;
    let mut inflated = 0u64;
    while at < bytes.len() {
        if element > max_elements {
            return Err(MatError::TooManyElements {
                limit: max_elements,
            });
        }
        let (Some(data_type), Some(size)) = (word(at), word(at + 4)) else {
            return Err(MatError::Parse(format!(
                "data element {element} is cut off in its tag (truncated file)"
            )));
        };
        let end = at.saturating_add(8).saturating_add(size as usize);
        if end > bytes.len() {
            return Err(MatError::Parse(format!(
                "data element {element} claims {size} bytes, {} remain (truncated file)",
                bytes.len() - at - 8
            )));
        }
        at = if data_type == MI_COMPRESSED {
            inflated += inflated_size(&bytes[at + 8..end], max_inflated - inflated);
            if inflated > max_inflated {
                return Err(MatError::Inflated {
                    element,
                    limit: max_inflated,
                });
            }
            end
        } else {
            end.next_multiple_of(8)
        };
        element += 1;
    }
    Ok(())
}

/// How many bytes the zlib stream `compressed` inflates to, reading at most
/// `allowed + 1` of them (so more than `allowed` means "too many"). A corrupt stream
/// counts what inflated before the damage.
fn inflated_size(compressed: &[u8], allowed: u64) -> u64 {
    use std::io::Read;
    let mut inflate = flate2::read::ZlibDecoder::new(compressed).take(allowed.saturating_add(1));
    let mut sink = [0u8; 1 << 14];
    let mut total = 0u64;
    loop {
        match inflate.read(&mut sink) {
            Ok(0) | Err(_) => return total,
            Ok(n) => total += n as u64,
        }
    }
}

/// The real values of a numeric array, widened to `f64`.
fn real_f64(data: &NumericData) -> Option<Vec<f64>> {
    fn widen<T: Copy + Into<f64>>(real: &[T], imag: &Option<Vec<T>>) -> Option<Vec<f64>> {
        match imag {
            Some(_) => None,
            None => Some(real.iter().map(|&x| x.into()).collect()),
        }
    }
    // 64-bit integers have no lossless `Into<f64>`; they round to the nearest double,
    // as MATLAB's double() does.
    fn widen64<T: Copy>(real: &[T], imag: &Option<Vec<T>>, f: fn(T) -> f64) -> Option<Vec<f64>> {
        match imag {
            Some(_) => None,
            None => Some(real.iter().map(|&x| f(x)).collect()),
        }
    }
    match data {
        NumericData::Int8 { real, imag } => widen(real, imag),
        NumericData::UInt8 { real, imag } => widen(real, imag),
        NumericData::Int16 { real, imag } => widen(real, imag),
        NumericData::UInt16 { real, imag } => widen(real, imag),
        NumericData::Int32 { real, imag } => widen(real, imag),
        NumericData::UInt32 { real, imag } => widen(real, imag),
        NumericData::Int64 { real, imag } => widen64(real, imag, |x| x as f64),
        NumericData::UInt64 { real, imag } => widen64(real, imag, |x| x as f64),
        NumericData::Single { real, imag } => widen(real, imag),
        NumericData::Double { real, imag } => widen(real, imag),
    }
}

/// The values of the vector variable `name`, checked for shape, length and finiteness.
fn vector(file: &[Variable], role: &'static str, name: &str) -> Result<Vec<f64>, MatError> {
    let array = file
        .iter()
        .find(|v| v.name == name)
        .ok_or_else(|| MatError::MissingVariable {
            role,
            name: name.to_owned(),
            available: file.iter().map(|v| v.name.clone()).collect(),
        })?;
    let size = &array.size;
    let non_singleton = size.iter().filter(|&&d| d != 1).count();
    if size.len() != 2 || non_singleton > 1 {
        return Err(MatError::NotVector {
            name: name.to_owned(),
            size: size.clone(),
        });
    }
    let values = array
        .real
        .clone()
        .ok_or_else(|| MatError::Complex(name.to_owned()))?;
    if values.len() < 2 {
        return Err(MatError::TooFewSamples {
            name: name.to_owned(),
            len: values.len(),
        });
    }
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        return Err(MatError::NonFinite {
            name: name.to_owned(),
            element: k + 1,
            value: values[k],
        });
    }
    Ok(values)
}

/// Reads a recording from MAT level-5 bytes: the variables `mapping` names, input then
/// output.
pub fn read(bytes: &[u8], mapping: &Mapping) -> Result<Recording, MatError> {
    let file = parse(bytes)?;
    let input = vector(&file, "input", &mapping.input.name)?;
    let output = match &mapping.output {
        Some(o) => Some((o, vector(&file, "output", &o.name)?)),
        None => None,
    };
    let mut lengths = vec![(&mapping.input.name, input.len())];
    let (sample_rate_hz, t0_s) = match &mapping.time {
        TimeBase::SampleRate {
            sample_rate_hz,
            t0_s,
        } => (*sample_rate_hz, *t0_s),
        TimeBase::Column { name, unit } => {
            let t = vector(&file, "time", name)?;
            lengths.insert(0, (name, t.len()));
            uniform_time_base(&t, *unit).map_err(|e| match e {
                TimeError::NotIncreasing {
                    index,
                    previous,
                    value,
                } => MatError::NotIncreasing {
                    name: name.clone(),
                    element: index + 1,
                    value,
                    previous,
                },
                TimeError::NonUniform {
                    index,
                    step,
                    median,
                } => MatError::NonUniform {
                    name: name.clone(),
                    element: index + 1,
                    step,
                    median,
                },
            })?
        }
    };
    if let Some((o, v)) = &output {
        lengths.push((&o.name, v.len()));
    }
    let (first, expected) = lengths[0];
    if let Some(&(name, len)) = lengths.iter().find(|(_, len)| *len != expected) {
        return Err(MatError::LengthMismatch {
            name: name.clone(),
            len,
            first: first.clone(),
            expected,
        });
    }
    Ok(Recording::new(
        sample_rate_hz,
        t0_s,
        std::iter::once(Column::new(&mapping.input.name, &mapping.input.unit, input))
            .chain(output.map(|(o, v)| Column::new(&o.name, &o.unit, v)))
            .collect(),
    )?)
}

/// Whether MATLAB accepts `name` as a variable name.
fn is_matlab_name(name: &str) -> bool {
    let mut chars = name.chars();
    name.len() <= 63
        && chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Encodes `recording` as MAT level-5 bytes: `time_column` first, if given (values
/// [`Recording::time_at_s`]), then one double N×1 vector per column.
pub fn write_bytes(
    recording: &Recording,
    time_column: Option<&str>,
) -> Result<Vec<u8>, WriteError> {
    check_time_name(recording, time_column)?;
    let mut arrays = Vec::with_capacity(recording.columns().len() + 1);
    let vector = |name: &str, values: Vec<f64>| -> Result<mat5::NamedArray, WriteError> {
        if !is_matlab_name(name) {
            return Err(WriteError::MatName(name.to_owned()));
        }
        Ok(mat5::NamedArray {
            name: name.to_owned(),
            matrix: mat5::Matrix::Dense(mat5::DenseMatrix {
                rows: values.len(),
                cols: 1,
                values: mat5::Values::F64(values),
            }),
        })
    };
    if let Some(name) = time_column {
        arrays.push(vector(name, recording.time_s())?);
    }
    for column in recording.columns() {
        arrays.push(vector(column.name(), column.values().to_vec())?);
    }
    let file = mat5::MatFile {
        header_text: "MATLAB 5.0 MAT-file, Platform: piezolab".to_owned(),
        arrays,
    };
    file.write_bytes()
        .map_err(|e| WriteError::Mat(e.to_string()))
}

/// Writes `recording` as a MAT level-5 file to `path` (see [`write_bytes`]).
pub fn write_file(
    recording: &Recording,
    path: &Path,
    time_column: Option<&str>,
) -> Result<(), WriteError> {
    let bytes = write_bytes(recording, time_column)?;
    std::fs::write(path, bytes).map_err(|source| WriteError::Io {
        path: path.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::io::Write;

    /// A level-5 header (little-endian) followed by one miCOMPRESSED element per entry,
    /// each inflating to that many zero bytes.
    fn file_of_compressed_zeros(inflated: &[usize]) -> Vec<u8> {
        let mut bytes = vec![b' '; 128];
        bytes[..19].copy_from_slice(b"MATLAB 5.0 MAT-file");
        bytes[124..126].copy_from_slice(&0x0100u16.to_le_bytes());
        bytes[126..128].copy_from_slice(b"IM");
        for &n in inflated {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
            z.write_all(&vec![0u8; n]).expect("in memory");
            let z = z.finish().expect("in memory");
            bytes.extend_from_slice(&15u32.to_le_bytes());
            bytes.extend_from_slice(&(z.len() as u32).to_le_bytes());
            bytes.extend_from_slice(&z);
        }
        bytes
    }

    #[test]
    fn a_small_element_inflating_beyond_the_limit_is_refused_by_name() {
        // 4 MiB of zeros compress to about 4 KiB.
        let bytes = file_of_compressed_zeros(&[1000, 4 << 20]);
        assert!(bytes.len() < 8 << 10, "{} bytes", bytes.len());
        let e = check_elements_within(&bytes, 1 << 20, MAX_ELEMENTS).unwrap_err();
        assert_eq!(
            e,
            MatError::Inflated {
                element: 2,
                limit: 1 << 20
            }
        );
        assert_eq!(
            e.to_string(),
            "data element 2: compressed data inflating beyond 1048576 bytes (allowed: at most \
             1048576 bytes inflated, all compressed elements together)"
        );
        // Within the real limit the same file passes this check (and fails later, as it
        // holds no arrays).
        assert_eq!(check_elements(&bytes), Ok(()));
    }

    #[test]
    fn too_many_elements_are_refused() {
        let bytes = file_of_compressed_zeros(&[8; 5]);
        assert_eq!(check_elements_within(&bytes, 1 << 20, 5), Ok(()));
        let e = check_elements_within(&bytes, 1 << 20, 4).unwrap_err();
        assert_eq!(e, MatError::TooManyElements { limit: 4 });
        assert_eq!(
            e.to_string(),
            "more than 4 data elements (allowed: at most 4 variables)"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The limit is on the sum, refused at the element that passes it.
        #[test]
        fn the_cap_is_exact_on_the_inflated_total(
            sizes in prop::collection::vec(0usize..3000, 1..5),
            limit in 0u64..8000,
        ) {
            let bytes = file_of_compressed_zeros(&sizes);
            let mut total = 0u64;
            let passing = sizes.iter().position(|&n| {
                total += n as u64;
                total > limit
            });
            match (check_elements_within(&bytes, limit, MAX_ELEMENTS), passing) {
                (Ok(()), None) => {}
                (Err(MatError::Inflated { element, limit: l }), Some(i)) => {
                    prop_assert_eq!(element, i + 1);
                    prop_assert_eq!(l, limit);
                }
                (other, expected) => prop_assert!(false, "{:?} for {:?}", other, expected),
            }
        }
    }
}
