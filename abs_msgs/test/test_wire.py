"""abs_graph.wire: the nodes' CDR codec against rclpy's own serialiser, both directions."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings, strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from abs_graph import stamps
from abs_graph.wire import MessageCodec, WireFormatError, codec_for, stamp_ns
from abs_msgs.msg import BrakeCommand, PlantState, RoadEstimate, RunStatus, SlipReference, \
    WheelState

pytestmark = pytest.mark.unit

PER_STEP_TYPES = [WheelState, RoadEstimate, SlipReference, BrakeCommand, PlantState, Clock]
STAMPS_NS = st.integers(stamps.STAMP_NS_MIN, stamps.STAMP_NS_MAX)
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


def typed(msg_class, stamp_ns: int, values: tuple, frame_id: str = ""):
    msg = msg_class()
    if hasattr(msg, "header"):
        msg.header.stamp = stamps.ns_to_stamp(stamp_ns)
        msg.header.frame_id = frame_id
    else:
        msg.clock = stamps.ns_to_stamp(stamp_ns)
    for name, value in zip(codec_for(msg_class).field_names, values):
        setattr(msg, name, value)
    return msg


def values_for(msg_class):
    """A strategy of field values (bool for bool fields, any float64 otherwise)."""
    codec = codec_for(msg_class)
    kinds = msg_class.get_fields_and_field_types()
    return st.tuples(*(st.booleans() if kinds[name] == "boolean" else ANY_FLOAT
                       for name in codec.field_names))


def same(a, b) -> bool:
    """Equal as float64 bit patterns (NaN == NaN) or as bools."""
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    return struct.pack("<d", a) == struct.pack("<d", b)


@pytest.mark.parametrize("msg_class", PER_STEP_TYPES, ids=lambda c: c.__name__)
def test_encode_is_rclpys_serialisation_but_for_the_padding(msg_class):
    # With an empty frame_id, bytes 17-19 pad its NUL to the first float64; Fast-CDR leaves
    # them uninitialised, the codec writes zeros.  Every other byte is rclpy's.
    padding = slice(17, 20) if hasattr(msg_class(), "header") else slice(0, 0)

    @settings(max_examples=150, deadline=None)
    @given(stamp_ns=STAMPS_NS, values=values_for(msg_class))
    def check(stamp_ns, values):
        encoded = codec_for(msg_class).encode(stamp_ns, *values)
        reference = bytearray(serialize_message(typed(msg_class, stamp_ns, values)))
        assert encoded[padding] == bytes(len(reference[padding]))
        reference[padding] = encoded[padding]
        assert encoded == bytes(reference)
        back = deserialize_message(encoded, msg_class)
        assert stamps.stamp_to_ns(back.header.stamp if hasattr(back, "header")
                                  else back.clock) == stamp_ns
        assert all(same(getattr(back, name), value)
                   for name, value in zip(codec_for(msg_class).field_names, values))
    check()


@pytest.mark.parametrize("msg_class", PER_STEP_TYPES, ids=lambda c: c.__name__)
def test_decode_reads_rclpys_serialisation_whatever_the_frame_id(msg_class):
    has_header = hasattr(msg_class(), "header")

    @settings(max_examples=150, deadline=None)
    @given(stamp_ns=STAMPS_NS, values=values_for(msg_class),
           frame_id=st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=40)
           if has_header else st.just(""))
    def check(stamp_ns, values, frame_id):
        sample = codec_for(msg_class).decode(serialize_message(
            typed(msg_class, stamp_ns, values, frame_id)))
        assert sample.stamp_ns == stamp_ns
        assert all(same(a, b) for a, b in zip(sample[1:], values))
    check()


def test_decode_reads_big_endian_cdr():
    little = codec_for(RoadEstimate).encode(1_500_000_123, 0.425, 27.5, True)
    # The same message as a big-endian writer sends it: CDR_BE, every field byte-swapped.
    big = (b"\x00\x00\x00\x00" + struct.pack(">iII1s", 1, 500_000_123, 1, b"")
           + b"\x00" * 3 + struct.pack(">dd?", 0.425, 27.5, True))
    assert codec_for(RoadEstimate).decode(big) == codec_for(RoadEstimate).decode(little)
    assert codec_for(RoadEstimate).decode(big) == (1_500_000_123, 0.425, 27.5, True)


@settings(max_examples=100, deadline=None)
@given(stamp=STAMPS_NS, frame_id=st.text(max_size=10).filter(lambda text: "\0" not in text))
def test_stamp_ns_reads_any_header_first_message(stamp, frame_id):
    # The recorder's log time: also the types the codec refuses (strings, integers after it).
    status = RunStatus(detail="x" * 7, steps=3)
    status.header.stamp, status.header.frame_id = stamps.ns_to_stamp(stamp), frame_id
    assert stamp_ns(serialize_message(status)) == stamp
    assert stamp_ns(serialize_message(typed(Clock, stamp, ()))) == stamp


def test_decoded_samples_name_their_fields():
    sample = codec_for(WheelState).decode(codec_for(WheelState).encode(7, 1.0, 2.0, 3.0))
    assert (sample.stamp_ns, sample.omega, sample.brake_pressure, sample.vehicle_speed) == \
        (7, 1.0, 2.0, 3.0)


@pytest.mark.parametrize("data, match", [
    (b"", "unknown CDR encapsulation"),
    (b"\x00\x07\x00\x00" + bytes(40), "unknown CDR encapsulation 00070000"),  # XCDR2, not XCDR1
    (b"\x00\x01\x00\x00" + bytes(10), "too few"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 0) + bytes(32), "frame_id"),  # length 0
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 99) + bytes(32), "frame_id"),  # past the end
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 2) + b"ab" + bytes(30), "frame_id"),  # no NUL
])
def test_bytes_that_are_not_the_types_cdr_raise_naming_the_type(data, match):
    with pytest.raises(WireFormatError, match=match) as error:
        codec_for(WheelState).decode(data)
    assert "WheelState" in str(error.value)


def test_truncated_message_raises():
    data = codec_for(PlantState).encode(0, *([1.0] * 8))
    with pytest.raises(WireFormatError, match="too few"):
        codec_for(PlantState).decode(data[:-1])


def test_encode_refuses_wrong_values_and_stamps():
    codec = codec_for(WheelState)
    with pytest.raises(TypeError, match="2 values for the fields omega, brake_pressure"):
        codec.encode(0, 1.0, 2.0)
    with pytest.raises(TypeError):
        codec.encode(0.5, 1.0, 2.0, 3.0)  # a float stamp: stamps are integer ns
    with pytest.raises(ValueError, match="outside the range"):
        codec.encode(stamps.STAMP_NS_MAX + 1, 1.0, 2.0, 3.0)
    with pytest.raises(TypeError, match="WheelState"):
        codec.encode(0, 1.0, "2", 3.0)
    assert math.isnan(codec.decode(codec.encode(0, math.nan, 0.0, 0.0)).omega)


def test_a_type_with_other_fields_is_refused_when_the_codec_is_built():
    with pytest.raises(TypeError, match=r"steps \(uint64\).*detail \(string\)"):
        MessageCodec(RunStatus)


# --- sensor_msgs/Imu: nested messages, fixed double[9] arrays, a non-empty frame_id -------------
IMU_FRAME = "base_link"


def imu_message(stamp_ns: int, values: tuple, frame_id: str) -> Imu:
    """An Imu whose fields, flattened in the codec's order, are ``values``."""
    msg = Imu()
    msg.header.stamp = stamps.ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    values = iter(values)
    for vector in ("orientation", "angular_velocity", "linear_acceleration"):
        part = getattr(msg, vector)
        for axis in ("xyzw" if vector == "orientation" else "xyz"):
            setattr(part, axis, next(values))
        setattr(msg, f"{vector}_covariance", [next(values) for _ in range(9)])
    return msg


def test_imu_flattens_into_37_named_float64_fields_in_msg_order():
    names = codec_for(Imu).field_names
    assert len(names) == 4 + 9 + 3 + 9 + 3 + 9
    assert names[:5] == ("orientation_x", "orientation_y", "orientation_z", "orientation_w",
                         "orientation_covariance_0")
    assert names[13] == "angular_velocity_x" and names[-10] == "linear_acceleration_z"
    assert names[-1] == "linear_acceleration_covariance_8"


@pytest.mark.parametrize("frame_id", ["", IMU_FRAME, "abc"])
def test_imu_encode_is_rclpys_serialisation_both_ways(frame_id):
    codec = MessageCodec(Imu, frame_id)
    # The frame_id's NUL ends at 16 + len + 1; Fast-CDR leaves the padding to the first
    # float64 uninitialised, the codec writes zeros.
    end = 16 + len(frame_id) + 1
    padding = slice(end, end + (-(end - 4) % 8))

    @settings(max_examples=100, deadline=None)
    @given(stamp_ns=STAMPS_NS, values=st.tuples(*[ANY_FLOAT] * len(codec.field_names)))
    def check(stamp_ns, values):
        encoded = codec.encode(stamp_ns, *values)
        reference = bytearray(serialize_message(imu_message(stamp_ns, values, frame_id)))
        assert encoded[padding] == bytes(len(reference[padding]))
        reference[padding] = encoded[padding]
        assert encoded == bytes(reference)
        back = deserialize_message(encoded, Imu)
        assert back.header.frame_id == frame_id
        assert stamps.stamp_to_ns(back.header.stamp) == stamp_ns
        again = codec.decode(serialize_message(back))
        assert again.stamp_ns == stamp_ns
        assert all(same(a, b) for a, b in zip(again[1:], values))
    check()


def test_a_frame_id_must_be_ascii_without_nul_and_needs_a_header():
    with pytest.raises(ValueError, match="frame_id"):
        MessageCodec(Imu, "a\0b")
    with pytest.raises(ValueError, match="frame_id"):
        MessageCodec(Imu, "büro")
    with pytest.raises(TypeError, match="Clock has no header.frame_id"):
        MessageCodec(Clock, IMU_FRAME)
