//! Tests: margins.
