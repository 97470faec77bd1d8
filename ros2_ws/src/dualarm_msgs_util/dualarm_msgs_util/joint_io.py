"""sensor_msgs/JointState <-> numpy, always by joint name, never by message order.

Pure helpers (no middleware): they work on rclpy messages and on the Cyclone
backend's generated classes alike. The caller's ``joint_names`` fix the vector
order (arm1 joints then arm2 joints in this project).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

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


def _field(msg: Any, field: str, n: int, required: bool) -> np.ndarray | None:
    values = np.asarray(getattr(msg, field), dtype=np.float64)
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
    want = _index(joint_names)
    names = list(msg.name)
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
    out = []
    for field in ("position", "velocity", "effort"):
        values = _field(msg, field, len(names), field in require)
        if values is None:
            out.append(np.zeros(len(joint_names)))
            continue
        picked = values[order]
        if not np.all(np.isfinite(picked)):
            bad = [joint_names[i] for i in np.flatnonzero(~np.isfinite(picked))]
            raise JointNameError(f"JointState.{field} is not finite for joints {bad}")
        out.append(picked)
    stamp = msg.header.stamp
    return out[0], out[1], out[2], int(stamp.sec) * _NS + int(stamp.nanosec)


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
