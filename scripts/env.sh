# shellcheck shell=bash
# Environment of the ABS stack. Source it (bash), from any directory:
#
#     . /path/to/repo/scripts/env.sh
#
# Works from scripts running under `set -euo pipefail` (colcon's setup.bash does not, so it is
# sourced with those options relaxed and the caller's options restored afterwards).
# It activates .venv/ (or, with ABS_USE_SYSTEM_ROS=1, /opt/ros/jazzy/setup.bash or
# $ABS_ROS_SETUP), then the workspace overlay ros2_ws/install/setup.bash, and exports:
#   ABS_REPO                       the repository root
#   ROS_AUTOMATIC_DISCOVERY_RANGE  LOCALHOST (DDS discovery never leaves this machine)
#   ROS_LOG_DIR                    $ABS_REPO/.cache/ros_log (git-ignored; created), unless
#                                  ABS_KEEP_ROS_LOG_DIR=1 and ROS_LOG_DIR is already set
#   RMW_IMPLEMENTATION             rmw_fastrtps_cpp (the only RMW the PyPI wheels ship)
#   FASTRTPS_DEFAULT_PROFILES_FILE $ABS_REPO/scripts/fastdds_profiles.xml: reliable writers
#                                  send heartbeats every 20 ms (why: in the file)
#   NUMBA_CACHE_DIR                $ABS_REPO/.cache/numba/<digest> (git-ignored): the compiled
#                                  sub-step loops of abs_plant and abs_estimator, the slip law's
#                                  kernels of abs_controller.  The digest is of those packages'
#                                  sources: numba checks only the file of the function it loads,
#                                  so an edit of abs_plant/tire.py would leave the observer's
#                                  loop, which inlines its kernels, stale.
# Returns 1 with a message when the venv or the overlay is missing (run scripts/setup.sh).

_abs_env() {
  local repo rc=0 had_e=0 had_u=0 had_pipefail=0
  # Remember the caller's -e/-u/pipefail from $- (`$(set +o)` would not see -e: command
  # substitution does not inherit errexit).
  [[ $- == *e* ]] && had_e=1
  [[ $- == *u* ]] && had_u=1
  shopt -qo pipefail && had_pipefail=1
  set +eu +o pipefail
  repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || rc=1

  export ABS_REPO="$repo"
  if [[ "${ABS_USE_SYSTEM_ROS:-0}" == 1 ]]; then
    local ros_setup="${ABS_ROS_SETUP:-/opt/ros/jazzy/setup.bash}"
    if [[ -f "$ros_setup" ]]; then
      # shellcheck disable=SC1090
      . "$ros_setup"
    else
      echo "env.sh: ABS_USE_SYSTEM_ROS=1 but $ros_setup does not exist" >&2
      rc=1
    fi
  else
    local venv="${ABS_VENV:-$repo/.venv}"
    if [[ -x "$venv/bin/python" ]]; then
      export VIRTUAL_ENV="$venv"
      case ":$PATH:" in *":$venv/bin:"*) ;; *) export PATH="$venv/bin:$PATH" ;; esac
      unset PYTHONHOME
      # The venv root is the ament prefix of every ROS package from the wheels (rmw lookup).
      case ":${AMENT_PREFIX_PATH:-}:" in
        *":$venv:"*) ;;
        *) export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
      esac
    else
      echo "env.sh: no venv at $venv; run $repo/scripts/setup.sh first" >&2
      rc=1
    fi
  fi

  if [[ $rc == 0 ]]; then
    if [[ -f "$repo/ros2_ws/install/setup.bash" ]]; then
      # colcon's setup.bash uses unset variables, hence the relaxed options around it.
      # shellcheck disable=SC1091
      . "$repo/ros2_ws/install/setup.bash"
    else
      echo "env.sh: no workspace overlay at $repo/ros2_ws/install; run $repo/scripts/setup.sh first" >&2
      rc=1
    fi
  fi

  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
  export FASTRTPS_DEFAULT_PROFILES_FILE="$repo/scripts/fastdds_profiles.xml"
  if [[ "${ABS_KEEP_ROS_LOG_DIR:-0}" != 1 || -z "${ROS_LOG_DIR:-}" ]]; then
    export ROS_LOG_DIR="$repo/.cache/ros_log"
  fi
  mkdir -p "$ROS_LOG_DIR"
  local compiled_sources
  compiled_sources="$(cat "$repo"/abs_plant/abs_plant/*.py "$repo"/abs_estimator/abs_estimator/*.py \
    "$repo"/abs_controller/abs_controller/*.py | sha256sum)" || rc=1
  export NUMBA_CACHE_DIR="$repo/.cache/numba/${compiled_sources:0:16}"

  [[ $had_pipefail == 1 ]] && set -o pipefail
  [[ $had_u == 1 ]] && set -u
  [[ $had_e == 1 ]] && set -e
  return $rc
}
if _abs_env; then
  unset -f _abs_env
else
  unset -f _abs_env
  return 1 2>/dev/null || exit 1
fi
