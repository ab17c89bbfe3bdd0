//! Tests: controllers.
