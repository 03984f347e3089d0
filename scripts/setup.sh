#!/usr/bin/env bash
# Set up everything the ABS stack needs, idempotently; a rerun with nothing changed takes ~1 s.
#
#   scripts/setup.sh                 tools check -> .venv (pip, pinned) -> CMake fix -> colcon build
#   scripts/setup.sh --check-tools   only check that cmake, g++ and python3-venv exist; exit 1 if not
#   scripts/setup.sh --deps-only     tools check + venv + pip + CMake fix, no colcon build
#   scripts/setup.sh --force         redo pip and colcon even if their stamps match
#
# Steps and their stamps (a step is redone when its stamp is missing or differs; a stamp is
# written only after its step fully succeeded and is removed before the step starts, so an
# interrupted or failed run is redone by the next one):
#   1. tools: cmake, g++, python3 with venv/ensurepip. Missing and running as root: apt-get
#      installs them; otherwise setup stops naming what to install.
#   2. .venv/ at the repo root; `pip install -r requirements.txt`.
#      Stamp .venv/.abs_requirements.sha256 = sha256(requirements.txt, interpreter version).
#   3. scripts/fix_wheel_cmake.py (idempotent, runs every time: it is cheap, and a wheel
#      installed by hand may have brought back a hard-coded /opt/python path).
#   4. colcon build in ros2_ws/ (ros2_ws/src/ holds committed relative symlinks to the packages
#      at the repo root), with BUILD_TESTING=ON so that `colcon test` finds abs_msgs's tests
#      (ament_add_pytest_test; nothing of test/ is installed). Stamp
#      ros2_ws/build/.abs_sources.sha256 = sha256 of every file of the packages (contents and
#      names), the symlinks, the pip stamp and this script.
#   5. smoke import of abs_msgs.msg, abs_graph and abs_stack through scripts/env.sh.
# Logs: .cache/setup/*.log (git-ignored). A lock (.cache/setup.lock) serialises concurrent runs.
#
# Environment:
#   ABS_USE_SYSTEM_ROS=1   use /opt/ros/jazzy (or ABS_ROS_SETUP=<setup.bash>) instead of the venv:
#                          steps 2-3 are skipped, colcon/cmake come from the ROS install.
#   ABS_PYTHON             interpreter for the venv (default: python3.11 if present, else python3)
#   ABS_VENV               venv directory (default: <repo>/.venv)
#   ABS_REQUIREMENTS       requirements file (default: <repo>/requirements.txt)
#   ABS_SETUP_LOG_DIR      where the step logs go (default: <repo>/.cache/setup)
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${ABS_VENV:-$REPO/.venv}"
REQUIREMENTS="${ABS_REQUIREMENTS:-$REPO/requirements.txt}"
WS="$REPO/ros2_ws"
LOGDIR="${ABS_SETUP_LOG_DIR:-$REPO/.cache/setup}"
PACKAGES=(abs_msgs abs_plant abs_estimator abs_mapping abs_controller abs_stack)
USE_SYSTEM_ROS="${ABS_USE_SYSTEM_ROS:-0}"
ROS_SETUP="${ABS_ROS_SETUP:-/opt/ros/jazzy/setup.bash}"

MODE=all
FORCE=0
for arg in "$@"; do
  case "$arg" in
    --check-tools) MODE=check ;;
    --deps-only) MODE=deps ;;
    --force) FORCE=1 ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "setup.sh: unknown argument '$arg' (try --help)" >&2; exit 2 ;;
  esac
done

say() { echo "setup: $*"; }
die() { echo "setup: ERROR: $*" >&2; exit 1; }

pick_python() {
  if [[ -n "${ABS_PYTHON:-}" ]]; then echo "$ABS_PYTHON"
  elif command -v python3.11 >/dev/null 2>&1; then echo python3.11
  else echo python3
  fi
}

# ---- 1. tools -------------------------------------------------------------------------------
missing_tools() {  # prints "<command>:<debian package>" for every missing tool
  command -v cmake >/dev/null 2>&1 || echo "cmake:cmake"
  command -v g++ >/dev/null 2>&1 || echo "g++:g++"
  if [[ "$USE_SYSTEM_ROS" != 1 ]]; then
    local py; py="$(pick_python)"
    if ! command -v "$py" >/dev/null 2>&1; then
      echo "$py:python3"
    elif ! "$py" -c 'import venv, ensurepip' >/dev/null 2>&1; then
      echo "$py -m venv:python3-venv"
    fi
  fi
  return 0
}

check_tools() {
  local missing; missing="$(missing_tools)"
  [[ -z "$missing" ]] && return 0
  local cmds pkgs
  cmds="$(cut -d: -f1 <<<"$missing" | paste -sd, - | sed 's/,/, /g')"
  pkgs="$(cut -d: -f2 <<<"$missing" | sort -u | paste -sd' ' -)"
  if [[ "$MODE" != check && "$(id -u)" == 0 ]] && command -v apt-get >/dev/null 2>&1; then
    say "missing: $cmds; installing with apt-get: $pkgs"
    mkdir -p "$LOGDIR"
    # shellcheck disable=SC2086  # word splitting of the package list is intended
    if ! { apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $pkgs; } \
        >"$LOGDIR/apt.log" 2>&1; then
      tail -n 20 "$LOGDIR/apt.log" >&2
      die "apt-get install $pkgs failed (full log: $LOGDIR/apt.log)"
    fi
    missing="$(missing_tools)"
    [[ -z "$missing" ]] && return 0
  fi
  die "missing tools: $cmds. Install them, e.g.: sudo apt-get install $pkgs"
}

mkdir -p "$REPO/.cache"
if [[ "$MODE" == check ]]; then
  check_tools
  say "tools ok (cmake, g++$([[ "$USE_SYSTEM_ROS" == 1 ]] || echo ", $(pick_python) with venv"))"
  exit 0
fi

# Serialise concurrent runs (several shells, or tests) on the same checkout.
exec 9>"$REPO/.cache/setup.lock"
flock 9

check_tools
mkdir -p "$LOGDIR"

run_logged() {  # run_logged <logname> <description> cmd...: quiet unless it fails
  local log="$LOGDIR/$1.log" what="$2"; shift 2
  if ! "$@" >"$log" 2>&1; then
    echo "----- last lines of $log -----" >&2
    tail -n 40 "$log" >&2
    die "$what failed (full log: $log)"
  fi
}

# Source a script that is not `set -u` clean (colcon's and ROS's setup.bash) from this script.
source_loose() {
  set +eu +o pipefail
  # shellcheck disable=SC1090
  . "$1"
  local rc=$?
  set -eu -o pipefail
  return $rc
}

# ---- 2.-3. venv, pip, CMake fix -------------------------------------------------------------
if [[ "$USE_SYSTEM_ROS" == 1 ]]; then
  [[ -f "$ROS_SETUP" ]] || die "ABS_USE_SYSTEM_ROS=1 but $ROS_SETUP does not exist (install ROS 2 Jazzy or set ABS_ROS_SETUP)"
  source_loose "$ROS_SETUP" || die "sourcing $ROS_SETUP failed"
  command -v colcon >/dev/null 2>&1 || die "colcon not found: sudo apt-get install python3-colcon-common-extensions"
  PY="$(command -v python3)"
  PIP_STAMP_VALUE="system-ros:$ROS_SETUP"
else
  [[ -f "$REQUIREMENTS" ]] || die "requirements file $REQUIREMENTS not found"
  PYTHON="$(pick_python)"
  PY="$VENV/bin/python"
  if [[ -x "$PY" ]] && ! "$PY" -c 'import sys' >/dev/null 2>&1; then
    say "$VENV is broken (its interpreter does not start); recreating it"
    rm -rf "$VENV"
  fi
  if [[ ! -x "$PY" ]]; then
    say "creating $VENV with $PYTHON ($("$PYTHON" --version 2>&1))"
    run_logged venv "creating the venv" "$PYTHON" -m venv "$VENV"
  fi
  PY_VERSION="$("$PY" -c 'import sys; print(sys.version.split()[0])')"
  [[ "$PY_VERSION" == 3.11.* ]] || say "warning: requirements.txt is pinned and tested with Python 3.11, the venv has $PY_VERSION"

  PIP_STAMP="$VENV/.abs_requirements.sha256"
  PIP_STAMP_VALUE="$( { cat "$REQUIREMENTS"; echo "python $PY_VERSION"; } | sha256sum | cut -d' ' -f1)"
  if [[ "$FORCE" == 1 || ! -f "$PIP_STAMP" || "$(cat "$PIP_STAMP")" != "$PIP_STAMP_VALUE" ]]; then
    rm -f "$PIP_STAMP"
    say "pip install -r $(basename "$REQUIREMENTS") (log: $LOGDIR/pip.log)"
    run_logged pip "pip install -r $REQUIREMENTS" \
      "$PY" -m pip install --disable-pip-version-check --no-input -r "$REQUIREMENTS"
    PIP_JUST_RAN=1
  else
    PIP_JUST_RAN=0
  fi
  run_logged fix_wheel_cmake "fixing the wheels' CMake include paths" \
    "$PY" "$REPO/scripts/fix_wheel_cmake.py" "$VENV"
  if [[ "$PIP_JUST_RAN" == 1 ]]; then
    echo "$PIP_STAMP_VALUE" >"$PIP_STAMP"
    say "python environment ready ($("$PY" -m pip --version | cut -d' ' -f1-2), Python $PY_VERSION)"
  fi
  # Build environment: the venv is the ament/CMake prefix of every ROS dependency.
  export VIRTUAL_ENV="$VENV"
  export PATH="$VENV/bin:$PATH"
  export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
fi

[[ "$MODE" == deps ]] && { say "dependencies ready (--deps-only: no colcon build)"; exit 0; }

# ---- 4. colcon build ------------------------------------------------------------------------
for p in "${PACKAGES[@]}"; do
  [[ -e "$WS/src/$p/package.xml" ]] || die "$WS/src/$p/package.xml missing (ros2_ws/src/$p should link to ../../$p)"
done

sources_hash() {
  {
    echo "pip $PIP_STAMP_VALUE"
    sha256sum <"${BASH_SOURCE[0]}"
    ( cd "$WS/src" && for p in "${PACKAGES[@]}"; do echo "$p -> $(readlink "$p")"; done )
    ( cd "$WS/src" && find -L "${PACKAGES[@]}" -type f \
        ! -path '*/__pycache__/*' ! -name '*.pyc' ! -path '*.egg-info/*' \
        ! -path '*/.pytest_cache/*' ! -path '*/.hypothesis/*' -print0 \
      | LC_ALL=C sort -z | xargs -0 -r sha256sum )
  } | sha256sum | cut -d' ' -f1
}

BUILD_STAMP="$WS/build/.abs_sources.sha256"
SOURCES_HASH="$(sources_hash)"
if [[ "$FORCE" == 1 || ! -f "$BUILD_STAMP" || ! -f "$WS/install/setup.bash" \
      || "$(cat "$BUILD_STAMP")" != "$SOURCES_HASH" ]]; then
  rm -f "$BUILD_STAMP"
  say "colcon build in ros2_ws/ (log: $LOGDIR/colcon_build.log)"
  start=$SECONDS
  ( cd "$WS" && run_logged colcon_build "colcon build" \
      colcon build --event-handlers console_direct+ \
        --cmake-args -DBUILD_TESTING=ON -DPython3_EXECUTABLE="$PY" -DPYTHON_EXECUTABLE="$PY" )
  echo "$SOURCES_HASH" >"$BUILD_STAMP"
  say "colcon build done in $((SECONDS - start)) s"
fi

# ---- 5. smoke test --------------------------------------------------------------------------
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
run_logged smoke "smoke import of abs_msgs.msg, abs_graph and abs_stack through scripts/env.sh" \
  python -c 'import abs_msgs.msg, abs_graph.qos, abs_stack, rclpy; abs_msgs.msg.WheelState(); abs_graph.qos.graph_qos()'
say "ready: . scripts/env.sh to use the workspace"
