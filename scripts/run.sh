#!/usr/bin/env bash
# The main job: the dashboard and the lab server on the built-in simulator, with its
# SQLite file in ./piezolab-data, at http://127.0.0.1:8080 (Ctrl-C stops it; running
# loops ramp down and their recordings are kept). The WASM bundle is built first
# (incremental on a second run) and compiled into the binary; the binary reads
# PIEZOLAB_ADDR and PIEZOLAB_DATA itself.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
./scripts/build-frontend.sh
cargo build --release -p server --locked
exec ./target/release/piezolab serve
