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

# The OpenAPI document's checks: openapi-spec-validator (server/tests/openapi_doc.rs) and
# schemathesis (scripts/api-fuzz.sh), at the versions they are known to pass with.
for pinned in openapi-spec-validator==0.9.0 schemathesis==4.32.5; do
  if [ "$(python3 -c "import importlib.metadata as m; print(m.version('${pinned%%==*}'))" 2>/dev/null)" != "${pinned##*==}" ]; then
    echo "setup: installing the Python package ${pinned}"
    python3 -m pip install --quiet "${pinned}" || python3 -m pip install --quiet --break-system-packages "${pinned}"
  fi
done

# The dashboard's browser test drives Debian's Chromium through chromedriver.
if ! command -v chromedriver >/dev/null 2>&1 || ! [ -x /usr/bin/chromium ]; then
  echo "setup: installing chromium and chromium-driver (Debian packages)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null
fi
