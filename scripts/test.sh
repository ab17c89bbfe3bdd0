#!/usr/bin/env bash
# The whole test suite: formatting, lints, the wasm32 build of `control`, and every test.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/setup.sh
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== control builds for wasm32-unknown-unknown"
cargo build -p control --target wasm32-unknown-unknown --locked
echo "== cargo test"
cargo test --workspace --locked
