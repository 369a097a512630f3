#!/usr/bin/env bash
# The README's test command: installs what the tests need if it is missing (Debian's chromium
# and chromium-driver for the browser tests, as root or through sudo; MuJoCo 3.17.0's shared
# library from the PyPI wheel), then runs every test, the MuJoCo tasks included.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then
  echo "== installing Debian's chromium and chromium-driver (browser tests)"
  sudo_cmd=""
  if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi
  $sudo_cmd apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q chromium chromium-driver
fi

bash scripts/fetch_mujoco.sh
cargo test --workspace --features trainer/mujoco "$@"
