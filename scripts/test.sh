#!/usr/bin/env bash
# The README's test command: installs what the tests need if it is missing (Debian's chromium
# and chromium-driver for the browser tests, Debian's postgresql for the PostgreSQL store's
# tests, which run on a throwaway cluster, and Debian's haproxy for the replica-kill test
# (tests/replicas.rs), as root or through sudo; MuJoCo 3.17.0's shared library from the PyPI
# wheel; axe-core's engine, axe.min.js, from npm's registry for the accessibility test, with
# Debian's npm if there is none), then runs every test, the MuJoCo tasks included, checks the
# OpenAPI document with openapi-spec-validator, openapi-python-client and schemathesis against
# the real server (scripts/check_openapi.sh), and runs the Python client's tests
# (scripts/test_python.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then
  echo "== installing Debian's chromium and chromium-driver (browser tests)"
  sudo_cmd=""
  if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi
  $sudo_cmd apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q chromium chromium-driver
fi

# haproxy: the balancer in front of two server replicas in tests/replicas.rs (which fails in CI
# without it). Only the binary is used: the test runs its own, on a config of its own.
if ! command -v haproxy >/dev/null && [ ! -x /usr/sbin/haproxy ]; then
  echo "== installing Debian's haproxy (the replica-kill test)"
  sudo_cmd=""
  if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi
  $sudo_cmd apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q haproxy
fi

bash scripts/fetch_mujoco.sh

# axe-core: the engine alone (not @axe-core/cli, whose driver manager downloads a browser from
# outside any package registry). npm pack checks the tarball against the registry's integrity
# hash; server/tests/api/axe.rs injects the file into the pages through WebDriver.
AXE_VERSION=4.14.1
export AXE_CORE_JS="$PWD/target/axe-core/$AXE_VERSION/axe.min.js"
if [ ! -s "$AXE_CORE_JS" ]; then
  echo "== fetching axe-core $AXE_VERSION from npm (accessibility test)"
  if ! command -v npm >/dev/null; then
    sudo_cmd=""
    if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi
    $sudo_cmd apt-get update -q
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q npm
  fi
  tmp=$(mktemp -d)
  (cd "$tmp" && npm pack --silent "axe-core@$AXE_VERSION" >/dev/null && tar xzf "axe-core-$AXE_VERSION.tgz" package/axe.min.js)
  mkdir -p "$(dirname "$AXE_CORE_JS")"
  mv "$tmp/package/axe.min.js" "$AXE_CORE_JS"
  rm -rf "$tmp"
fi

# PostgreSQL (server/tests/api/postgres.rs and tests/replicas.rs, which fail in CI without
# it): a throwaway cluster on 127.0.0.1 (scripts/start_postgres.sh), stopped when this script
# ends. The assignment stops the script if the cluster does not start (`eval "$(…)"` alone
# would carry on).
postgres_env=$(bash scripts/start_postgres.sh)
eval "$postgres_env"
trap 'bash scripts/start_postgres.sh --stop >/dev/null 2>&1 || true' EXIT

cargo test --workspace --features trainer/mujoco "$@"

# Python: the OpenAPI document the server serves, checked with the ecosystem's tools, and the
# Python client's tests against the real server and label-bot (packages from PyPI into
# virtualenvs under target/; Debian's python3-venv if there is no Python that makes one). The
# binaries are the ones cargo test just built (this build only finds them up to date).
cargo build -q --workspace --features trainer/mujoco --bins
export RLHF_SERVER_BIN=${CARGO_TARGET_DIR:-$PWD/target}/debug/server
export RLHF_LABEL_BOT_BIN=${CARGO_TARGET_DIR:-$PWD/target}/debug/label-bot
bash scripts/check_openapi.sh
bash scripts/test_python.sh
