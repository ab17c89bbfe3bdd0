//! Pure numerics for piezo-actuated nanopositioning stages.
//!
//! The stage is modelled as the papers do: a rate-independent Prandtl-Ishlinskii
//! hysteresis followed by linear dynamics. This crate holds the models, their
//! identification, every controller of both papers behind one per-sample
//! [`controller::Controller`] trait, the reference signals, the papers' metrics
//! and a deterministic closed-loop scenario runner.
//!
//! It does no I/O, has no async and no logging, and builds for
//! `wasm32-unknown-unknown`. Its only threads are scoped ones that run independent
//! fits and simulations on all cores (the mismatch finder's candidates, the tuner's
//! closed-loop runs); on WebAssembly those run in order.
//!
//! ```
//! use control::linear::DiscreteSs;
//! // A first-order lag y(k+1) = 0.5 y(k) + 0.5 u(k): DC gain 1.
//! let g = DiscreteSs::new(vec![vec![0.5]], vec![0.5], vec![1.0], 0.0, 1e-3).unwrap();
//! assert!((g.dc_gain().unwrap() - 1.0).abs() < 1e-12);
//! ```

pub mod controller;
pub mod controller_config;
pub mod diagnose;
pub mod hysteresis;
pub mod identify;
pub mod linear;
pub mod metrics;
pub mod model;
pub mod papers;
mod par;
pub mod plants;
pub mod qp;
pub mod reference;
pub mod scenario;
pub mod stage;
mod tags;
mod tree;
pub mod tune;
