#!/usr/bin/env bash
# Set up everything this project needs in ./.venv and run a job.
#   scripts/run.sh main   the main job on the shipped NASA 12/36 preset
#   scripts/run.sh test   the whole test suite
# Works on a bare Debian/Ubuntu machine with Python >= 3.10 (set PYTHON to choose one).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"
# DDS traffic stays on this machine, for every ROS process started from here.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export HOME="${HOME:-$ROOT}"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"

need_python() {
  if ! command -v "$PY" >/dev/null 2>&1; then
    echo "error: $PY not found; install Python >= 3.10 (apt-get install python3)" >&2; exit 2
  fi
  "$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else 1)' || {
    echo "error: $("$PY" --version 2>&1) is too old; Python >= 3.10 is required" >&2; exit 2; }
}

make_venv() {
  if [ -x "$VENV/bin/python" ]; then return; fi
  need_python
  if ! "$PY" -m venv "$VENV" 2>/dev/null; then
    rm -rf "$VENV"
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      ver=$("$PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
      apt-get update -qq && (apt-get install -y -qq "python$ver-venv" || apt-get install -y -qq python3-venv)
      "$PY" -m venv "$VENV"
    else
      echo "error: '$PY -m venv' failed; install the venv module (apt-get install python3-venv)" >&2
      exit 2
    fi
  fi
}

install_deps() {
  local stamp="$VENV/.requirements.sha"
  local want
  want=$(cat requirements.txt setup.py | sha256sum | cut -d' ' -f1)
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then return; fi
  echo "== installing dependencies into $VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q -r requirements.txt
  "$VENV/bin/python" -m pip install -q --no-deps -e .
  echo "$want" > "$stamp"
}

colcon_build() {
  echo "== colcon build"
  (export PATH="$VENV/bin:$PATH"; colcon --log-base log build --base-paths "$ROOT" \
      --build-base build --install-base install >"$VENV/colcon.out" 2>&1) || {
    tail -30 "$VENV/colcon.out" >&2
    echo "error: colcon build failed; see log/latest_build" >&2; exit 1; }
}

make_venv
install_deps
colcon_build
export PATH="$VENV/bin:$PATH"
case "${1:-}" in
  main)
    shift
    exec "$ROOT/scripts/main_job.sh" "$@" ;;
  test)
    shift
    exec "$VENV/bin/python" -m pytest "$@" ;;
  *)
    echo "usage: scripts/run.sh main|test [args]" >&2; exit 2 ;;
esac
