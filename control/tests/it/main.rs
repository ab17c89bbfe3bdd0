//! Integration tests of the `control` crate, one module per area.

mod arx;
mod controller_config;
mod controllers;
mod diagnose;
mod diagnose_closed_loop;
mod diagnose_independent;
mod dynamics;
mod examples;
mod extensions;
mod extra;
mod hysteresis;
mod identify;
mod independent_stage;
mod linear;
mod margins;
mod metrics;
mod model;
mod papers;
mod plants;
mod qp;
mod reference;
mod scenario;
mod stage;
mod tune;
mod whole_model;
