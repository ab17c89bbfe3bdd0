//! Tests: plants.
