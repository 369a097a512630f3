#!/usr/bin/env bash
# Fetches MuJoCo 3.17.0's shared library (the version mujoco-rs =7.0.0+mj-3.17.0 binds) from the
# PyPI wheel `mujoco==3.17.0` into .mujoco/lib/ (ignored by git through .mujoco/.gitignore), with
# the `libmujoco.so` symlink that mujoco-rs's build script looks for. Needs pip to download the
# wheel once; nothing of Python is used at build or run time. Idempotent: a second run with the
# library in place does nothing.
#
# Then: cargo build -p trainer --features mujoco   (.cargo/config.toml points
# MUJOCO_DYNAMIC_LINK_DIR at .mujoco/lib; trainer/build.rs adds it as an rpath).
set -euo pipefail
cd "$(dirname "$0")/.."

VERSION=3.17.0
DEST=.mujoco/lib
LIB=libmujoco.so.$VERSION

if [[ -f $DEST/$LIB && -L $DEST/libmujoco.so ]]; then
    echo "MuJoCo $VERSION already in $DEST"
    exit 0
fi

if command -v python3 >/dev/null 2>&1 && python3 -m pip --version >/dev/null 2>&1; then
    PIP=(python3 -m pip)
elif command -v pip3 >/dev/null 2>&1; then
    PIP=(pip3)
elif command -v pip >/dev/null 2>&1; then
    PIP=(pip)
else
    echo "fetch_mujoco.sh: needs pip (e.g. apt-get install -y python3-pip) to download the wheel" >&2
    exit 1
fi
if ! command -v unzip >/dev/null 2>&1; then
    echo "fetch_mujoco.sh: needs unzip (apt-get install -y unzip)" >&2
    exit 1
fi

TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
# The library inside the wheel does not depend on the Python version that runs pip.
"${PIP[@]}" download --quiet --no-deps --only-binary=:all: "mujoco==$VERSION" -d "$TMP"
WHEEL=$(ls "$TMP"/mujoco-"$VERSION"-*.whl | head -n 1)
unzip -q -o "$WHEEL" "mujoco/$LIB" -d "$TMP/x"

mkdir -p "$DEST"
printf '*\n' > .mujoco/.gitignore
mv "$TMP/x/mujoco/$LIB" "$DEST/$LIB.part"
mv "$DEST/$LIB.part" "$DEST/$LIB"
ln -sfn "$LIB" "$DEST/libmujoco.so"
echo "MuJoCo $VERSION in $DEST (from $(basename "$WHEEL"))"
