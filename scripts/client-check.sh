#!/usr/bin/env bash
# Installs the Python package clients/python and runs its tests (each starts its own
# `piezolab serve`), then runs examples/client.py and examples/experiment.ipynb against a
# live `piezolab serve` on a free loopback port with a fresh data directory; fails if any
# of them fails. The binary is the one `cargo test --workspace` builds: the same
# packages, so the same features, and after the tests this builds nothing (`cargo build
# -p server` would resolve other features and rebuild half the tree).
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=scripts/live-server.sh
source scripts/live-server.sh client-check
export PIP_ROOT_USER_ACTION=ignore PIP_DISABLE_PIP_VERSION_CHECK=1
echo "client-check: pip install ./clients/python"
python3 -m pip install --quiet ./clients/python ||
  python3 -m pip install --quiet --break-system-packages ./clients/python
echo "client-check: the package's tests"
PIEZOLAB_BIN="$PWD/target/debug/piezolab" python3 -m pytest -q -p no:cacheprovider clients/python/tests
echo "client-check: examples/client.py"
python3 examples/client.py "$url"
echo "client-check: examples/experiment.ipynb"
PIEZOLAB_URL="$url" python3 -m jupyter nbconvert --to notebook --execute examples/experiment.ipynb \
  --output-dir "$data" --output experiment-executed.ipynb
