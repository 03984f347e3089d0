#!/usr/bin/env bash
# Run the ABS graph on one scenario and record it:
#   scripts/run_stack.sh SCENARIO [--out DIR] [--no-plots] [--ros-args-file YAML]
# Sets the workspace up on first use (scripts/setup.sh is a fast no-op afterwards).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$repo/scripts/setup.sh" >/dev/null
# shellcheck source=scripts/env.sh
. "$repo/scripts/env.sh"
exec "$repo/ros2_ws/install/abs_stack/lib/abs_stack/run_stack" "$@"
