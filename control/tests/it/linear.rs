//! Tests: linear.
