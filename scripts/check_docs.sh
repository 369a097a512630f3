#!/usr/bin/env bash
# Runs every command of the ```sh blocks of README.md and docs/*.md as written, in a copy of
# the checkout, and fails on the first one that fails (the rules: README, "The commands in these
# docs run as written"; CI calls this after the tests).
#
# - Each file is one bash session (`set -euo pipefail`), its blocks in order, as a reader who
#   follows the file in one terminal would: a variable set in one block serves the next, and a
#   command ending in `&` runs in the background until the file ends (then it gets SIGTERM; a
#   background command that had already failed fails the check). Every file starts from a
#   fresh copy's state (no data/, no runs/).
# - A command whose line carries `# ci: skip (reason)` is not run; a line holding only that
#   comment skips the rest of its block. The check lists what it skipped, with the reason.
# - Budgets are shrunk, and nothing else is rewritten (the table below, printed at the start).
# - curl runs with `--fail-with-body` (through a curlrc), so an HTTP error fails the check.
#
# Usage: bash scripts/check_docs.sh [--print] [FILE.md ...]   (default: README.md docs/*.md)
#   --print: write out the session scripts (what would run, after substitution) and the skips.
# The copy builds into $CARGO_TARGET_DIR (default: the checkout's target/), so its builds are
# shared with the checkout's.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD

# The budget substitutions: flag, value in CI. Only a number after the flag is replaced.
SUBSTITUTIONS=(
  "--total-steps 10000"    # 1M steps take ~20-40 s of release build per run, MuJoCo minutes
  "--max-queries 100"      # ≥ any documented --initial-queries, so the schedule stays valid
  "--exit-when-idle 1"     # a label-bot waiting minutes for work that will not come
)

PRINT=0
if [[ ${1:-} == --print ]]; then PRINT=1; shift; fi
if (($# > 0)); then FILES=("$@"); else FILES=(README.md docs/*.md); fi

export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$REPO/target}
WORK=$CARGO_TARGET_DIR/check-docs
TREE=$WORK/tree
rm -rf "$WORK"
mkdir -p "$TREE" "$WORK/logs" "$WORK/curl"
printf 'fail-with-body\n' > "$WORK/curl/.curlrc"
export CURL_HOME=$WORK/curl

# The copy: tracked and untracked-but-not-ignored files, modification times kept (so cargo
# reuses what it built for an unchanged file), and MuJoCo's library if it was fetched.
git ls-files -z --cached --others --exclude-standard \
  | tar -c --null -T - --ignore-failed-read -f - 2>/dev/null | tar -x -C "$TREE" -f -
if [[ -d .mujoco ]]; then cp -a .mujoco "$TREE/"; fi
# Folders too (build scripts watch some, e.g. migrations/).
(cd "$TREE" && find . -type d) | while IFS= read -r d; do touch -r "$d" "$TREE/$d" 2>/dev/null || true; done

echo "== the documented commands (copy of the checkout: $TREE)"
echo "budget substitutions:"
for s in "${SUBSTITUTIONS[@]}"; do echo "  ${s% *} N -> ${s##* }"; done

# Applies the substitution table to a command's text.
substitute() {
  local text=$1 s flag value
  for s in "${SUBSTITUTIONS[@]}"; do
    flag=${s% *} value=${s##* }
    text=$(printf '%s' "$text" | sed -E "s/(^|[[:space:]])${flag}([ =])[0-9][0-9_.e]*/\\1${flag}\\2${value}/g")
  done
  printf '%s' "$text"
}

# The ```sh blocks of a file: "LINE<TAB>text" for each line inside, "END" after each block.
blocks() {
  awk '
    /^```/ { if (inb) { inb = 0; print "END"; next } if ($0 ~ /^```sh[[:space:]]*$/) { inb = 1; next } }
    inb { printf "%d\t%s\n", NR, $0 }
  ' "$1"
}

# The start of every session: failures, timing, and the background commands.
PREAMBLE=$(cat <<'EOF'
set -eEuo pipefail
__where="" __what="" __t0=0
__kill_background() {
  local p
  for p in $(jobs -p); do kill -TERM "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap 'echo "FAILED (exit $?)  $__where  $__what" >&3; exit 1' ERR
trap __kill_background EXIT
__begin() {
  __where=$1 __what=$2 __t0=${EPOCHREALTIME/./}
  printf '\n== %s: %s\n' "$1" "$2"
}
__end() {
  local us=$((${EPOCHREALTIME/./} - __t0))
  printf 'ok %4d.%d s  %s  %.90s\n' $((us / 1000000)) $((us / 100000 % 10)) "$__where" "$__what" >&3
}
# At the end of the file: a background command still running is stopped; one that already
# ended with an error fails the check.
__finish() {
  local p status
  for p in $(jobs -p); do
    if kill -0 "$p" 2>/dev/null; then
      kill -TERM "$p" 2>/dev/null || true
      wait "$p" 2>/dev/null || true
    else
      status=0
      wait "$p" || status=$?
      if ((status != 0)); then
        echo "FAILED: a background command of this file ended with exit $status" >&3
        exit 1
      fi
    fi
  done
}
EOF
)

# Writes the commands of one file's session to stdout; skipped commands go to $WORK/skipped.
session() {
  local file=$1 line text chunk="" start=0 skip_rest=0 first reason=""
  while IFS= read -r record; do
    if [[ $record == END ]]; then
      [[ -z $chunk ]] || { echo "incomplete command at $file:$start" >&2; return 1; }
      skip_rest=0
      continue
    fi
    line=${record%%$'\t'*} text=${record#*$'\t'}
    if [[ -z $chunk ]]; then start=$line; fi
    chunk+=$text$'\n'
    # A command is complete when bash can parse it (continuations, quotes, loops).
    [[ $text != *\\ ]] || continue
    bash -n <<<"$chunk" 2>/dev/null || continue
    first=$(printf '%s' "$chunk" | head -n 1)
    if [[ $chunk =~ ^[[:space:]]*#[[:space:]]*ci:\ skip ]]; then
      # A marker line of its own: the rest of the block is skipped.
      skip_rest=1
      reason=${first#*ci: skip}
    elif [[ -z ${chunk//[[:space:]]/} || $chunk =~ ^[[:space:]]*# ]]; then
      : # blank or a comment
    elif ((skip_rest)) || [[ $chunk =~ \#[^$'\n']*ci:\ skip ]]; then
      if ((!skip_rest)); then reason=${chunk#*ci: skip}; reason=${reason%%$'\n'*}; fi
      first=$(printf '%s' "$first" | sed -E 's/[[:space:]]+#.*//; s/[[:space:]]+\\$//')
      reason=$(printf '%s' "$reason" | sed -E 's/^[[:space:]]*\(?//; s/\)?[[:space:]]*$//')
      printf '%s:%s\t%.72s\t%s\n' "$file" "$start" "$first" "$reason" >> "$WORK/skipped"
    else
      printf '__begin %q %q\n' "$file:$start" "$first"
      substitute "$chunk"
      printf '\n__end\n'
    fi
    chunk=""
  done < <(blocks "$file")
  echo "__finish"
}

: > "$WORK/skipped"
T0=$SECONDS
status=0
for file in "${FILES[@]}"; do
  log=$WORK/logs/${file//\//_}.log
  if ((PRINT)); then echo "### $file"; session "$file"; continue; fi
  { echo "$PREAMBLE"; session "$file"; } > "$WORK/${file//\//_}.sh"
  rm -rf "$TREE/data" "$TREE/runs"
  echo "-- $file (log: $log)"
  if ! (cd "$TREE" && bash "$WORK/${file//\//_}.sh" 3>&1 > "$log" 2>&1); then
    echo "-- the end of $log:"
    tail -n 40 "$log" | sed 's/^/   /'
    status=1
    break
  fi
done

echo "-- skipped (marked \`# ci: skip\` in the doc):"
while IFS=$'\t' read -r where what why; do
  printf '   %s  %s  — %s\n' "$where" "$what" "$why"
done < "$WORK/skipped"
echo "== documented commands: $([[ $status == 0 ]] && echo ok || echo FAILED) in $((SECONDS - T0)) s"
exit $status
