//! Linux DAQ cards through libcomedi, loaded at run time: [`ComediBackend`].
//!
//! The program builds and runs without the library: `libcomedi.so.0` is opened with
//! `libloading` only when a comedi backend is opened, and its absence is a clear
//! [`BackendError::Unavailable`]. Each tick is one `comedi_data_read` of the sensor
//! channel (scaled by `comedi_to_phys` and the sensor's gain) and one
//! `comedi_data_write` of the command (by `comedi_from_phys`), software-timed by the
//! loop's clock.
//!
//! This is the only module with `unsafe` code: the foreign calls, each with a
//! `SAFETY` comment.
#![allow(unsafe_code)]

use std::ffi::{CString, c_char, c_double, c_int, c_uint, c_void};

use libloading::Library;

use crate::backend::{Backend, BackendError, Fault};

/// The library's file name (Debian/Ubuntu package `libcomedi0`).
pub const LIBCOMEDI: &str = "libcomedi.so.0";

/// `AREF_GROUND` of comedilib: single-ended, referenced to ground.
const AREF_GROUND: c_uint = 0;

/// `ERANGE`: the code `read` reports when the ADC sits at a rail (`comedi_to_phys` gives NaN).
const ERANGE: i32 = 34;

/// `EIO`: the code reported when comedilib fails and `comedi_errno` gives nothing.
const EIO: i32 = 5;

/// comedilib's `comedi_range`: one range of a channel, in physical units.
#[repr(C)]
struct ComediRange {
    min: c_double,
    max: c_double,
    unit: c_uint,
}

type OpenFn = unsafe extern "C" fn(*const c_char) -> *mut c_void;
type CloseFn = unsafe extern "C" fn(*mut c_void) -> c_int;
type DataReadFn =
    unsafe extern "C" fn(*mut c_void, c_uint, c_uint, c_uint, c_uint, *mut c_uint) -> c_int;
type DataWriteFn =
    unsafe extern "C" fn(*mut c_void, c_uint, c_uint, c_uint, c_uint, c_uint) -> c_int;
type MaxdataFn = unsafe extern "C" fn(*mut c_void, c_uint, c_uint) -> c_uint;
type GetRangeFn = unsafe extern "C" fn(*mut c_void, c_uint, c_uint, c_uint) -> *const ComediRange;
type ToPhysFn = unsafe extern "C" fn(c_uint, *const ComediRange, c_uint) -> c_double;
type FromPhysFn = unsafe extern "C" fn(c_double, *const ComediRange, c_uint) -> c_uint;
type ErrnoFn = unsafe extern "C" fn() -> c_int;

/// The comedilib functions the backend uses, resolved once.
struct Api {
    open: OpenFn,
    close: CloseFn,
    data_read: DataReadFn,
    data_write: DataWriteFn,
    get_maxdata: MaxdataFn,
    get_range: GetRangeFn,
    to_phys: ToPhysFn,
    from_phys: FromPhysFn,
    errno: ErrnoFn,
}

/// One channel of a subdevice and the index of its range (`comedi_info` lists them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ComediChannel {
    /// Subdevice index (e.g. 0 for the analog input of most cards, 1 for the output).
    pub subdevice: u32,
    /// Channel within the subdevice.
    pub channel: u32,
    /// Range index of the channel.
    pub range: u32,
}

/// Which channels the stage is on and how the sensor's volts map to the output unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComediConfig {
    /// The sensor's analog input.
    pub ai: ComediChannel,
    /// The amplifier's analog output (commands are written in volts).
    pub ao: ComediChannel,
    /// Output unit per input volt of the sensor (e.g. 10 um/V), finite and ≠ 0.
    pub y_per_v: f64,
    /// Output unit at 0 V of the sensor, finite.
    pub y_offset: f64,
}

/// A DAQ card driven through comedilib, one read and one write per tick.
pub struct ComediBackend {
    api: Api,
    device: *mut c_void,
    path: String,
    config: ComediConfig,
    ai_range: *const ComediRange,
    ao_range: *const ComediRange,
    ai_maxdata: c_uint,
    ao_maxdata: c_uint,
    /// Kept loaded for as long as the functions in `api` are used; dropped last.
    _library: Library,
}

// SAFETY: the comedi handle and the range pointers belong to this backend alone and
// are used only through `&mut self` (or in `drop`), so moving the backend to the loop
// thread hands the device over whole; comedilib keeps no thread-local state for a
// handle.
unsafe impl Send for ComediBackend {}

impl std::fmt::Debug for ComediBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ComediBackend")
            .field("path", &self.path)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

fn missing(library: &str, detail: impl std::fmt::Display) -> BackendError {
    BackendError::Unavailable(format!(
        "{library} not found: install libcomedi0 (Debian/Ubuntu: `apt install libcomedi0`) \
         and load the card's comedi driver ({detail})"
    ))
}

impl Api {
    fn load(library: &str) -> Result<(Library, Self), BackendError> {
        // SAFETY: loading libcomedi runs its initialisers, which only set up the
        // library's own state; no other code of this process depends on them.
        let lib = unsafe { Library::new(library) }.map_err(|e| missing(library, e))?;
        macro_rules! sym {
            ($name:literal) => {
                // SAFETY: the type given is comedilib's prototype of this function
                // (comedilib.h), and the pointer is used only while `lib` is loaded:
                // both live in the same `ComediBackend`.
                *unsafe { lib.get(concat!($name, "\0").as_bytes()) }
                    .map_err(|e| missing(library, format!("symbol {}: {e}", $name)))?
            };
        }
        let api = Api {
            open: sym!("comedi_open"),
            close: sym!("comedi_close"),
            data_read: sym!("comedi_data_read"),
            data_write: sym!("comedi_data_write"),
            get_maxdata: sym!("comedi_get_maxdata"),
            get_range: sym!("comedi_get_range"),
            to_phys: sym!("comedi_to_phys"),
            from_phys: sym!("comedi_from_phys"),
            errno: sym!("comedi_errno"),
        };
        Ok((lib, api))
    }
}

impl ComediBackend {
    /// Opens `device` (e.g. `/dev/comedi0`) through the system's libcomedi.
    pub fn open(device: &str, config: ComediConfig) -> Result<Self, BackendError> {
        Self::open_with(LIBCOMEDI, device, config)
    }

    /// As [`ComediBackend::open`], with the library's file name or path given.
    pub fn open_with(
        library: &str,
        device: &str,
        config: ComediConfig,
    ) -> Result<Self, BackendError> {
        if !(config.y_per_v.is_finite() && config.y_per_v != 0.0) {
            return Err(BackendError::Config {
                field: "y_per_v",
                message: format!(
                    "{} is not allowed (allowed: finite and != 0)",
                    config.y_per_v
                ),
            });
        }
        if !config.y_offset.is_finite() {
            return Err(BackendError::Config {
                field: "y_offset",
                message: format!("{} is not allowed (allowed: finite)", config.y_offset),
            });
        }
        let path = CString::new(device).map_err(|_| BackendError::Config {
            field: "device",
            message: format!("{device:?} is not allowed (allowed: a path without NUL bytes)"),
        })?;
        let (library, api) = Api::load(library)?;
        // SAFETY: `path` is a NUL-terminated string that outlives the call.
        let handle = unsafe { (api.open)(path.as_ptr()) };
        if handle.is_null() {
            return Err(BackendError::Unavailable(format!(
                "comedi_open({device}) failed: no such device, or no permission (is the card's driver loaded?)"
            )));
        }
        let mut b = Self {
            api,
            device: handle,
            path: device.to_string(),
            config,
            ai_range: std::ptr::null(),
            ao_range: std::ptr::null(),
            ai_maxdata: 0,
            ao_maxdata: 0,
            _library: library,
        };
        // From here on `drop` closes the handle on every error path.
        let (ai_range, ai_maxdata) = b.channel("ai", config.ai)?;
        let (ao_range, ao_maxdata) = b.channel("ao", config.ao)?;
        b.ai_range = ai_range;
        b.ao_range = ao_range;
        b.ai_maxdata = ai_maxdata;
        b.ao_maxdata = ao_maxdata;
        Ok(b)
    }

    /// The range and the largest raw value of a channel, checked to exist.
    fn channel(
        &self,
        field: &'static str,
        ch: ComediChannel,
    ) -> Result<(*const ComediRange, c_uint), BackendError> {
        // SAFETY: `self.device` is an open comedi handle; comedilib checks the
        // indices and returns 0 for a channel that does not exist.
        let maxdata = unsafe { (self.api.get_maxdata)(self.device, ch.subdevice, ch.channel) };
        // SAFETY: as above; the returned range belongs to the handle and stays valid
        // until `comedi_close`, which only `drop` calls.
        let range =
            unsafe { (self.api.get_range)(self.device, ch.subdevice, ch.channel, ch.range) };
        if maxdata == 0 || range.is_null() {
            return Err(BackendError::Config {
                field,
                message: format!(
                    "subdevice {} channel {} range {} is not allowed (allowed: one that {} has; see comedi_info)",
                    ch.subdevice, ch.channel, ch.range, self.path
                ),
            });
        }
        Ok((range, maxdata))
    }

    fn errno(&self) -> i32 {
        // SAFETY: comedi_errno only reads the library's last error code.
        let e = unsafe { (self.api.errno)() };
        if e > 0 { e } else { EIO }
    }
}

impl Backend for ComediBackend {
    fn describe(&self) -> String {
        format!("comedi://{}", self.path)
    }

    fn start(&mut self, ts_s: f64) -> Result<(), BackendError> {
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(BackendError::Config {
                field: "ts_s",
                message: format!("{ts_s} is not allowed (allowed: finite and > 0)"),
            });
        }
        // Software-timed: the loop's clock paces the reads and writes.
        Ok(())
    }

    fn read(&mut self, _seq: u64) -> Result<f64, Fault> {
        let ai = self.config.ai;
        let mut raw: c_uint = 0;
        // SAFETY: an open handle, a channel checked in `open`, and `raw` a valid
        // place for one sample.
        let rc = unsafe {
            (self.api.data_read)(
                self.device,
                ai.subdevice,
                ai.channel,
                ai.range,
                AREF_GROUND,
                &mut raw,
            )
        };
        if rc < 0 {
            return Err(Fault::Io(self.errno()));
        }
        // SAFETY: `ai_range` came from comedi_get_range for this handle, still open.
        let volts = unsafe { (self.api.to_phys)(raw, self.ai_range, self.ai_maxdata) };
        if volts.is_nan() {
            return Err(Fault::Io(ERANGE));
        }
        Ok(self.config.y_offset + self.config.y_per_v * volts)
    }

    fn write(&mut self, _seq: u64, u_v: f64) -> Result<(), Fault> {
        if !u_v.is_finite() {
            return Err(Fault::Io(22));
        }
        let ao = self.config.ao;
        // SAFETY: `ao_range` came from comedi_get_range for this handle, still open;
        // comedi_from_phys clamps to 0..=maxdata.
        let raw = unsafe { (self.api.from_phys)(u_v, self.ao_range, self.ao_maxdata) };
        // SAFETY: an open handle and a channel checked in `open`.
        let rc = unsafe {
            (self.api.data_write)(
                self.device,
                ao.subdevice,
                ao.channel,
                ao.range,
                AREF_GROUND,
                raw,
            )
        };
        if rc < 0 {
            return Err(Fault::Io(self.errno()));
        }
        Ok(())
    }

    fn stop(&mut self, u_safe_v: f64) {
        let _ = self.write(0, u_safe_v);
    }
}

impl Drop for ComediBackend {
    fn drop(&mut self) {
        // SAFETY: `device` is the handle comedi_open returned, closed only here; the
        // range pointers are not used after this.
        unsafe { (self.api.close)(self.device) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> ComediConfig {
        let ch = |subdevice| ComediChannel {
            subdevice,
            channel: 0,
            range: 0,
        };
        ComediConfig {
            ai: ch(0),
            ao: ch(1),
            y_per_v: 10.0,
            y_offset: 0.0,
        }
    }

    #[test]
    fn without_the_library_the_error_says_what_to_install() {
        let e = ComediBackend::open_with("libcomedi-not-installed.so.0", "/dev/comedi0", config())
            .unwrap_err();
        assert!(matches!(e, BackendError::Unavailable(_)));
        let msg = e.to_string();
        assert!(
            msg.starts_with("libcomedi-not-installed.so.0 not found: install libcomedi0"),
            "{msg}"
        );
        // The system library: absent here, or present without this device. Either
        // way a clear error, not a crash.
        let e = ComediBackend::open("/dev/comedi-none", config())
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("libcomedi.so.0 not found: install libcomedi0")
                || e.starts_with("comedi_open(/dev/comedi-none) failed"),
            "{e}"
        );
    }

    #[test]
    fn bad_settings_name_the_field() {
        let mut c = config();
        c.y_per_v = 0.0;
        let e = ComediBackend::open_with("x", "/dev/comedi0", c)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "field `y_per_v`: 0 is not allowed (allowed: finite and != 0)"
        );
        let e = ComediBackend::open_with("x", "/dev/com\0edi", config())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("field `device`"), "{e}");
    }
}
