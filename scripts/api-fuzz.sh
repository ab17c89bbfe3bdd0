#!/usr/bin/env bash
# Fuzzes the REST API of a live `piezolab serve` against its own OpenAPI document with
# schemathesis (the version scripts/setup.sh pins; settings in scripts/schemathesis.toml):
# every operation gets schema-valid and schema-invalid requests, and each answer must
# be documented (status, content type, body schema), no answer may be a 5xx, invalid
# requests must be refused and valid ones accepted. Fails on any failure. A free
# loopback port and a fresh data directory, as scripts/client-check.sh; the binary is
# the one `cargo test --workspace` builds. Takes about a minute on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=scripts/live-server.sh
source scripts/live-server.sh api-fuzz
# Run from the data directory: schemathesis and hypothesis leave their caches in the
# working directory, which the trap removes.
status=0
config="$PWD/scripts/schemathesis.toml"
(cd "$data" && schemathesis --config-file "$config" run "$url/api/openapi.json") || status=$?
if ! kill -0 "$pid" 2>/dev/null; then
  echo "api-fuzz: the server died under the fuzzer:"; tail -n 50 "$log"; exit 1
fi
if [ "$status" -ne 0 ]; then
  echo "api-fuzz: schemathesis found failures (server log, last lines):"; tail -n 30 "$log"
fi
exit "$status"
