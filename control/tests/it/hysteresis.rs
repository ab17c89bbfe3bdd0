//! Tests: hysteresis.
