//! Wire types shared by the piezolab server, its command line and the front-end.
//!
//! Everything here is plain data with `serde` derives, plus the few encoders and
//! renderers both ends need to agree on:
//!
//! - [`diagnosis`]: the mismatch finder's report (`piezolab.diagnosis/1`);
//! - [`lab`]: the REST API's request and response bodies;
//! - [`run`]: the report of one closed-loop run;
//! - [`reproduce`]: the report of `piezolab reproduce`, the papers' tables beside the
//!   simulated values;
//! - [`live`]: the binary frames of the live WebSocket stream of a run, with their
//!   encoder and decoder (`docs/live-frames.md`);
//! - [`tune`]: the report of a gain search on a model (`piezolab.tune-report/1`);
//! - [`table`]: comparison tables of several runs in the papers' Table 2/3 form, with
//!   their Markdown and CSV renderings.
//!
//! ```
//! use api::reproduce::{Cell, Table};
//! let cell = Cell::new(Some(0.043), 0.051);
//! assert_eq!(cell.published, Some(0.043));
//! let t = Table { title: "RMSE".into(), unit: "um".into(), columns: vec![], rows: vec![] };
//! assert!(t.rows.is_empty());
//!
//! use api::live::{LiveFrame, decode, encode};
//! let end = LiveFrame::End { seq: 7, run_id: 42, status: "completed".into() };
//! assert_eq!(decode(&encode(&end)), Ok(end));
//! ```

pub mod diagnosis;
pub mod lab;
pub mod live;
pub mod reproduce;
pub mod run;
pub mod table;
pub mod tune;
