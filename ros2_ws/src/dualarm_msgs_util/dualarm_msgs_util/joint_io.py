"""sensor_msgs/JointState <-> numpy, always by joint name, never by message order.

Pure helpers (no middleware): they work on rclpy messages and on the Cyclone
backend's generated classes alike. The caller's ``joint_names`` fix the vector
order (arm1 joints then arm2 joints in this project).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np

from .runtime import cdr

_NS = 1_000_000_000


class JointNameError(ValueError):
    """A JointState does not fit the expected joints (names, lengths or values)."""


def _index(joint_names: Sequence[str]) -> dict[str, int]:
    index: dict[str, int] = {}
    for i, n in enumerate(joint_names):
        if n in index:
            raise JointNameError(f"joint name {n!r} listed twice in the expected joints")
        index[n] = i
    return index


def _field(raw: Any, field: str, n: int, required: bool) -> np.ndarray | None:
    values = np.asarray(raw, dtype=np.float64)
    if values.size == 0 and not required:
        return None
    if values.shape != (n,):
        raise JointNameError(
            f"JointState.{field} has {values.size} values for {n} names"
            + ("" if required else " (it may also be empty)"))
    return values


def joint_state_to_arrays(
    msg: Any,
    joint_names: Sequence[str],
    *,
    require: Sequence[str] = ("position", "velocity"),
    allow_extra: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Return ``(q [rad], dq [rad/s], effort [N m], stamp_ns)`` ordered like ``joint_names``.

    Fields in ``require`` must have one value per name; the others may be empty
    (ROS allows that) and then come back as zeros. Raises JointNameError naming
    missing or unknown joints (unknown ones are fine with ``allow_extra``),
    duplicate names, wrong lengths and NaN/inf values.
    """
    stamp = msg.header.stamp
    return _by_name(tuple(msg.name), (msg.position, msg.velocity, msg.effort),
                    int(stamp.sec) * _NS + int(stamp.nanosec), joint_names, require, allow_extra)


def joint_state_bytes_to_arrays(
    data: bytes,
    joint_names: Sequence[str],
    *,
    require: Sequence[str] = ("position", "velocity"),
    allow_extra: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """``joint_state_to_arrays`` of a JointState's CDR bytes (a ``raw=True`` subscription).

    Same checks and results, without building a message object (the hot loop's path).
    """
    try:
        names, position, velocity, effort, stamp_ns, _ = cdr.decode_joint_state_arrays(data)
    except cdr.CdrError as exc:
        raise JointNameError(f"malformed JointState: {exc}") from None
    return _by_name(names, (position, velocity, effort), stamp_ns, joint_names, require,
                    allow_extra)


def _by_name(names: tuple[str, ...], fields: tuple[Any, Any, Any], stamp_ns: int,
             joint_names: Sequence[str], require: Sequence[str],
             allow_extra: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    order = _order(names, tuple(joint_names), allow_extra)
    out = []
    for field, raw in zip(_FIELDS, fields, strict=True):
        values = _field(raw, field, len(names), field in require)
        if values is None:
            out.append(np.zeros(len(joint_names)))
            continue
        picked = values[order]
        if not np.all(np.isfinite(picked)):
            bad = [joint_names[i] for i in np.flatnonzero(~np.isfinite(picked))]
            raise JointNameError(f"JointState.{field} is not finite for joints {bad}")
        out.append(picked)
    return out[0], out[1], out[2], stamp_ns


_FIELDS = ("position", "velocity", "effort")


@functools.lru_cache(maxsize=64)
def _order(names: tuple[str, ...], joint_names: tuple[str, ...], allow_extra: bool) -> np.ndarray:
    """Message index of each expected joint; cached since every message repeats its names
    (errors are raised again each time: lru_cache does not keep exceptions)."""
    want = _index(joint_names)
    got: dict[str, int] = {}
    for i, n in enumerate(names):
        if n in got:
            raise JointNameError(f"JointState names joint {n!r} twice")
        got[n] = i
    missing = [n for n in joint_names if n not in got]
    unknown = [n for n in names if n not in want]
    if missing or (unknown and not allow_extra):
        parts = []
        if missing:
            parts.append(f"missing joints {missing}")
        if unknown and not allow_extra:
            parts.append(f"unknown joints {unknown}")
        raise JointNameError("JointState does not match the expected joints: "
                             + "; ".join(parts))
    order = np.fromiter((got[n] for n in joint_names), dtype=np.intp, count=len(joint_names))
    order.flags.writeable = False
    return order


def _vector(name: str, values: Any, n: int) -> list[float]:
    if values is None:
        return []
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (n,):
        raise JointNameError(f"{name} has {arr.size} values for {n} joint names")
    if not np.all(np.isfinite(arr)):
        raise JointNameError(f"{name} has non-finite values: {arr.tolist()}")
    return arr.tolist()


def arrays_to_joint_state(
    msg_type: type,
    names: Sequence[str],
    q: Any,
    dq: Any = None,
    effort: Any = None,
    stamp_ns: int = 0,
    frame_id: str = "",
) -> Any:
    """Build a JointState of ``msg_type`` (rclpy or Cyclone class); None vectors stay empty."""
    names = [str(n) for n in names]
    _index(names)
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
    msg = msg_type()
    sec, nsec = divmod(int(stamp_ns), _NS)
    msg.header.stamp.sec = sec
    msg.header.stamp.nanosec = nsec
    msg.header.frame_id = frame_id
    msg.name = names
    msg.position = _vector("q", q, len(names))
    msg.velocity = _vector("dq", dq, len(names))
    msg.effort = _vector("effort", effort, len(names))
    return msg


def arrays_to_joint_state_bytes(
    names: Sequence[str],
    q: Any,
    dq: Any = None,
    effort: Any = None,
    stamp_ns: int = 0,
    frame_id: str = "",
) -> bytes:
    """``arrays_to_joint_state`` straight to CDR bytes (publishable on either backend).

    Same checks; the bytes equal those of the message it would build, without building it.
    """
    key = _checked_names(tuple(names))
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
    n = len(key)
    return cdr.encode_joint_state_arrays(key, int(stamp_ns), _array("q", q, n),
                                         _array("dq", dq, n), _array("effort", effort, n),
                                         frame_id)


@functools.lru_cache(maxsize=64)
def _checked_names(names: tuple[Any, ...]) -> tuple[str, ...]:
    out = tuple(str(n) for n in names)
    _index(out)
    return out


_EMPTY = np.empty(0)


def _array(name: str, values: Any, n: int) -> np.ndarray:
    """``_vector`` as a float64 array (empty for None), for the byte encoder."""
    if values is None:
        return _EMPTY
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (n,):
        raise JointNameError(f"{name} has {arr.size} values for {n} joint names")
    if not np.all(np.isfinite(arr)):
        raise JointNameError(f"{name} has non-finite values: {arr.tolist()}")
    return arr
