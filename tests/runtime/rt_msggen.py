"""Random ROS messages built generically from the rosbags typestore (test helper)."""

from __future__ import annotations

import random
import string
from typing import Any

from rosbags.typesys.base import Nodetype

from dualarm_msgs_util.runtime import typesys

_INT_RANGES = {
    "int8": (-128, 127), "uint8": (0, 255), "byte": (0, 255), "char": (0, 255),
    "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
    "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
    "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1),
}
_ALPHABET = string.ascii_letters + string.digits + "_/ äé€"


def rand_string(rng: random.Random, max_len: int = 9) -> str:
    """Short strings of every length 0..max_len so that alignment edge cases come up."""
    return "".join(rng.choice(_ALPHABET) for _ in range(rng.randint(0, max_len)))


def _value(rng: random.Random, desc: tuple[Any, Any]) -> Any:
    kind, rest = desc
    if kind == Nodetype.BASE:
        base, bound = rest
        if base == "bool":
            return rng.random() < 0.5
        if base in _INT_RANGES:
            lo, hi = _INT_RANGES[base]
            return rng.randint(lo, hi)
        if base == "float32":
            import struct
            return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e3, 1e3)))[0]
        if base == "float64":
            return rng.choice([0.0, -0.0, rng.uniform(-1e6, 1e6), 1e-300, rng.random()])
        if base == "string":
            return rand_string(rng, bound or 9)[: bound or None]
        raise TypeError(base)
    if kind == Nodetype.NAME:
        return random_message(rest, rng)
    inner, size = rest
    if kind == Nodetype.ARRAY:
        items = [_value(rng, inner) for _ in range(size)]
        if inner[0] == Nodetype.BASE and inner[1][0] in ("uint8", "byte", "char"):
            return bytes(items) if rng.random() < 0.5 else items
        return items
    count = rng.choice([0, 0, 1, 2, 3, rng.randint(0, 13)])
    if size:
        count = min(count, size)
    return [_value(rng, inner) for _ in range(count)]


def random_message(ros_name: str, rng: random.Random) -> Any:
    """A random instance of the Cyclone class for ``ros_name``."""
    ros_name = typesys.normalize_typename(ros_name)
    _, fields = typesys.typestore().fielddefs[ros_name]
    cls = typesys.message_class(ros_name)
    return cls(**{name: _value(rng, desc) for name, desc in fields})
