"""ROS 2 Jazzy message classes for the Cyclone backend, generated from rosbags' typestore.

Each class is a cyclonedds ``IdlStruct`` dataclass (so the generic serialiser and the
DDS topic type come for free) named ``pkg::msg::dds_::Type_`` on the wire, keyless
and ``@final`` (XCDR1) like rmw_cyclonedds_cpp's types. Every field has a default,
so ``JointState()`` and ``JointState(name=[...])`` work as with rclpy.

Also: converters to/from rosbags' own message objects (bag record/replay, tests),
and ``ros_typename`` that works on rclpy and Cyclone classes alike.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from collections.abc import Callable
from typing import Any

import numpy as np
from cyclonedds.idl import IdlMeta, IdlStruct
from cyclonedds.idl import types as T
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.base import Nodetype

_BASE: dict[str, tuple[Any, Any, str]] = {
    # ROS type -> (cyclonedds annotation, default, numpy dtype used by rosbags)
    "bool": (bool, False, "bool"),
    "byte": (T.byte, 0, "uint8"),
    "char": (T.uint8, 0, "uint8"),
    "int8": (T.int8, 0, "int8"),
    "uint8": (T.uint8, 0, "uint8"),
    "int16": (T.int16, 0, "int16"),
    "uint16": (T.uint16, 0, "uint16"),
    "int32": (T.int32, 0, "int32"),
    "uint32": (T.uint32, 0, "uint32"),
    "int64": (T.int64, 0, "int64"),
    "uint64": (T.uint64, 0, "uint64"),
    "float32": (T.float32, 0.0, "float32"),
    "float64": (T.float64, 0.0, "float64"),
    "string": (str, "", ""),
}
_NAME = re.compile(r"^([A-Za-z0-9_]+)/(?:(msg|srv|action)/)?([A-Za-z0-9_]+)$")


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """The rosbags typestore holding every ROS 2 Jazzy definition we generate from."""
    return get_typestore(Stores.ROS2_JAZZY)


def normalize_typename(name: str) -> str:
    """Accept ``pkg/msg/Type``, ``pkg/Type`` or ``pkg.msg.Type``; return ``pkg/msg/Type``."""
    m = _NAME.match(name.replace(".", "/"))
    if not m:
        raise ValueError(f"not a ROS message type name: {name!r}")
    pkg, kind, typ = m.groups()
    return f"{pkg}/{kind or 'msg'}/{typ}"


def dds_typename(ros_name: str) -> str:
    """``sensor_msgs/msg/JointState`` -> ``sensor_msgs::msg::dds_::JointState_`` (as rmw)."""
    pkg, kind, typ = normalize_typename(ros_name).split("/")
    return f"{pkg}::{kind}::dds_::{typ}_"


@functools.cache
def type_hash(ros_name: str) -> str:
    """The RIHS01 type hash Jazzy puts in endpoint USER_DATA (``RIHS01_<hex>``)."""
    return typestore().hash_rihs01(normalize_typename(ros_name))


def _field_spec(desc: tuple[Any, Any]) -> tuple[Any, Callable[[], Any]]:
    """Map one rosbags field descriptor to (cyclonedds annotation, default factory)."""
    kind, rest = desc
    if kind == Nodetype.BASE:
        base, bound = rest
        if base not in _BASE:
            raise TypeError(f"unsupported ROS base type {base!r}")
        ann, default, _ = _BASE[base]
        if base == "string" and bound:
            ann = T.bounded_str[bound]
        return ann, (lambda d=default: d)
    if kind == Nodetype.NAME:
        cls = message_class(rest)
        return cls, cls
    inner, size = rest
    inner_ann, inner_default = _field_spec(inner)
    if kind == Nodetype.ARRAY:
        return T.array[inner_ann, size], (lambda f=inner_default, n=size: [f() for _ in range(n)])
    if kind == Nodetype.SEQUENCE:
        ann = T.sequence[inner_ann, size] if size else T.sequence[inner_ann]
        return ann, list
    raise TypeError(f"unsupported field descriptor {desc!r}")


def message_class(name: str) -> type:
    """Generate (once) the Cyclone-backend class for a ROS 2 Jazzy message type."""
    return _generate(normalize_typename(name))


@functools.cache
def _generate(ros_name: str) -> type:
    store = typestore()
    if ros_name not in store.fielddefs:
        raise KeyError(f"message type {ros_name!r} is not in the ROS 2 Jazzy typestore")
    consts, fields = store.fielddefs[ros_name]
    short = ros_name.rsplit("/", 1)[1]
    ns = IdlMeta.__prepare__(short, (IdlStruct,), typename=dds_typename(ros_name))
    for fname, desc in fields:
        ann, factory = _field_spec(desc)
        ns["__annotations__"][fname] = ann
        ns[fname] = dataclasses.field(default_factory=factory)
    for cname, _ctype, cvalue in consts:
        ns[cname] = cvalue
    ns["__ros_typename__"] = ros_name
    ns["__module__"] = f"{ros_name.split('/')[0]}.msg"
    cls = dataclasses.dataclass(IdlMeta(short, (IdlStruct,), ns))
    cls.__qualname__ = short
    return cls


def ros_typename(obj: Any) -> str:
    """``pkg/msg/Type`` of a message class or instance on either backend."""
    cls = obj if isinstance(obj, type) else type(obj)
    name = getattr(cls, "__ros_typename__", None)
    if name:
        return name
    module = cls.__module__.split(".")  # rclpy: sensor_msgs.msg._joint_state
    return f"{module[0]}/{module[1]}/{cls.__name__}"


def to_rosbags(msg: Any, ros_name: str | None = None) -> Any:
    """Convert a message (either backend) to the rosbags object ``serialize_cdr`` takes."""
    ros_name = normalize_typename(ros_name or ros_typename(msg))
    store = typestore()
    _, fields = store.fielddefs[ros_name]
    kwargs = {fname: _to_rb(getattr(msg, fname), desc) for fname, desc in fields}
    return store.types[ros_name](**kwargs)


def _to_rb(value: Any, desc: tuple[Any, Any]) -> Any:
    kind, rest = desc
    if kind == Nodetype.BASE:
        if rest[0] in ("byte", "char") and isinstance(value, (bytes, bytearray)):
            value = value[0]
        if rest[0] == "byte" and value > 127:  # rosbags packs byte as signed int8
            return value - 256
        return value
    if kind == Nodetype.NAME:
        return to_rosbags(value, rest)
    (ikind, irest), _ = rest
    if ikind == Nodetype.BASE and irest[0] != "string":
        if isinstance(value, (bytes, bytearray)):
            return np.frombuffer(bytes(value), dtype=np.uint8).copy()
        return np.asarray(list(value) if not hasattr(value, "dtype") else value,
                          dtype=_BASE[irest[0]][2])
    return [_to_rb(v, rest[0]) for v in value]


def from_rosbags(obj: Any, ros_name: str | None = None) -> Any:
    """Convert a rosbags message object to this backend's (Cyclone) message class."""
    ros_name = normalize_typename(ros_name or obj.__msgtype__)
    _, fields = typestore().fielddefs[ros_name]
    cls = message_class(ros_name)
    return cls(**{fname: _from_rb(getattr(obj, fname), desc) for fname, desc in fields})


def _from_rb(value: Any, desc: tuple[Any, Any]) -> Any:
    kind, rest = desc
    if kind == Nodetype.BASE:
        value = value.item() if hasattr(value, "item") else value
        return value & 0xFF if rest[0] == "byte" else value
    if kind == Nodetype.NAME:
        return from_rosbags(value, rest)
    if hasattr(value, "tolist"):
        if rest[0] == (Nodetype.BASE, ("byte", 0)):
            return (value.astype("uint8") if hasattr(value, "astype") else value).tolist()
        return value.tolist()
    return [_from_rb(v, rest[0]) for v in value]
