# Sourced by the scripts that need Python packages from PyPI (check_openapi.sh, test.sh):
# `python_venv DIR PACKAGE...` makes a virtualenv in DIR (once) and installs the packages into it
# with pip (again only when the list changes). With no Python that can make a virtualenv,
# Debian's python3 and python3-venv are installed first (as root or through sudo).

python_venv() {
  local dir=$1
  shift
  local want="$*"
  if [[ -x $dir/bin/python && -f $dir/.installed && $(cat "$dir/.installed") == "$want" ]]; then
    return 0
  fi
  if ! python3 -m venv --help >/dev/null 2>&1 || ! python3 -c 'import ensurepip' 2>/dev/null; then
    echo "== installing Debian's python3 and python3-venv"
    local sudo_cmd=""
    if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi
    $sudo_cmd apt-get update -q
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q python3 python3-venv
  fi
  echo "== Python packages into $dir: $want"
  rm -rf "$dir"
  python3 -m venv "$dir"
  "$dir/bin/python" -m pip install -q --disable-pip-version-check "$@"
  printf '%s' "$want" > "$dir/.installed"
}
