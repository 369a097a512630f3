#!/usr/bin/env bash
# A throwaway PostgreSQL cluster for the tests: installs Debian's `postgresql` if there is no
# initdb (as root or through sudo), creates a cluster in /tmp/rlhf-postgres-PORT (an old one
# there is stopped and replaced; /tmp, since as root the cluster runs as the `postgres` user,
# who may not reach into the checkout) listening on 127.0.0.1 only, at PORT (default 54329),
# with trust authentication for the user `rlhf` (loopback only, a test machine's), and no
# fsync (nothing in it outlives the tests). Prints the line to evaluate:
#   eval "$(bash scripts/start_postgres.sh [PORT])"   # exports RLHF_TEST_POSTGRES_URL
# Stop it with: bash scripts/start_postgres.sh --stop [PORT]
set -euo pipefail

stop=false
if [ "${1:-}" = "--stop" ]; then
  stop=true
  shift
fi
port=${1:-54329}
if ! [[ $port =~ ^[0-9]+$ ]]; then
  echo "usage: bash scripts/start_postgres.sh [--stop] [PORT]" >&2
  exit 2
fi
dir=/tmp/rlhf-postgres-$port

sudo_cmd=""
if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi

bindir=""
for candidate in /usr/lib/postgresql/*/bin; do
  if [ -x "$candidate/initdb" ]; then bindir=$candidate; fi
done
if [ -z "$bindir" ] && ! $stop; then
  echo "== installing Debian's postgresql (the PostgreSQL backend's tests)" >&2
  $sudo_cmd apt-get update -q >&2
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q postgresql >&2
  for candidate in /usr/lib/postgresql/*/bin; do
    if [ -x "$candidate/initdb" ]; then bindir=$candidate; fi
  done
fi

# PostgreSQL refuses to run as root: then the cluster belongs to the `postgres` user the
# package creates.
as_owner=()
if [ "$(id -u)" -eq 0 ]; then as_owner=(runuser -u postgres --); fi

if [ -f "$dir/data/postmaster.pid" ]; then
  "${as_owner[@]}" "$bindir/pg_ctl" -D "$dir/data" -m fast -w stop >&2 || true
fi
if $stop; then
  exit 0
fi
[ -n "$bindir" ] || { echo "no initdb after installing postgresql" >&2; exit 1; }

rm -rf "$dir"
mkdir -p "$dir"
if [ "$(id -u)" -eq 0 ]; then chown postgres: "$dir"; fi
"${as_owner[@]}" "$bindir/initdb" -D "$dir/data" -U rlhf --auth=trust -E UTF8 --no-sync \
  >"$dir/initdb.log" 2>&1 || { cat "$dir/initdb.log" >&2; exit 1; }
"${as_owner[@]}" "$bindir/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
  -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c fsync=off -c synchronous_commit=off \
      -c full_page_writes=off -c max_connections=200" \
  start >&2 || { cat "$dir/server.log" >&2; exit 1; }
echo "export RLHF_TEST_POSTGRES_URL=postgres://rlhf@127.0.0.1:$port/postgres"
