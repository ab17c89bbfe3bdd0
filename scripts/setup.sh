#!/usr/bin/env bash
# Installs what a fresh machine lacks for building and testing piezolab.
# Idempotent: a second run only checks.
set -euo pipefail

if ! rustup target list --installed 2>/dev/null | grep -qx wasm32-unknown-unknown; then
  echo "setup: adding the wasm32-unknown-unknown target"
  rustup target add wasm32-unknown-unknown
fi
for component in rustfmt clippy; do
  if ! rustup component list --installed 2>/dev/null | grep -q "^${component}"; then
    echo "setup: adding rustup component ${component}"
    rustup component add "${component}"
  fi
done

# examples/client.py, which the test suite runs against a live server, needs `requests`.
if ! python3 -c "import requests" 2>/dev/null; then
  echo "setup: installing the Python package requests"
  python3 -m pip install --quiet requests || python3 -m pip install --quiet --break-system-packages requests
fi

# HDF5 recordings: the server links the system's libhdf5 (the `hdf5-metno` crate), and
# server/tests/recording_h5.rs reads the files it writes with h5py.
if ! dpkg-query -W -f='${Status}' libhdf5-dev 2>/dev/null | grep -q "install ok installed"; then
  echo "setup: installing libhdf5-dev (Debian package)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libhdf5-dev >/dev/null
fi
if ! python3 -c "import h5py" 2>/dev/null; then
  echo "setup: installing the Python package h5py"
  python3 -m pip install --quiet h5py || python3 -m pip install --quiet --break-system-packages h5py
fi

# The dashboard's browser test drives Debian's Chromium through chromedriver.
if ! command -v chromedriver >/dev/null 2>&1 || ! [ -x /usr/bin/chromium ]; then
  echo "setup: installing chromium and chromium-driver (Debian packages)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null
fi
