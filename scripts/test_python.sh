#!/usr/bin/env bash
# The Python client's tests (clients/python/tests, pytest) against the real server and
# label-bot binaries, run by scripts/test.sh: the package is installed with its test extra
# into a virtualenv under the target folder (httpx, numpy, pytest from PyPI; Debian's
# python3-venv if there is no Python that makes one). The tests start the server on a random
# port with a fresh database, and label-bots where they need answers.
#
# Usage: bash scripts/test_python.sh [PYTEST ARGS...]
#   RLHF_SERVER_BIN / RLHF_LABEL_BOT_BIN: binaries already built (scripts/test.sh passes them);
#   else they are built here (cargo build -p server -p trainer --bins).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$PWD/target}

# shellcheck source=scripts/python_venv.sh
source scripts/python_venv.sh
VENV=$CARGO_TARGET_DIR/py-client
python_venv "$VENV" "./clients/python[test]"
# The package itself again on every run (the list above names the folder, not its contents).
"$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-deps --force-reinstall ./clients/python

if [[ -z ${RLHF_SERVER_BIN:-} || -z ${RLHF_LABEL_BOT_BIN:-} ]]; then
  echo "== building the server and the label-bot"
  cargo build -q -p server --bin server -p trainer --bin label-bot
  export RLHF_SERVER_BIN=$CARGO_TARGET_DIR/debug/server RLHF_LABEL_BOT_BIN=$CARGO_TARGET_DIR/debug/label-bot
fi

echo "== the Python client's tests (clients/python)"
cd clients/python
"$VENV/bin/python" -m pytest -q -p no:cacheprovider "$@"
