"""The graph's per-step messages as CDR bytes, without rclpy's message objects on the way.

Why: a typed rclpy subscription deserialises into a C struct and then builds the Python message
(its class imported, ``__init__`` run, a Header and a Time built, every field set by name); a
typed publish reads every field back by name.  That round trip costs tens of microseconds of CPU
per hop (``ring --raw`` against ``ring`` measures it; docs/performance.md), and one lockstep
step makes six such takes and six publishes.  So the nodes subscribe with ``raw=True`` and
publish bytes, and this module turns the bytes into a named tuple and back with one precompiled
``struct`` each way.

What it covers: message types made of a ``std_msgs/Header`` (or a bare ``builtin_interfaces/Time``,
as ``rosgraph_msgs/Clock``) followed by float64 and bool fields, fixed-size float64 arrays
(``double[9]``) and nested messages made of those (``geometry_msgs/Vector3``, ``Quaternion``)
-- every per-step type of the graph, ``sensor_msgs/Imu`` included.  Nested and array fields are
flattened into scalar fields named ``<field>_<member>`` and ``<field>_<index>`` in .msg order
(Imu: ``orientation_x`` ... ``orientation_w``, ``orientation_covariance_0`` ... ``_8``, ...).
The layout is derived from the generated class's field list, so a field added to a .msg file is
picked up, and any other field type is refused when the codec is built.  The bytes are XCDR1,
the encoding rmw_fastrtps uses for ROS 2 types: a 4-byte encapsulation header (little- or
big-endian; both are decoded), then the fields, each aligned to its size relative to the end of
the encapsulation header (a nested message or a fixed array adds no bytes of its own).
``encode`` writes little-endian with the codec's ``frame_id`` (empty unless the codec is built
with one: what every node of the graph but the imu publisher sends); ``decode`` accepts any
``frame_id`` and returns only the stamp.  ``abs_msgs/test/test_wire.py`` holds both directions
to rclpy's own serialiser.
"""

from __future__ import annotations

import importlib
import operator
import re
import struct
from collections import namedtuple
from functools import lru_cache

from abs_graph.timebase import NS_PER_S

__all__ = ['MessageCodec', 'WireFormatError', 'codec_for', 'stamp_ns', 'subscribe_samples']

_CDR_LE = b'\x00\x01\x00\x00'
_ENCAPSULATION = {b'\x00\x00': '>', b'\x00\x01': '<'}  # CDR_BE, CDR_LE (XCDR1)
_SCALARS = {'double': ('d', 8), 'boolean': ('?', 1)}
_STAMPED = {'std_msgs/Header': True, 'builtin_interfaces/Time': False}  # type -> has frame_id
_SEC_MIN, _SEC_MAX = -(2**31), 2**31 - 1
_STAMP = {order: struct.Struct(order + 'iI') for order in '<>'}   # sec, nanosec
_UINT32 = {order: struct.Struct(order + 'I') for order in '<>'}
_FIXED_ARRAY = re.compile(r'(double)\[(\d+)\]$')   # 'double[9]'; bounded/unbounded are refused


def _flat_fields(type_name: str, fields, prefix: str = '') -> list[tuple[str, str]]:
    """(flat name, scalar kind) of ``fields`` ((name, rosidl kind) pairs of ``type_name``),
    nested messages and fixed arrays flattened (see the module docstring); TypeError names
    every field that is not supported.
    """
    flat, unsupported = [], []
    for name, kind in fields:
        array = _FIXED_ARRAY.match(kind)
        nested = _message_class(kind) if '/' in kind and kind not in _STAMPED else None
        if kind in _SCALARS:
            flat.append((prefix + name, kind))
        elif array:
            flat.extend((f'{prefix}{name}_{index}', array[1]) for index in range(int(array[2])))
        elif nested is not None:
            flat.extend(_flat_fields(type_name, nested.get_fields_and_field_types().items(),
                                     f'{prefix}{name}_'))
        else:
            unsupported.append(f'{prefix}{name} ({kind})')
    if unsupported:
        raise TypeError(f'{type_name}: fields {", ".join(unsupported)} are not float64, bool, '
                        'fixed float64 arrays or messages of those')
    return flat


def _message_class(kind: str):
    """The generated class of rosidl kind ``package/Name``, or None if it does not import."""
    package, _, type_name = kind.partition('/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), type_name)
    except (ImportError, AttributeError):
        return None


def stamp_ns(data: bytes) -> int:
    """Stamp (exact integer ns) of the CDR of any message whose first field is a
    builtin_interfaces/Time or a std_msgs/Header -- every topic of the graph, /diagnostics and
    run_status included (what the recorder logs each message at).  The byte order is the
    encapsulation's low bit; the rest of the message is not looked at.
    """
    sec, nanosec = _STAMP['<' if data[1] & 0x01 else '>'].unpack_from(data, 4)
    return sec * NS_PER_S + nanosec


class WireFormatError(ValueError):
    """Bytes that are not the CDR of the codec's message type."""


class MessageCodec:
    """CDR encode/decode of one message type: a stamp, then float64/bool fields.

    Args:
        msg_class: the generated rclpy message class (e.g. ``abs_msgs.msg.WheelState``); only
            its field list is used.
        frame_id: the ``header.frame_id`` that ``encode`` writes (ASCII, no NUL; a message
            without a Header takes none).

    Attributes:
        type_name: the class name, for messages.
        field_names: the fields after the header, flattened (module docstring), in .msg order.
        Sample: the named tuple ``decode`` returns: ``stamp_ns`` (exact integer ns) and then
            ``field_names``.
    """

    def __init__(self, msg_class, frame_id: str = ''):
        fields = list(msg_class.get_fields_and_field_types().items())
        self.type_name = msg_class.__name__
        if not fields or fields[0][1] not in _STAMPED:
            raise TypeError(f'{self.type_name}: the first field must be a std_msgs/Header or '
                            'a builtin_interfaces/Time')
        self._has_frame_id = _STAMPED[fields[0][1]]
        if frame_id and not self._has_frame_id:
            raise TypeError(f'{self.type_name} has no header.frame_id to write {frame_id!r} to')
        if '\0' in frame_id or not frame_id.isascii():
            raise ValueError(f'{self.type_name}: frame_id {frame_id!r} must be ASCII without NUL')
        flat = _flat_fields(self.type_name, fields[1:])
        self.field_names = tuple(name for name, _ in flat)
        self._kinds = tuple(_SCALARS[kind] for _, kind in flat)
        self._frame_id = frame_id.encode('ascii') + b'\0'
        self.Sample = namedtuple(f'{self.type_name}Sample', ('stamp_ns',) + self.field_names)
        self._make = self.Sample._make
        # The fields' padding depends only on where they start modulo 8.
        self._fields = {(order, start): struct.Struct(order + self._fields_format(start))
                        for order in '<>' for start in range(8)}
        # Body (after the encapsulation header): sec, nanosec, then frame_id as its length
        # (NUL included) and its bytes.
        length = len(self._frame_id)
        fields_start = 8 + 4 + length if self._has_frame_id else 8
        self._encode_struct = struct.Struct(
            '<iI' + (f'I{length}s' if self._has_frame_id else '')
            + self._fields_format(fields_start))

    def _fields_format(self, start: int) -> str:
        """struct format (no byte order) of the fields starting at body offset ``start``."""
        parts = []
        offset = start
        for code, size in self._kinds:
            padding = -offset % size
            parts.append('x' * padding + code)
            offset += padding + size
        return ''.join(parts)

    def decode(self, data: bytes):
        """``Sample(stamp_ns, *fields)`` of CDR ``data``; WireFormatError if it is not this
        type's CDR (too short, unknown encapsulation, frame_id not terminated).
        """
        order = _ENCAPSULATION.get(bytes(data[:2]))
        if order is None:
            raise WireFormatError(f'{self.type_name}: unknown CDR encapsulation '
                                  f'{bytes(data[:4]).hex() or "(empty)"}')
        try:
            sec, nanosec = _STAMP[order].unpack_from(data, 4)
            offset = 12
            if self._has_frame_id:
                (length,) = _UINT32[order].unpack_from(data, offset)
                end = offset + 4 + length
                if length == 0 or end > len(data) or data[end - 1] != 0:
                    raise WireFormatError(f'{self.type_name}: malformed header.frame_id')
                offset = end
            values = self._fields[order, (offset - 4) % 8].unpack_from(data, offset)
        except struct.error as error:
            raise WireFormatError(f'{self.type_name}: {len(data)} bytes are too few: '
                                  f'{error}') from None
        return self._make((sec * NS_PER_S + nanosec,) + values)

    def encode(self, stamp_ns: int, *values) -> bytes:
        """Little-endian CDR of a message stamped ``stamp_ns`` (integer ns, in the range of
        builtin_interfaces/Time) with ``values`` in ``field_names`` order and the codec's
        frame_id.
        """
        if len(values) != len(self.field_names):
            raise TypeError(f'{self.type_name}: {len(values)} values for the fields '
                            f'{", ".join(self.field_names)}')
        sec, nanosec = divmod(operator.index(stamp_ns), NS_PER_S)  # TypeError for a float
        if not _SEC_MIN <= sec <= _SEC_MAX:
            raise ValueError(f'{stamp_ns} ns is outside the range of builtin_interfaces/Time')
        try:
            if self._has_frame_id:
                return _CDR_LE + self._encode_struct.pack(sec, nanosec, len(self._frame_id),
                                                          self._frame_id, *values)
            return _CDR_LE + self._encode_struct.pack(sec, nanosec, *values)
        except struct.error as error:
            raise TypeError(f'{self.type_name}: {error}') from None


@lru_cache(maxsize=None)
def codec_for(msg_class, frame_id: str = '') -> MessageCodec:
    """The (shared) codec of a message class (writing ``frame_id``)."""
    return MessageCodec(msg_class, frame_id)


def subscribe_samples(node, msg_class, topic: str, callback, qos):
    """A raw subscription of ``topic`` whose ``callback`` gets ``codec_for(msg_class).decode``
    of each message.  Bytes that do not decode (only a publisher writing raw bytes of the wrong
    layout can send them: DDS matches types by their hash) are dropped with an error logged once.
    Returns the rclpy Subscription.
    """
    decode = codec_for(msg_class).decode
    logger = node.get_logger()

    def on_data(data: bytes) -> None:
        try:
            sample = decode(data)
        except WireFormatError as error:
            logger.error(f'{topic}: dropped a message that does not decode: {error}', once=True)
            return
        callback(sample)

    return node.create_subscription(msg_class, topic, on_data, qos, raw=True)
