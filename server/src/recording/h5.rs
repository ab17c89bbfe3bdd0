//! HDF5 recordings (`.h5`, `.hdf5`), the archive format of physics labs, through the
//! system's libhdf5:
//!
//! - the root group's attributes `format` ([`FORMAT`]), `sample_rate_hz` and `t0_s`
//!   (float64) carry the time base;
//! - one 1-D float64 dataset per column, named after it, with its unit as the text
//!   attribute `unit`; a time column, when asked for, comes first (unit `s`, values
//!   [`Recording::time_at_s`]).
//!
//! [`Writer`] fills fixed-length datasets a slice at a time, so a caller holding one
//! chunk of samples at a time writes in bounded memory; it also sets the text and
//! number attributes a run's export adds (docs/recording-h5.md). [`read`] takes the
//! columns a [`Mapping`] names: the time base from the root attributes when the file
//! has them, else as the mapping says; each unit from the dataset's `unit` attribute
//! when it has one, else the mapping's.

use std::path::Path;

use hdf5::types::VarLenUnicode;
use hdf5_metno as hdf5;
use thiserror::Error;

use super::{
    Column, Mapping, Recording, RecordingError, TimeBase, TimeError, WriteError, check_time_name,
    uniform_time_base,
};

/// The value of the root attribute `format`.
pub const FORMAT: &str = "piezolab.recording-h5/1";

/// An attribute's value.
#[derive(Debug, Clone, PartialEq)]
pub enum Attr {
    /// A UTF-8 string (variable length, as h5py writes `str`).
    Text(String),
    /// A float64 scalar.
    F64(f64),
    /// An int64 scalar.
    I64(i64),
}

/// An HDF5 recording being written: fixed-length float64 datasets, filled by
/// [`Writer::write_slice`].
pub struct Writer {
    file: hdf5::File,
    datasets: Vec<hdf5::Dataset>,
    len: usize,
}

impl std::fmt::Debug for Writer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Writer")
            .field("datasets", &self.datasets.len())
            .field("len", &self.len)
            .finish()
    }
}

fn h5_error(e: hdf5::Error) -> WriteError {
    WriteError::H5(e.to_string())
}

/// `name` as an HDF5 link name: not empty, no `/`, not `.`.
fn check_name(name: &str) -> Result<(), WriteError> {
    if name.is_empty() || name == "." || name.contains('/') || name.contains('\0') {
        return Err(WriteError::H5Name(name.to_owned()));
    }
    Ok(())
}

impl Writer {
    /// Creates (truncating) `path` with the time base and one dataset of `len` float64
    /// values per `(name, unit)` of `columns`, in order.
    pub fn create(
        path: &Path,
        sample_rate_hz: f64,
        t0_s: f64,
        columns: &[(&str, &str)],
        len: usize,
    ) -> Result<Self, WriteError> {
        for (name, _) in columns {
            check_name(name)?;
        }
        let file = hdf5::File::create(path).map_err(|e| WriteError::Io {
            path: path.to_owned(),
            source: std::io::Error::other(e.to_string()),
        })?;
        write_attr(&file, "format", &Attr::Text(FORMAT.to_owned()))?;
        write_attr(&file, "sample_rate_hz", &Attr::F64(sample_rate_hz))?;
        write_attr(&file, "t0_s", &Attr::F64(t0_s))?;
        let mut datasets = Vec::with_capacity(columns.len());
        for (name, unit) in columns {
            let ds = file
                .new_dataset::<f64>()
                .shape(len)
                .create(*name)
                .map_err(h5_error)?;
            write_attr(&ds, "unit", &Attr::Text((*unit).to_owned()))?;
            datasets.push(ds);
        }
        Ok(Self {
            file,
            datasets,
            len,
        })
    }

    /// Writes `values` into column `column` (0-based, in the order given to
    /// [`Writer::create`]) from sample `offset` on.
    pub fn write_slice(
        &self,
        column: usize,
        offset: usize,
        values: &[f64],
    ) -> Result<(), WriteError> {
        let ds = self
            .datasets
            .get(column)
            .ok_or_else(|| WriteError::H5(format!("no column {column}")))?;
        let end = offset
            .checked_add(values.len())
            .filter(|&end| end <= self.len)
            .ok_or_else(|| {
                WriteError::H5(format!(
                    "samples {offset}..{} do not fit in {}",
                    offset.saturating_add(values.len()),
                    self.len
                ))
            })?;
        ds.write_slice(values, offset..end).map_err(h5_error)
    }

    /// Sets attribute `name` of group `group` (`""`: the root), creating the group if
    /// it does not exist.
    pub fn set_attr(&self, group: &str, name: &str, value: &Attr) -> Result<(), WriteError> {
        if group.is_empty() {
            return write_attr(&self.file, name, value);
        }
        check_name(group)?;
        let g = match self.file.group(group) {
            Ok(g) => g,
            Err(_) => self.file.create_group(group).map_err(h5_error)?,
        };
        write_attr(&g, name, value)
    }

    /// Closes the file, reporting a failure to write it out.
    pub fn finish(self) -> Result<(), WriteError> {
        let Self { file, datasets, .. } = self;
        drop(datasets);
        file.flush().map_err(h5_error)?;
        file.close().map_err(h5_error)
    }
}

/// Writes attribute `name` of `loc`.
fn write_attr(loc: &hdf5::Location, name: &str, value: &Attr) -> Result<(), WriteError> {
    check_name(name)?;
    match value {
        Attr::Text(text) => {
            let text: VarLenUnicode = text
                .parse()
                .map_err(|e| WriteError::H5(format!("attribute `{name}`: {e}")))?;
            loc.new_attr::<VarLenUnicode>()
                .create(name)
                .and_then(|a| a.write_scalar(&text))
        }
        Attr::F64(v) => loc
            .new_attr::<f64>()
            .create(name)
            .and_then(|a| a.write_scalar(v)),
        Attr::I64(v) => loc
            .new_attr::<i64>()
            .create(name)
            .and_then(|a| a.write_scalar(v)),
    }
    .map_err(h5_error)
}

/// Writes `recording` as an HDF5 file to `path`: `time_column` first, if given, then
/// one dataset per column.
pub fn write_file(
    recording: &Recording,
    path: &Path,
    time_column: Option<&str>,
) -> Result<(), WriteError> {
    check_time_name(recording, time_column)?;
    let mut columns: Vec<(&str, &str)> = Vec::with_capacity(recording.columns().len() + 1);
    if let Some(name) = time_column {
        columns.push((name, "s"));
    }
    columns.extend(recording.columns().iter().map(|c| (c.name(), c.unit())));
    let writer = Writer::create(
        path,
        recording.sample_rate_hz(),
        recording.t0_s(),
        &columns,
        recording.len(),
    )?;
    let mut index = 0;
    if time_column.is_some() {
        writer.write_slice(0, 0, &recording.time_s())?;
        index = 1;
    }
    for (i, column) in recording.columns().iter().enumerate() {
        writer.write_slice(index + i, 0, column.values())?;
    }
    writer.finish()
}

/// Why an HDF5 file is not a valid recording.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum H5Error {
    /// libhdf5 could not open the file (not HDF5, or damaged).
    #[error("not a readable HDF5 file: {0}")]
    Open(String),
    /// No dataset of the mapped name.
    #[error("dataset `{name}` for the {role}: not in the file (datasets: {})", available.join(", "))]
    MissingDataset {
        /// `time`, `input` or `output`.
        role: &'static str,
        /// The name the mapping asks for.
        name: String,
        /// The datasets of the root group.
        available: Vec<String>,
    },
    /// A dataset that is not a 1-D numeric vector, or could not be read.
    #[error("dataset `{name}`: {message} (allowed: a 1-D numeric dataset)")]
    Dataset {
        /// The dataset.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// An attribute of the wrong type.
    #[error("attribute `{name}`: {message}")]
    Attribute {
        /// The attribute (`dataset.unit`, or a root attribute's name).
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A time that is not greater than the one before.
    #[error(
        "dataset `{name}`, element {index}: time {value} is not greater than the previous {previous} (allowed: increasing time)"
    )]
    NotIncreasing {
        /// The time dataset.
        name: String,
        /// 0-based element.
        index: usize,
        /// Its time.
        value: f64,
        /// The time of the element before.
        previous: f64,
    },
    /// A time step that differs from the median step by more than 1 %.
    #[error(
        "dataset `{name}`, element {index}: time step {step} differs from the median step {median} by more than 1 % (allowed: uniform sampling; missing samples make a gap)"
    )]
    NonUniform {
        /// The time dataset.
        name: String,
        /// 0-based element ending the step.
        index: usize,
        /// The step, in the dataset's unit.
        step: f64,
        /// The median step.
        median: f64,
    },
    /// The content does not make a valid recording.
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

/// The values of 1-D dataset `name` of `file`.
fn vector(file: &hdf5::File, role: &'static str, name: &str) -> Result<Vec<f64>, H5Error> {
    let ds = file.dataset(name).map_err(|_| H5Error::MissingDataset {
        role,
        name: name.to_owned(),
        available: file.member_names().unwrap_or_default(),
    })?;
    if ds.ndim() != 1 {
        return Err(H5Error::Dataset {
            name: name.to_owned(),
            message: format!("shape {:?}", ds.shape()),
        });
    }
    ds.read_raw::<f64>().map_err(|e| H5Error::Dataset {
        name: name.to_owned(),
        message: e.to_string(),
    })
}

/// The text attribute `unit` of dataset `name`, if it has one.
fn unit_of(file: &hdf5::File, name: &str) -> Result<Option<String>, H5Error> {
    let Ok(attr) = file.dataset(name).and_then(|ds| ds.attr("unit")) else {
        return Ok(None);
    };
    attr.read_scalar::<VarLenUnicode>()
        .map(|u| Some(u.as_str().to_owned()))
        .map_err(|e| H5Error::Attribute {
            name: format!("{name}.unit"),
            message: format!("{e} (allowed: a variable-length UTF-8 string)"),
        })
}

/// The float64 root attribute `name`, if the file has it.
fn root_f64(file: &hdf5::File, name: &str) -> Result<Option<f64>, H5Error> {
    let Ok(attr) = file.attr(name) else {
        return Ok(None);
    };
    attr.read_scalar::<f64>()
        .map(Some)
        .map_err(|e| H5Error::Attribute {
            name: name.to_owned(),
            message: format!("{e} (allowed: a float64 scalar)"),
        })
}

/// `(sample_rate_hz, t0_s)`: the root attributes when both are there, else the
/// mapping's time base.
fn time_base(file: &hdf5::File, mapping: &Mapping) -> Result<(f64, f64), H5Error> {
    if let (Some(fs), Some(t0)) = (root_f64(file, "sample_rate_hz")?, root_f64(file, "t0_s")?) {
        return Ok((fs, t0));
    }
    match &mapping.time {
        TimeBase::SampleRate {
            sample_rate_hz,
            t0_s,
        } => Ok((*sample_rate_hz, *t0_s)),
        TimeBase::Column { name, unit } => {
            let t = vector(file, "time", name)?;
            uniform_time_base(&t, *unit).map_err(|e| match e {
                TimeError::NotIncreasing {
                    index,
                    previous,
                    value,
                } => H5Error::NotIncreasing {
                    name: name.clone(),
                    index,
                    value,
                    previous,
                },
                TimeError::NonUniform {
                    index,
                    step,
                    median,
                } => H5Error::NonUniform {
                    name: name.clone(),
                    index,
                    step,
                    median,
                },
            })
        }
    }
}

/// Reads the recording in HDF5 file `path`: the datasets `mapping` names, input then
/// output.
pub fn read(path: &Path, mapping: &Mapping) -> Result<Recording, H5Error> {
    let file = hdf5::File::open(path).map_err(|e| H5Error::Open(e.to_string()))?;
    let (sample_rate_hz, t0_s) = time_base(&file, mapping)?;
    let mut columns = Vec::with_capacity(2);
    let specs = std::iter::once(("input", &mapping.input))
        .chain(mapping.output.as_ref().map(|o| ("output", o)));
    for (role, spec) in specs {
        let values = vector(&file, role, &spec.name)?;
        let unit = unit_of(&file, &spec.name)?.unwrap_or_else(|| spec.unit.clone());
        columns.push(Column::new(&spec.name, unit, values));
    }
    Ok(Recording::new(sample_rate_hz, t0_s, columns)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recording() -> Recording {
        // Values whose shortest decimals are long: a round trip must keep every bit.
        let u: Vec<f64> = (0..1000).map(|k| (k as f64 * 0.1).sin() / 3.0).collect();
        let y: Vec<f64> = u.iter().map(|v| v * 7.0 + 1e-300).collect();
        Recording::new(
            5000.0,
            0.25,
            vec![Column::new("u", "V", u), Column::new("y", "nm", y)],
        )
        .unwrap()
    }

    #[test]
    fn a_recording_reads_back_with_every_bit_and_its_units() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.h5");
        let rec = recording();
        write_file(&rec, &path, Some("t")).unwrap();
        // The mapping's units are overridden by the file's, its time column by the
        // file's time base.
        let mapping = Mapping::time_column("t", "u", "y").with_units("mV", "um");
        let back = read(&path, &mapping).unwrap();
        assert_eq!(back, rec);
        let file = hdf5::File::open(&path).unwrap();
        assert_eq!(
            file.dataset("t").unwrap().read_raw::<f64>().unwrap(),
            rec.time_s()
        );
        assert_eq!(unit_of(&file, "t").unwrap().as_deref(), Some("s"));
    }

    #[test]
    fn a_file_without_a_time_base_takes_the_mappings() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.h5");
        let rec = recording();
        write_file(&rec, &path, Some("time")).unwrap();
        {
            let file = hdf5::File::open_rw(&path).unwrap();
            file.delete_attr("t0_s").unwrap();
        }
        let back = read(&path, &Mapping::time_column("time", "u", "y")).unwrap();
        assert!((back.sample_rate_hz() - 5000.0).abs() < 1e-6);
        assert!((back.t0_s() - 0.25).abs() < 1e-12);
        let back = read(&path, &Mapping::sample_rate(100.0, "u", "y")).unwrap();
        assert_eq!((back.sample_rate_hz(), back.t0_s()), (100.0, 0.0));
    }

    #[test]
    fn bad_files_and_names_are_errors_that_say_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.h5");
        std::fs::write(&path, b"t,u,y\n0,1,2\n").unwrap();
        let e = read(&path, &Mapping::time_column("t", "u", "y")).unwrap_err();
        assert!(matches!(e, H5Error::Open(_)), "{e}");
        write_file(&recording(), &path, None).unwrap();
        let e = read(&path, &Mapping::time_column("t", "u", "z")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "dataset `z` for the output: not in the file (datasets: u, y)"
        );
        let rec = Recording::new(1.0, 0.0, vec![Column::new("a/b", "V", vec![0.0, 1.0])]).unwrap();
        let e = write_file(&rec, &path, None).unwrap_err();
        assert!(matches!(e, WriteError::H5Name(ref n) if n == "a/b"), "{e}");
        let e = write_file(&recording(), &path, Some("u")).unwrap_err();
        assert!(matches!(e, WriteError::TimeName(_)), "{e}");
    }

    #[test]
    fn a_slice_past_the_end_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let w = Writer::create(&dir.path().join("w.h5"), 1.0, 0.0, &[("x", "V")], 3).unwrap();
        w.write_slice(0, 1, &[1.0, 2.0]).unwrap();
        assert!(w.write_slice(0, 2, &[1.0, 2.0]).is_err());
        assert!(w.write_slice(1, 0, &[1.0]).is_err());
        w.finish().unwrap();
    }

    #[test]
    fn long_text_attributes_and_groups_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.h5");
        let w = Writer::create(&path, 1.0, 0.0, &[("x", "V")], 2).unwrap();
        w.write_slice(0, 0, &[1.0, 2.0]).unwrap();
        // Past the 64 KiB of an attribute stored in its object header.
        let long = "é".repeat(100_000);
        w.set_attr("", "model", &Attr::Text(long.clone())).unwrap();
        w.set_attr("metrics", "rmse_um", &Attr::F64(0.125)).unwrap();
        w.set_attr("metrics", "missed_deadlines", &Attr::I64(3))
            .unwrap();
        w.finish().unwrap();
        let file = hdf5::File::open(&path).unwrap();
        let text: VarLenUnicode = file.attr("model").unwrap().read_scalar().unwrap();
        assert_eq!(text.as_str(), long);
        let m = file.group("metrics").unwrap();
        assert_eq!(
            m.attr("rmse_um").unwrap().read_scalar::<f64>().unwrap(),
            0.125
        );
        assert_eq!(
            m.attr("missed_deadlines")
                .unwrap()
                .read_scalar::<i64>()
                .unwrap(),
            3
        );
    }
}
