"""The graph's time base: integer nanoseconds, as ROS stamps are, and their conversions.

One owner, so that every path (headless, nodes, bags, analysis) turns a stamp into
seconds and a rate into a period the same way, to the bit.
"""

from __future__ import annotations

from .errors import RefusedInput

NS_PER_S = 1_000_000_000
#: The latest time a ROS stamp holds (s): builtin_interfaces/Time.sec is an int32.
MAX_STAMP_S = 2**31 - 1
#: The latest time a builtin_interfaces/Time holds: int32 seconds, nanoseconds below 1 s.
MAX_STAMP_NS = MAX_STAMP_S * NS_PER_S + NS_PER_S - 1


def period_ns_of(rate_hz: float) -> int:
    """The control period in integer nanoseconds (ROS stamps are integers)."""
    return int(round(1e9 / rate_hz))


def ns_to_s(t_ns: int) -> float:
    """Seconds from nanoseconds, computed the same way on every path."""
    return t_ns / 1e9


def stamp_ns(stamp) -> int:
    """Nanoseconds of a builtin_interfaces/Time (a header stamp, a clock)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def checked_stamp_ns(stamp) -> int:
    """`stamp_ns` of a stamp received from the graph, which must be a sim time: sec >= 0
    and nanosec < 1e9 (a neighbour's nanosec = 1.01e9 would otherwise read as 1.01 s).

    Raises:
        RefusedInput: kind "stamp", naming both fields.
    """
    if stamp.sec < 0 or stamp.nanosec >= NS_PER_S:
        raise RefusedInput("stamp", f"stamp sec = {stamp.sec}, nanosec = {stamp.nanosec} is "
                                    "no sim time (sec >= 0, nanosec < 1e9)")
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def set_stamp(stamp, t_ns: int) -> None:
    """Write ``t_ns`` into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(int(t_ns), NS_PER_S)
