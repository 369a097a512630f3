#!/usr/bin/env bash
# Checks the OpenAPI document the real server serves (GET /api/v1/openapi.json) with three tools
# of the Python ecosystem (issue 19, item 0), so it stays valid and true as routes are added:
#   1. openapi-spec-validator: the document is valid OpenAPI 3.1;
#   2. openapi-python-client generate: a client generator accepts it;
#   3. schemathesis run --checks all, with the admin token (a labeller's for the labeller's
#      operations), against the running server: no 5xx,
#      every status and body as documented, what the document allows is accepted and what it
#      forbids is refused (a bounded number of examples per operation; the exceptions are in
#      scripts/schemathesis.toml, each with its reason).
# The server runs on a random port with a fresh database in a temporary folder. The tools come
# from PyPI, pinned, into a virtualenv under the target folder (Debian's python3 and
# python3-venv are installed first when there is no Python that can make one).
#
# Usage: bash scripts/check_openapi.sh [MAX_EXAMPLES]   (default 20 per operation)
#   RLHF_SERVER_BIN: a server binary already built (scripts/test.sh passes it); else built here.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
MAX_EXAMPLES=${1:-20}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$REPO/target}

# shellcheck source=scripts/python_venv.sh
source scripts/python_venv.sh
python_venv "$CARGO_TARGET_DIR/py-tools" \
  openapi-spec-validator==0.9.0 openapi-python-client==0.29.1 schemathesis==4.32.5
VENV=$CARGO_TARGET_DIR/py-tools

SERVER=${RLHF_SERVER_BIN:-}
if [[ -z $SERVER ]]; then
  echo "== building the server"
  cargo build -q -p server --bin server
  SERVER=$CARGO_TARGET_DIR/debug/server
fi

WORK=$(mktemp -d)
SERVER_PID=""
cleanup() {
  if [[ -n $SERVER_PID ]]; then kill -TERM "$SERVER_PID" 2>/dev/null || true; wait "$SERVER_PID" 2>/dev/null || true; fi
  rm -rf "$WORK"
}
trap cleanup EXIT

ADMIN=adm_$(od -An -N16 -tx1 /dev/urandom | tr -d ' \n')
"$SERVER" --bind 127.0.0.1:0 --database-url "sqlite://$WORK/db/rlhf.db" --admin-token "$ADMIN" \
  > "$WORK/server.out" 2> "$WORK/server.log" &
SERVER_PID=$!
URL=""
for _ in $(seq 1 100); do
  URL=$(sed -n 's/^listening on //p' "$WORK/server.out")
  [[ -z $URL ]] || break
  sleep 0.1
done
[[ -n $URL ]] || { echo "the server did not start:"; cat "$WORK/server.log"; exit 1; }
echo "== server at $URL"
curl -sf "$URL/api/v1/openapi.json" -o "$WORK/openapi.json"
# A labeller, whose token the labeller's operations are called with.
RLHF_LABELLER_TOKEN=$(curl -sf -H "Authorization: Bearer $ADMIN" -H 'content-type: application/json' \
  -d '{"name": "schemathesis"}' "$URL/api/v1/labellers" | sed -n 's/.*"token":"\([^"]*\)".*/\1/p')
export RLHF_ADMIN_TOKEN=$ADMIN RLHF_LABELLER_TOKEN

echo "== openapi-spec-validator"
"$VENV/bin/openapi-spec-validator" "$WORK/openapi.json"

echo "== openapi-python-client generate"
(cd "$WORK" && "$VENV/bin/openapi-python-client" generate --path openapi.json --meta none \
  --config "$REPO/scripts/openapi-python-client.yaml" --output-path generated > generate.log 2>&1) || { cat "$WORK/generate.log"; exit 1; }
if grep -qi "warning" "$WORK/generate.log"; then cat "$WORK/generate.log"; exit 1; fi
"$VENV/bin/python" -c "import sys; sys.path.insert(0, '$WORK'); import generated; print('generated client imports')"

echo "== schemathesis (at most $MAX_EXAMPLES examples per operation)"
t0=$SECONDS
# Run from the temporary folder: schemathesis keeps a cache in the working directory.
(cd "$WORK" && "$VENV/bin/schemathesis" --config-file "$REPO/scripts/schemathesis.toml" run "$WORK/openapi.json" \
  --url "$URL" --checks all \
  --max-examples "$MAX_EXAMPLES" --seed 19 --workers 1 --no-color \
  `# generating clips and the names' patterns is slow on a loaded machine: not a finding` \
  --suppress-health-check too_slow) \
  || { echo "-- server log (last 30 lines):"; tail -n 30 "$WORK/server.log"; exit 1; }
echo "== OpenAPI document: valid, generated from, and true to the server (schemathesis $((SECONDS - t0)) s)"
