//! The `piezolab` binary.
fn main() {}
