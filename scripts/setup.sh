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

# The test suite runs against a live server examples/client.py and the tests of the
# Python package clients/python (their dependencies and pytest), and executes
# examples/experiment.ipynb (nbconvert and a Python kernel). Each entry: module:package.
py_missing=()
for entry in requests:requests numpy:numpy pandas:pandas websocket:websocket-client \
    pytest:pytest nbconvert:nbconvert ipykernel:ipykernel; do
  python3 -c "import ${entry%%:*}" 2>/dev/null || py_missing+=("${entry#*:}")
done
if [ ${#py_missing[@]} -gt 0 ]; then
  echo "setup: installing the Python packages ${py_missing[*]}"
  python3 -m pip install --quiet "${py_missing[@]}" ||
    python3 -m pip install --quiet --break-system-packages "${py_missing[@]}"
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

# The OpenAPI document's checks: openapi-spec-validator (server/tests/openapi_doc.rs) and
# schemathesis (scripts/api-fuzz.sh), at the versions they are known to pass with.
for pinned in openapi-spec-validator==0.9.0 schemathesis==4.32.5; do
  if [ "$(python3 -c "import importlib.metadata as m; print(m.version('${pinned%%==*}'))" 2>/dev/null)" != "${pinned##*==}" ]; then
    echo "setup: installing the Python package ${pinned}"
    python3 -m pip install --quiet "${pinned}" || python3 -m pip install --quiet --break-system-packages "${pinned}"
  fi
done

# server/tests/metrics.rs parses `/metrics` with the Prometheus project's own parser.
if ! python3 -c "import prometheus_client" 2>/dev/null; then
  echo "setup: installing the Python package prometheus_client"
  python3 -m pip install --quiet prometheus_client || python3 -m pip install --quiet --break-system-packages prometheus_client
fi

# The dashboard's browser test drives Debian's Chromium through chromedriver.
if ! command -v chromedriver >/dev/null 2>&1 || ! [ -x /usr/bin/chromium ]; then
  echo "setup: installing chromium and chromium-driver (Debian packages)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null
fi
