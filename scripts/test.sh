#!/usr/bin/env bash
# Run the test suite:  scripts/test.sh [pytest args...]      e.g. scripts/test.sh -k roundtrip -x
#
# 1. scripts/setup.sh (a ~1 s no-op when nothing changed; otherwise installs/builds what changed)
# 2. sources scripts/env.sh (venv + overlay, LOCALHOST discovery, ROS_LOG_DIR in .cache/)
# 3. python -m pytest from the venv, with a per-test timeout (pytest-timeout; default 300 s,
#    ABS_TEST_TIMEOUT=<s> or --timeout=<s> to change), extra arguments passed through.
# Afterwards `fastdds shm clean` removes shared-memory segments of DDS processes that died
# (only those whose owner is gone). The exit status is pytest's.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

"$REPO/scripts/setup.sh"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
cd "$REPO"

rc=0
python -m pytest --timeout="${ABS_TEST_TIMEOUT:-300}" "$@" || rc=$?
fastdds shm clean >/dev/null 2>&1 || true
exit $rc
