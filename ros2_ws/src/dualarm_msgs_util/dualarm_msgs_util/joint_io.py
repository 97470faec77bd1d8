"""sensor_msgs/JointState <-> numpy, always by joint name, never by message order.

Pure helpers (no middleware calls): they take and build rclpy (rosidl) messages.
The caller's ``joint_names`` fix the vector order (arm1 joints then arm2 joints in
this project).
"""

from __future__ import annotations

import functools
from array import array
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import stamps
from .errors import RefusedInput

#: A JointState naming more joints than this is refused before a name is read (a
#: message naming a million joints would cost its reader tens of milliseconds).
MAX_NAMES = 1024


class JointNameError(RefusedInput):
    """A JointState does not fit the expected joints (names, lengths or values); `kind`
    says which: "joint names", "length", "non-finite" or "stamp"."""

    def __init__(self, message: str, kind: str = "joint names") -> None:
        super().__init__(kind, message)


def all_finite(values: np.ndarray) -> bool:
    """np.all(np.isfinite(values)), at half its cost on a few values (it runs for every
    field of every message): the array method skips np.all's Python wrapper."""
    return bool(np.isfinite(values).all())


def _index(joint_names: Sequence[str]) -> dict[str, int]:
    index: dict[str, int] = {}
    for i, n in enumerate(joint_names):
        if n in index:
            raise JointNameError(f"joint name {n!r} listed twice in the expected joints")
        index[n] = i
    return index


def _field(raw: Any, field: str, n: int, required: bool) -> np.ndarray | None:
    size = len(raw)  # before any copy: a field of a million values is refused at once
    if size == 0 and not required:
        return None
    if size != n:
        raise JointNameError(
            f"JointState.{field} has {size} values for {n} names"
            + ("" if required else " (it may also be empty)"), "length")
    return np.asarray(raw, dtype=np.float64)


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
    count = len(msg.name)
    if count > MAX_NAMES:
        raise JointNameError(f"JointState names {count} joints, expected "
                             f"{len(joint_names)} (at most {MAX_NAMES} are read)", "length")
    try:
        t_ns = stamps.checked_stamp_ns(stamp)
    except RefusedInput as exc:
        raise JointNameError(f"JointState {exc}", "stamp") from None
    return _by_name(tuple(msg.name), (msg.position, msg.velocity, msg.effort),
                    t_ns, joint_names, require, allow_extra)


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
        if not all_finite(picked):
            bad = [joint_names[i] for i in np.flatnonzero(~np.isfinite(picked))]
            raise JointNameError(f"JointState.{field} is not finite for joints {bad}",
                                 "non-finite")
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


def arrays_to_joint_state(
    msg_type: type,
    names: Sequence[str],
    q: Any,
    dq: Any = None,
    effort: Any = None,
    stamp_ns: int = 0,
    frame_id: str = "",
) -> Any:
    """Build a ``msg_type`` (sensor_msgs/JointState) message; None vectors stay empty.

    Vectors go in as ``array('d')``, the type rosidl keeps them in, so building a
    message costs one copy per field. Raises JointNameError for a duplicate name, a
    wrong length or a non-finite value, ValueError for a negative stamp.
    """
    key = _checked_names(tuple(names))
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
    n = len(key)
    msg = msg_type()
    stamp = msg.header.stamp
    stamps.set_stamp(stamp, stamp_ns)
    if frame_id:
        msg.header.frame_id = frame_id
    msg.name = list(key)
    msg.position = _doubles("q", q, n)
    msg.velocity = _doubles("dq", dq, n)
    msg.effort = _doubles("effort", effort, n)
    return msg


@functools.lru_cache(maxsize=64)
def _checked_names(names: tuple[Any, ...]) -> tuple[str, ...]:
    out = tuple(str(n) for n in names)
    _index(out)
    return out


def _doubles(name: str, values: Any, n: int) -> array:
    """A finite float64 vector of length ``n`` as ``array('d')`` (empty for None)."""
    out = array("d")
    if values is None:
        return out
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (n,):
        raise JointNameError(f"{name} has {arr.size} values for {n} joint names", "length")
    if not all_finite(arr):
        raise JointNameError(f"{name} has non-finite values: {arr.tolist()}", "non-finite")
    out.frombytes(np.ascontiguousarray(arr).tobytes())
    return out
