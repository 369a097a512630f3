#!/usr/bin/env bash
# Side-by-side benchmark against Stable-Baselines3 and imitation; see
# docs/BENCHMARKS.md. From a fresh clone:
#
#   bash bench/peers/run.sh                 # 2 seeds per task and side, ~30-45 min on 2 cores
#   bash bench/peers/run.sh --repeats 1     # any other flag goes to bench.py (--help)
#   bash bench/peers/run.sh --rest-gatherer # rlhf also as imitation with labels through our server
#
# 1. creates bench/peers/.venv (python3 -m venv) and pip-installs requirements.txt into it,
#    once (again when requirements.txt changes);
# 2. builds the trainer in release (honours CARGO_TARGET_DIR), unless TRAINER=path/to/trainer
#    names a binary to use instead; with --rest-gatherer also the server and label-bot (beside
#    the trainer), and pip-installs clients/python into the venv without dependencies (httpx
#    and numpy are pinned in requirements.txt);
# 3. runs bench.py under nice: ours and theirs interleaved, each run its own process;
#    the table goes to stdout and to bench/peers/results/results.{json,md}.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
venv="$here/.venv"

if ! python3 -c 'import venv, ensurepip' 2>/dev/null; then
  echo "python3's venv module is missing; on Debian: apt-get install -y python3-venv" >&2
  exit 1
fi
stamp="$venv/.requirements.sha256"
want="$(sha256sum "$here/requirements.txt" | cut -d' ' -f1)"
if [[ ! -x "$venv/bin/python" || "$(cat "$stamp" 2>/dev/null)" != "$want" ]]; then
  echo "== creating $venv and installing requirements.txt (torch is large: a few minutes)"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -r "$here/requirements.txt"
  echo "$want" > "$stamp"
fi

rest=0
prev=""
for arg in "$@"; do
  [[ "$arg" == --rest-gatherer || "$arg" == --only=rest || "$prev $arg" == "--only rest" ]] && rest=1
  prev=$arg
done
if [[ $rest == 1 ]]; then
  "$venv/bin/python" -m pip install --quiet --no-deps --force-reinstall "$repo/clients/python"
fi

if [[ -n "${TRAINER:-}" ]]; then
  trainer="$TRAINER"   # a trainer binary built elsewhere (e.g. from a clean checkout)
else
  echo "== building the trainer (release)"
  packages=(-p trainer)
  [[ $rest == 1 ]] && packages+=(-p server)
  (cd "$repo" && cargo build --release --quiet "${packages[@]}")
  target="${CARGO_TARGET_DIR:-$repo/target}"
  [[ "$target" = /* ]] || target="$repo/$target"
  trainer="$target/release/trainer"
fi

echo "== running the benchmark"
exec nice -n 10 "$venv/bin/python" "$here/bench.py" \
  --trainer "$trainer" --python "$venv/bin/python" "$@"
