# Sourced by the scripts that check a live server (client-check.sh, api-fuzz.sh):
# builds nothing beyond what `cargo test --workspace` builds, starts that build's
# `piezolab serve` on a free loopback port with a fresh data directory, and sets
# `data`, `log`, `pid` and `url`; the server and the directory go when the script
# exits. `$1` names the script in its messages.
cargo test --workspace --locked --no-run --quiet
data=$(mktemp -d)
log="$data/serve.log"
./target/debug/piezolab serve --addr 127.0.0.1:0 --data "$data" >"$log" 2>&1 &
pid=$!
trap 'kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; rm -rf "$data"' EXIT
url=""
for _ in $(seq 1 100); do
  url=$(grep -o 'http://[0-9.:]*' "$log" | head -n 1 || true)
  [ -n "$url" ] && break
  sleep 0.1
done
if [ -z "$url" ]; then
  echo "$1: the server did not start:"; cat "$log"; exit 1
fi
