"""scripts/env.sh and the abs_graph contract: discovery, log and cache dirs, imports, QoS, exact
stamps."""

import json
import re
import subprocess
from pathlib import Path

from hypothesis import given, strategies as st
import pytest

from support.ros_harness import REPO

# What a fresh shell prints after sourcing env.sh under `set -euo pipefail` from another cwd.
_PROBE = r'''
set -euo pipefail
cd "$1"
. "$2"
echo "OPTIONS=$-"
shopt -qo pipefail && echo PIPEFAIL=on
python - <<'EOF'
import json, os
import rclpy, abs_msgs.msg, abs_graph
print('JSON=' + json.dumps({k: os.environ.get(k) for k in (
    'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', 'RMW_IMPLEMENTATION', 'ABS_REPO',
    'NUMBA_CACHE_DIR', 'FASTRTPS_DEFAULT_PROFILES_FILE')} | {
    'abs_graph': abs_graph.__file__, 'abs_msgs': abs_msgs.msg.__file__}))
EOF
'''


def _fresh_bash(cwd, env_sh):
    """bash with a minimal environment (nothing inherited from this venv'd pytest process)."""
    env = {'HOME': str(REPO), 'PATH': '/usr/local/bin:/usr/bin:/bin', 'LANG': 'C.UTF-8'}
    return subprocess.run(['bash', '-c', _PROBE, 'probe', str(cwd), str(env_sh)], env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.graph
@pytest.mark.parametrize('cwd, env_sh', [
    ('/', REPO / 'scripts' / 'env.sh'),           # absolute path, unrelated cwd
    (REPO / 'tests', '../scripts/env.sh'),        # relative path
])
def test_env_sh_in_a_fresh_strict_shell(cwd, env_sh):
    result = _fresh_bash(cwd, env_sh)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    options = next(line for line in lines if line.startswith('OPTIONS='))
    assert 'e' in options and 'u' in options, 'env.sh must restore the caller\'s -e and -u'
    assert 'PIPEFAIL=on' in lines
    values = json.loads(next(line for line in lines if line.startswith('JSON='))[5:])
    assert values['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert values['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert values['ABS_REPO'] == str(REPO)
    profiles = Path(values['FASTRTPS_DEFAULT_PROFILES_FILE'])
    assert profiles == REPO / 'scripts' / 'fastdds_profiles.xml'
    assert '<heartbeatPeriod>' in profiles.read_text()
    log_dir = values['ROS_LOG_DIR']
    assert log_dir == str(REPO / '.cache' / 'ros_log')
    assert (REPO / '.cache' / 'ros_log').is_dir()
    numba_cache = Path(values['NUMBA_CACHE_DIR'])
    assert numba_cache.parent == REPO / '.cache' / 'numba'
    assert re.fullmatch('[0-9a-f]{16}', numba_cache.name), 'a digest of the compiled sources'
    for folder in (log_dir, values['NUMBA_CACHE_DIR']):
        ignored = subprocess.run(['git', '-C', str(REPO), 'check-ignore', '-q', folder])
        assert ignored.returncode == 0, f'{folder} must be git-ignored'
    overlay = str(REPO / 'ros2_ws' / 'install' / 'abs_msgs')
    assert values['abs_graph'].startswith(overlay) and values['abs_msgs'].startswith(overlay)


@pytest.mark.graph
def test_env_sh_fails_clearly_without_a_venv(tmp_path):
    env = {'HOME': str(tmp_path), 'PATH': '/usr/bin:/bin', 'ABS_VENV': str(tmp_path / 'none')}
    script = f'set -euo pipefail; . {REPO}/scripts/env.sh; echo SHOULD-NOT-GET-HERE'
    result = subprocess.run(['bash', '-c', script], env=env, capture_output=True, text=True,
                            timeout=60)
    assert result.returncode != 0
    assert 'SHOULD-NOT-GET-HERE' not in result.stdout
    assert 'scripts/setup.sh' in result.stderr


@pytest.mark.unit
def test_graph_qos_is_reliable_volatile_keep_last_10_or_more():
    from abs_graph.qos import GRAPH_QOS_DEPTH, graph_qos, recorder_qos
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    qos = graph_qos()
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.durability == DurabilityPolicy.VOLATILE
    assert qos.history == HistoryPolicy.KEEP_LAST
    assert qos.depth == GRAPH_QOS_DEPTH >= 10

    rec = recorder_qos()
    assert rec.reliability == ReliabilityPolicy.RELIABLE
    assert rec.durability == DurabilityPolicy.VOLATILE
    assert rec.history == HistoryPolicy.KEEP_ALL


@pytest.mark.unit
def test_topic_names():
    from abs_graph import topology

    assert (topology.WHEEL_STATE.name, topology.ROAD_ESTIMATE.name, topology.SLIP_REFERENCE.name,
            topology.BRAKE_COMMAND.name, topology.PLANT_STATE.name, topology.RUN_STATUS.name,
            topology.CLOCK.name) == ('wheel_state', 'road_estimate', 'slip_reference',
                                 'brake_command', 'plant_state', 'run_status', '/clock')


@pytest.mark.unit
@given(st.integers(min_value=0, max_value=(2**31 - 1) * 10**9 + 10**9 - 1))
def test_stamp_round_trip_is_exact(ns):
    from abs_graph import stamps

    assert stamps.STAMP_NS_MAX == (2**31 - 1) * 10**9 + 10**9 - 1
    stamp = stamps.ns_to_stamp(ns)
    assert 0 <= stamp.nanosec < 10**9
    assert stamp.sec * 10**9 + stamp.nanosec == ns
    back = stamps.stamp_to_ns(stamp)
    assert type(back) is int and back == ns


@pytest.mark.unit
@given(st.integers(min_value=(2**31) * 10**9, max_value=2**62))
def test_stamps_beyond_int32_seconds_are_rejected(ns):
    # builtin_interfaces/Time.sec is int32: 2**62 ns (146 years) does not fit; never wrap.
    from abs_graph import stamps

    with pytest.raises(ValueError):
        stamps.ns_to_stamp(ns)


@pytest.mark.unit
def test_stamp_conversions_reject_floats_and_accept_numpy_ints():
    from abs_graph import stamps
    import numpy as np

    with pytest.raises(TypeError):
        stamps.ns_to_stamp(1.0)
    with pytest.raises(TypeError):
        stamps.ns_to_stamp(True)
    k = np.int64(123_456)
    assert stamps.stamp_to_ns(stamps.ns_to_stamp(k * 1_000_000)) == 123_456_000_000
    # t_k = k * T_s stays exact far beyond float64's 2**53 ns (~104 days):
    big = 2**60 + 1
    assert stamps.stamp_to_ns(stamps.ns_to_stamp(big)) == big


@pytest.mark.unit
def test_stamp_survives_serialization():
    from abs_graph import stamps
    from abs_msgs.msg import WheelState
    from rclpy.serialization import deserialize_message, serialize_message

    ns = 2**60 + 987_654_321
    msg = WheelState()
    msg.header.stamp = stamps.ns_to_stamp(ns)
    back = deserialize_message(serialize_message(msg), WheelState)
    assert stamps.stamp_to_ns(back.header.stamp) == ns
