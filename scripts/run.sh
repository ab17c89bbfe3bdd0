#!/usr/bin/env bash
# The main job. Today: the reproductions of both papers on the built-in simulator.
# (The dashboard server joins here when it exists.)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p server --locked
./target/release/piezolab reproduce ming2018
./target/release/piezolab reproduce yang2014
