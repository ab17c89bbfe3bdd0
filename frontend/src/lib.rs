//! The Leptos client-side dashboard, compiled to WASM.
//!
//! This crate is empty so far: the dashboard arrives with its own issue.
