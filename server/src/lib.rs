//! The `piezolab` server package as a library: what the binary's subcommands, the
//! integration tests and the benches share.
//!
//! That is [`recording`] (lab recordings in and out of CSV, MATLAB `.mat` v5 and JSON
//! files), [`bode_plot`] and [`run_plot`] (Bode plots and run plots as SVG or PNG),
//! [`run_metrics`] (the papers' metrics of a run), [`run_setup`] (one run set-up for the
//! command line and the lab server: backend, limits, engine configuration), [`diagnosis`] (the mismatch finder
//! on a model and a recording, and its report), [`machine_check`] (whether the
//! machine can hold a loop rate), [`tuning`] (gain tuning on a model and its report)
//! and [`serve`] (the lab server).
//!
//! ```
//! use server::recording::{Column, Recording, csv};
//!
//! let rec = Recording::new(
//!     5000.0,
//!     0.0,
//!     vec![
//!         Column::new("u", "V", vec![0.0, 1.5, 3.0]),
//!         Column::new("y", "um", vec![0.0, 0.1, 0.4]),
//!     ],
//! )?;
//! let mut text = Vec::new();
//! csv::write(&rec, &mut text, Some("t"))?;
//! assert_eq!(String::from_utf8(text)?, "t,u,y\n0.0,0.0,0.0\n0.0002,1.5,0.1\n0.0004,3.0,0.4\n");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod bode_plot;
pub mod diagnosis;
pub mod identify;
pub mod identify_dynamics;
pub mod machine_check;
pub mod recording;
pub mod run_metrics;
pub mod run_plot;
pub mod run_setup;
pub mod serve;
pub mod tuning;
