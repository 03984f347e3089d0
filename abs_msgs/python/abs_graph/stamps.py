"""Exact conversions between ``builtin_interfaces/Time`` and integer nanoseconds.

Stamps are exact integer nanoseconds, ``t_k = k * T_s``: convert with these (integer arithmetic
only) and pair messages by stamp equality, never by float comparison (docs/design.md §6).
"""

import operator

from builtin_interfaces.msg import Time

from abs_graph.timebase import NS_PER_S

#: Range of ns_to_stamp: Time.sec is int32, Time.nanosec in [0, 1e9).
STAMP_NS_MIN = -(2**31) * NS_PER_S
STAMP_NS_MAX = (2**31 - 1) * NS_PER_S + NS_PER_S - 1


def stamp_to_ns(stamp) -> int:
    """Exact integer nanoseconds of a ``builtin_interfaces/Time`` (anything with sec, nanosec)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """``builtin_interfaces/Time`` for integer nanoseconds ``ns``, exactly (no float on the way).

    Accepts any integer type (int, numpy integers); floats are rejected.  ``Time.sec`` is an
    int32, so the representable range is ``STAMP_NS_MIN <= ns <= STAMP_NS_MAX`` (about +-68
    years); outside it a ValueError is raised.  ``nanosec`` is always in ``[0, 10**9)``.
    """
    if isinstance(ns, bool):
        raise TypeError('ns_to_stamp needs an integer number of nanoseconds, got bool')
    ns = operator.index(ns)  # TypeError for float and other non-integers
    if not STAMP_NS_MIN <= ns <= STAMP_NS_MAX:
        raise ValueError(f'{ns} ns is outside the range of builtin_interfaces/Time')
    sec, nanosec = divmod(ns, NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)
