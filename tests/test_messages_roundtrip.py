"""Every abs_msgs type survives a trip through another process with every field intact.

The expected field lists below are the interface contract (docs/design.md §6 and the brief of
abs_msgs): a dropped, renamed, retyped or reordered field, or a new message type without an
entry here, fails the test.
"""

import pytest

from support.ros_harness import HELPERS, INSTALL

HEADER = 'std_msgs/Header'
EXPECTED_FIELDS = {
    'WheelState': {
        'header': HEADER, 'omega': 'double', 'brake_pressure': 'double',
        'vehicle_speed': 'double'},
    'RoadEstimate': {
        'header': HEADER, 'theta_hat': 'double', 'vehicle_speed_hat': 'double',
        'valid': 'boolean'},
    'SpeedEstimate': {
        'header': HEADER, 'vehicle_speed': 'double', 'vehicle_speed_std': 'double',
        'slip_scale': 'double', 'valid': 'boolean'},
    'SlipReference': {'header': HEADER, 'slip_ratio': 'double'},
    'BrakeCommand': {'header': HEADER, 'pressure_rate': 'double'},
    'PlantState': {
        'header': HEADER, 'vehicle_speed': 'double', 'omega': 'double', 'slip_ratio': 'double',
        'bristle_deflection': 'double', 'brake_pressure': 'double', 'theta': 'double',
        'friction_coefficient': 'double', 'distance': 'double'},
    'RunStatus': {
        'header': HEADER, 'steps': 'uint64', 'reason': 'uint8', 'detail': 'string',
        'sim_time': 'double'},
}
EXPECTED_TOPICS = {
    'WheelState': 'wheel_state', 'RoadEstimate': 'road_estimate',
    'SpeedEstimate': 'speed_estimate',
    'SlipReference': 'slip_reference', 'BrakeCommand': 'brake_command',
    'PlantState': 'plant_state', 'RunStatus': 'run_status',
}


def _value(type_name: str, msg_index: int, field_index: int):
    """A distinct value per (message, field), exercising the full width of each type."""
    if type_name == 'double':
        # Not representable in float32, distinct everywhere, with a sign change.
        return (-1) ** field_index * (100.0 * (msg_index + 1) + field_index + 0.1234567890123456)
    if type_name == 'boolean':
        return True  # the default is False
    if type_name == 'uint64':
        return 2 ** 63 + 1000 * msg_index + field_index  # needs all 64 bits
    if type_name == 'uint8':
        return 2  # REASON_ERROR, not the default 0
    if type_name == 'string':
        return f'field {field_index} of message {msg_index}: brake_command silent, μ ≈ 0.17'
    raise AssertionError(f'no test value for field type {type_name}')


def _filled(msg_type, msg_index: int):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    msg = msg_type()
    for field_index, (name, type_name) in enumerate(msg_type.get_fields_and_field_types().items()):
        if name == 'header':
            value = Header(stamp=Time(sec=1_700_000_000 + msg_index,
                                      nanosec=999_999_990 + msg_index),
                           frame_id=f'frame_{msg_type.__name__}')
        else:
            value = _value(type_name, msg_index, field_index)
        setattr(msg, name, value)
    return msg


@pytest.mark.unit
def test_interface_matches_the_contract():
    """Field names, types and order of every message, the message set, the RunStatus enum."""
    from abs_graph import topology
    from abs_msgs import msg as abs_msg

    installed = sorted(p.stem for p in (INSTALL / 'abs_msgs/share/abs_msgs/msg').glob('*.msg'))
    assert installed == sorted(EXPECTED_FIELDS), 'abs_msgs message set changed: update the contract'
    for name, fields in EXPECTED_FIELDS.items():
        actual = getattr(abs_msg, name).get_fields_and_field_types()
        assert list(actual.items()) == list(fields.items()), name
    assert (abs_msg.RunStatus.REASON_STOPPED, abs_msg.RunStatus.REASON_TIME_LIMIT,
            abs_msg.RunStatus.REASON_ERROR) == (0, 1, 2)
    for name, topic in EXPECTED_TOPICS.items():
        assert getattr(topology, topic.upper()).name == topic
    assert topology.CLOCK.name == '/clock'


@pytest.mark.graph
def test_every_message_round_trips_through_another_process(ros_graph):
    from abs_msgs import msg as abs_msg

    echo = ros_graph.start(HELPERS / 'echo_node.py', name='echo')
    types = {name: getattr(abs_msg, name) for name in EXPECTED_FIELDS}
    publishers, inboxes = {}, {}
    for name, msg_type in types.items():
        topic = EXPECTED_TOPICS[name]
        publishers[name] = ros_graph.publisher(msg_type, topic)
        subscription, inboxes[name] = ros_graph.collect(msg_type, topic + '_echo')
        ros_graph.wait_for_endpoint(topic, 'abs_echo', 'subscription', timeout=20.0)
        ros_graph.wait_for_endpoint(topic + '_echo', 'abs_echo', 'publisher', timeout=20.0)
        ros_graph.wait_for_publishers(subscription, 1, timeout=20.0)
    for name, pub in publishers.items():
        ros_graph.wait_for_subscribers(pub, 1, timeout=20.0)

    sent = {name: _filled(msg_type, i) for i, (name, msg_type) in enumerate(types.items())}
    for name, message in sent.items():
        publishers[name].publish(message)
    ros_graph.spin_until(lambda: all(inboxes[n] for n in sent), timeout=20.0,
                         what=lambda: f'echoes of {[n for n in sent if not inboxes[n]]}')

    for name, message in sent.items():
        assert len(inboxes[name]) == 1, f'{name}: expected one echo, got {len(inboxes[name])}'
        got = inboxes[name][0]
        for field_name in EXPECTED_FIELDS[name]:
            want, have = getattr(message, field_name), getattr(got, field_name)
            if field_name == 'header':
                assert (have.stamp.sec, have.stamp.nanosec, have.frame_id) == \
                    (want.stamp.sec, want.stamp.nanosec, want.frame_id), f'{name}.header'
            else:
                assert type(have) is type(want) and have == want, f'{name}.{field_name}'
        assert got == message, name  # generated __eq__ compares every slot

    assert echo.alive()
    assert ros_graph.stop(echo) == 0, echo.logs()

