#!/usr/bin/env bash
# The whole test suite: formatting, lints, the wasm32 build of `control` and `api`, every
# test (the dashboard's in headless Chromium), and against a live server: the Python
# package's tests, examples/client.py, examples/experiment.ipynb and schemathesis on the
# OpenAPI document.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/setup.sh
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== control and api build for wasm32-unknown-unknown"
cargo build -p control -p api --target wasm32-unknown-unknown --locked
echo "== clippy of the dashboard for wasm32-unknown-unknown"
cargo clippy -p frontend --target wasm32-unknown-unknown --locked -- -D warnings
echo "== the dashboard bundle (static/pkg), for the browser test"
./scripts/build-frontend.sh
echo "== cargo test"
cargo test --workspace --locked
echo "== the Python package, examples/client.py and the notebook against a live server"
./scripts/client-check.sh
echo "== schemathesis against a live server's OpenAPI document"
./scripts/api-fuzz.sh
