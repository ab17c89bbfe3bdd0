//! Tests: qp.
