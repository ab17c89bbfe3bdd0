#!/usr/bin/env bash
# Builds the dashboard's WASM bundle into static/pkg: the wasm32 build of `frontend`,
# then wasm-bindgen (the CLI of exactly the version in Cargo.lock, installed from
# crates.io when missing). Incremental: a second run only relinks what changed.
set -euo pipefail
cd "$(dirname "$0")/.."

version=$(awk '/^name = "wasm-bindgen"$/ { getline; gsub(/[^0-9.]/, ""); print; exit }' Cargo.lock)
if ! wasm-bindgen --version 2>/dev/null | grep -qx "wasm-bindgen ${version}"; then
  echo "build-frontend: installing wasm-bindgen-cli ${version} (a few minutes, once)"
  # Without --locked: the CLI's own lock file names crates this registry lacks.
  cargo install wasm-bindgen-cli --version "${version}"
fi
cargo build -p frontend --target wasm32-unknown-unknown --profile wasm-release --locked
wasm-bindgen --target web --no-typescript --out-dir static/pkg \
  target/wasm32-unknown-unknown/wasm-release/frontend.wasm
echo "build-frontend: static/pkg/ ($(du -k static/pkg/frontend_bg.wasm | cut -f1) KB wasm)"
