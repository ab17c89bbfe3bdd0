//! Wire types shared by the piezolab server, its command line and the front-end.
//!
//! Everything here is plain data with `serde` derives: no logic beyond formatting
//! helpers that both ends need to agree on.
//!
//! ```
//! use api::reproduce::{Cell, Table};
//! let cell = Cell::new(Some(0.043), 0.051);
//! assert_eq!(cell.published, Some(0.043));
//! let t = Table { title: "RMSE".into(), unit: "um".into(), columns: vec![], rows: vec![] };
//! assert!(t.rows.is_empty());
//! ```

pub mod reproduce;
pub mod run;
