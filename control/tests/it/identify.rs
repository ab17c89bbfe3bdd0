//! Tests: identify.
