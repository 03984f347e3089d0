#!/usr/bin/env bash
# Replay a recorded run, or re-simulate the estimator, mapping and controller on its wheel_state:
#
#   scripts/replay.sh BAG [--rate R] [--topics T ...] [--loop] [--start-offset S]
#                         [--wait-for-subscribers N] [--start-timeout S] [--ros-args ...]
#   scripts/replay.sh BAG --resim [--out DIR] [--ros-args-file YAML] [--answer-timeout S]
#
# Every option and the exit codes: scripts/replay.sh --help (the Python is the abs_stack.replay package).
# On a fresh clone it runs scripts/setup.sh first (its output goes to stderr).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# env.sh fails (returns 1) when the venv or the workspace overlay is missing: set up, then retry.
# shellcheck source=scripts/env.sh
if ! . "$REPO/scripts/env.sh" 2>/dev/null; then
  "$REPO/scripts/setup.sh" >&2
  # shellcheck source=scripts/env.sh
  . "$REPO/scripts/env.sh"
fi
exec "$REPO/ros2_ws/install/abs_stack/lib/abs_stack/replay" "$@"
