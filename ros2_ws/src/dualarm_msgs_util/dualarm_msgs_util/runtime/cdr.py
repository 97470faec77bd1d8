"""Hand-written XCDR1 little-endian codecs for the hot message types.

cyclonedds-python's generic serialiser costs ~20 us per JointState; these take a
few us. Layout rules (OMG CDR v1, as rmw_cyclonedds/Fast-CDR/rosbags apply them):
4-byte encapsulation header ``00 01 00 00`` (CDR_LE), then every primitive is
aligned to its own size (max 8) relative to the end of the header; strings are a
uint32 length counting the trailing NUL, the bytes and the NUL; sequences are a
uint32 count then the elements. No trailing padding is added (the DDS writer pads
to 4). Output equals rosbags' ``serialize_cdr`` byte for byte (see tests).

``encoder_for``/``decoder_for`` return None for other types: callers fall back to
the generic cyclonedds path.
"""

from __future__ import annotations

import functools
import struct
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

HEADER_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_DIM_TAIL = struct.Struct("<II")
_FAST_OK = sys.byteorder == "little"

Encoder = Callable[[Any], bytes]
Decoder = Callable[[bytes | memoryview, type], Any]


class CdrError(ValueError):
    """Raw bytes are not a valid XCDR1 little-endian sample of the expected type."""


@functools.lru_cache(maxsize=512)
def _f64_struct(n: int) -> struct.Struct:
    return struct.Struct(f"<{n}d")


def _f64_bytes(values: Sequence[float]) -> bytes:
    """Little-endian float64 bytes of a list, tuple, array.array or numpy array."""
    if hasattr(values, "dtype"):
        return values.astype("<f8", copy=False).tobytes()  # type: ignore[union-attr]
    return _f64_struct(len(values)).pack(*values)


def _put_str(parts: list[bytes], pos: int, text: str) -> int:
    """Append an aligned CDR string; return the new payload position."""
    raw = text.encode("utf-8")
    pad = -pos & 3
    n = len(raw) + 1
    parts.append(b"\0" * pad + _U32.pack(n) + raw + b"\0")
    return pos + pad + 4 + n


def _put_f64_seq(parts: list[bytes], pos: int, values: Sequence[float]) -> int:
    pad = -pos & 3
    n = len(values)
    pos += pad + 4
    if not n:
        parts.append(b"\0" * pad + _U32.pack(0))
        return pos
    pad8 = -pos & 7
    parts.append(b"\0" * pad + _U32.pack(n) + b"\0" * pad8 + _f64_bytes(values))
    return pos + pad8 + 8 * n


def _put_header(parts: list[bytes], header: Any) -> int:
    stamp = header.stamp
    parts.append(HEADER_LE + _TIME.pack(stamp.sec, stamp.nanosec))
    return _put_str(parts, 8, header.frame_id)


_NAMES_CACHE: dict[tuple[tuple[str, ...], int], tuple[bytes, int]] = {}


def _names_block(names: Sequence[str], pos: int) -> tuple[bytes, int]:
    """Encoded ``string[]`` at payload position ``pos``; cached because joint names rarely
    change between messages (the block depends on the names and on ``pos % 8``)."""
    key = (tuple(names), pos & 7)
    hit = _NAMES_CACHE.get(key)
    if hit is None:
        parts: list[bytes] = []
        pad = -pos & 3
        parts.append(b"\0" * pad + _U32.pack(len(names)))
        end = pos + pad + 4
        for nm in names:
            end = _put_str(parts, end, nm)
        if len(_NAMES_CACHE) > 256:
            _NAMES_CACHE.clear()
        hit = _NAMES_CACHE[key] = (b"".join(parts), end - pos)
    return hit


def encode_joint_state(msg: Any) -> bytes:
    """sensor_msgs/msg/JointState -> CDR bytes (with encapsulation header)."""
    parts: list[bytes] = []
    pos = _put_header(parts, msg.header)
    block, size = _names_block(msg.name, pos)
    parts.append(block)
    pos = _put_f64_seq(parts, pos + size, msg.position)
    pos = _put_f64_seq(parts, pos, msg.velocity)
    _put_f64_seq(parts, pos, msg.effort)
    return b"".join(parts)


def encode_float64_multi_array(msg: Any) -> bytes:
    """std_msgs/msg/Float64MultiArray -> CDR bytes (with encapsulation header)."""
    layout = msg.layout
    dims = layout.dim
    parts: list[bytes] = [HEADER_LE + _U32.pack(len(dims))]
    pos = 4
    for d in dims:
        pos = _put_str(parts, pos, d.label)
        pad = -pos & 3
        parts.append(b"\0" * pad + _DIM_TAIL.pack(d.size, d.stride))
        pos += pad + 8
    pad = -pos & 3
    parts.append(b"\0" * pad + _U32.pack(layout.data_offset))
    pos += pad + 4
    _put_f64_seq(parts, pos, msg.data)
    return b"".join(parts)


def encode_clock(msg: Any) -> bytes:
    """rosgraph_msgs/msg/Clock -> CDR bytes (with encapsulation header)."""
    return HEADER_LE + _TIME.pack(msg.clock.sec, msg.clock.nanosec)


class _Reader:
    """Cursor over a CDR buffer; offsets are relative to the end of the header."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, data: bytes | memoryview) -> None:
        buf = memoryview(data)
        if len(buf) < 4 or bytes(buf[:2]) != b"\x00\x01":
            raise CdrError("not XCDR1 little-endian data (encapsulation header is not 00 01)")
        self.buf = buf[4:]
        self.pos = 0
        self.end = len(self.buf)

    def _need(self, n: int) -> None:
        if self.pos + n > self.end:
            raise CdrError(f"truncated CDR data: need {n} bytes at offset {self.pos}")

    def u32(self) -> int:
        self.pos += -self.pos & 3
        self._need(4)
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def time(self) -> tuple[int, int]:
        self.pos += -self.pos & 3
        self._need(8)
        v = _TIME.unpack_from(self.buf, self.pos)
        self.pos += 8
        return v

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            return ""
        self._need(n)
        start = self.pos
        self.pos += n
        return str(self.buf[start:start + n - 1], "utf-8")

    def f64_seq(self) -> list[float]:
        n = self.u32()
        if not n:
            return []
        self.pos += -self.pos & 7
        self._need(8 * n)
        start = self.pos
        self.pos += 8 * n
        return list(_f64_struct(n).unpack_from(self.buf, start))


@functools.cache
def _nested(cls: type, *path: str) -> type:
    """The class of a nested field (e.g. JointState -> header -> stamp), cached."""
    for name in path:
        cls = cls.__dataclass_fields__[name].default_factory  # type: ignore[attr-defined]
    return cls


@functools.cache
def _element(cls: type, name: str) -> type:
    """The element class of a sequence-of-struct field."""
    return cls.__dataclass_fields__[name].type.__metadata__[0].subtype  # type: ignore


def _stamp(cls: type, r: _Reader) -> Any:
    sec, nsec = r.time()
    header_cls = _nested(cls, "header")
    return header_cls(stamp=_nested(cls, "header", "stamp")(sec=sec, nanosec=nsec),
                      frame_id=r.string())


_LAST_NAMES: dict[int, tuple[bytes, tuple[str, ...]]] = {}


def _strings(r: _Reader) -> list[str]:
    """A ``string[]`` decoded in one tight loop (the hot part of JointState).

    Joint names rarely change, so the previous block's bytes are remembered: if the
    same bytes sit at the same alignment, parsing would give the same names.
    """
    start = r.pos
    buf, end = r.buf, r.end
    last = _LAST_NAMES.get(start & 3)
    if last is not None:
        block, names = last
        stop = start + len(block)
        if stop <= end and buf[start:stop] == block:
            r.pos = stop
            return list(names)
    count = r.u32()
    pos = r.pos
    unpack = _U32.unpack_from
    out = []
    for _ in range(count):
        pos += -pos & 3
        if pos + 4 > end:
            raise CdrError(f"truncated CDR data: string length at offset {pos}")
        (n,) = unpack(buf, pos)
        pos += 4
        if pos + n > end:
            raise CdrError(f"truncated CDR data: string of {n} bytes at offset {pos}")
        out.append(str(buf[pos:pos + n - 1], "utf-8") if n else "")
        pos += n
    r.pos = pos
    _LAST_NAMES[start & 3] = (bytes(buf[start:pos]), tuple(out))
    return out


def decode_joint_state(data: bytes | memoryview, cls: type) -> Any:
    """CDR bytes -> ``cls`` (a JointState class with the ROS field names)."""
    r = _Reader(data)
    header = _stamp(cls, r)
    names = _strings(r)
    return cls(header=header, name=names, position=r.f64_seq(), velocity=r.f64_seq(),
               effort=r.f64_seq())


def decode_float64_multi_array(data: bytes | memoryview, cls: type) -> Any:
    """CDR bytes -> ``cls`` (a Float64MultiArray class with the ROS field names)."""
    r = _Reader(data)
    layout_cls = _nested(cls, "layout")
    dim_cls = _element(layout_cls, "dim")
    dims = []
    for _ in range(r.u32()):
        label = r.string()
        size = r.u32()
        dims.append(dim_cls(label=label, size=size, stride=r.u32()))
    layout = layout_cls(dim=dims, data_offset=r.u32())
    return cls(layout=layout, data=r.f64_seq())


def decode_clock(data: bytes | memoryview, cls: type) -> Any:
    """CDR bytes -> ``cls`` (a rosgraph_msgs/Clock class)."""
    r = _Reader(data)
    sec, nsec = r.time()
    return cls(clock=_nested(cls, "clock")(sec=sec, nanosec=nsec))


_CODECS: dict[str, tuple[Encoder, Decoder]] = {
    "sensor_msgs/msg/JointState": (encode_joint_state, decode_joint_state),
    "std_msgs/msg/Float64MultiArray": (encode_float64_multi_array, decode_float64_multi_array),
    "rosgraph_msgs/msg/Clock": (encode_clock, decode_clock),
}


def encoder_for(ros_name: str) -> Encoder | None:
    """The fast encoder for a type, or None (use the generic serialiser)."""
    entry = _CODECS.get(ros_name) if _FAST_OK else None
    return entry[0] if entry else None


def decoder_for(ros_name: str) -> Decoder | None:
    """The fast decoder for a type, or None (use the generic deserialiser)."""
    entry = _CODECS.get(ros_name) if _FAST_OK else None
    return entry[1] if entry else None


def fast_types() -> tuple[str, ...]:
    """Types that have a hand-written codec."""
    return tuple(_CODECS)


# ------------------------------------------------------------------ JointState <-> arrays
# The hot loop (simulator, controller, study collector) moves JointStates as numpy
# vectors: going through message objects and float lists costs more than the rest of
# the codec. These functions produce and read exactly the bytes of encode_joint_state /
# decode_joint_state (see tests), straight from and into arrays.

_PREFIX_CACHE: dict[tuple[str, tuple[str, ...]], tuple[bytes, int]] = {}


def _joint_state_prefix(frame_id: str, names: tuple[str, ...]) -> tuple[bytes, int]:
    """Encoded ``frame_id`` + ``name[]`` (they follow the stamp) and the payload position
    after them; cached because both repeat message after message."""
    key = (frame_id, names)
    hit = _PREFIX_CACHE.get(key)
    if hit is None:
        parts: list[bytes] = []
        pos = _put_str(parts, 8, frame_id)
        block, size = _names_block(names, pos)
        parts.append(block)
        if len(_PREFIX_CACHE) > 256:
            _PREFIX_CACHE.clear()
        hit = _PREFIX_CACHE[key] = (b"".join(parts), pos + size)
    return hit


def encode_joint_state_arrays(names: tuple[str, ...], stamp_ns: int, position: Any,
                              velocity: Any, effort: Any, frame_id: str = "") -> bytes:
    """JointState CDR bytes from a stamp and float64 vectors (empty ones allowed).

    Byte-identical to ``encode_joint_state`` of the same message; ``stamp_ns >= 0``.
    """
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    prefix, pos = _joint_state_prefix(frame_id, names)
    parts = [HEADER_LE, _TIME.pack(sec, nsec), prefix]
    pos = _put_f64_seq(parts, pos, position)
    pos = _put_f64_seq(parts, pos, velocity)
    _put_f64_seq(parts, pos, effort)
    return b"".join(parts)


#: Recent (frame_id + names bytes, names, frame_id, payload end position), newest first:
#: a few topics with different name lists share one process.
_RECENT_PREFIXES: list[tuple[bytes, tuple[str, ...], str, int]] = []
_RECENT_MAX = 8


def _f64_array(buf: bytes, pos: int, end: int) -> tuple[np.ndarray, int]:
    """A ``float64[]`` at payload position ``pos`` as a read-only numpy view."""
    pos += -pos & 3
    if pos + 4 > end:
        raise CdrError(f"truncated CDR data: need 4 bytes at offset {pos}")
    (n,) = _U32.unpack_from(buf, 4 + pos)
    pos += 4
    if not n:
        return np.empty(0), pos
    pos += -pos & 7
    if pos + 8 * n > end:
        raise CdrError(f"truncated CDR data: need {8 * n} bytes at offset {pos}")
    return np.frombuffer(buf, "<f8", n, 4 + pos), pos + 8 * n


def decode_joint_state_arrays(data: bytes | memoryview) -> tuple[
        tuple[str, ...], np.ndarray, np.ndarray, np.ndarray, int, str]:
    """JointState CDR bytes -> ``(names, position, velocity, effort, stamp_ns, frame_id)``.

    The vectors are read-only float64 views of ``data`` (copy before writing); values
    equal ``decode_joint_state``'s. The frame id and names block of the previous
    messages are remembered: when the same bytes come again they are not parsed again.
    """
    buf = data if isinstance(data, bytes) else bytes(data)
    if len(buf) < 12 or buf[:2] != b"\x00\x01":
        if len(buf) >= 4 and buf[:2] == b"\x00\x01":
            raise CdrError("truncated CDR data: need 8 bytes at offset 0")
        raise CdrError("not XCDR1 little-endian data (encapsulation header is not 00 01)")
    sec, nsec = _TIME.unpack_from(buf, 4)
    end = len(buf) - 4
    for entry in _RECENT_PREFIXES:
        if buf.startswith(entry[0], 12):
            _, names, frame_id, pos = entry
            break
    else:
        r = _Reader(buf)
        r.pos = 8
        frame_id = r.string()
        names = tuple(_strings(r))
        pos = r.pos
        _RECENT_PREFIXES.insert(0, (buf[12:4 + pos], names, frame_id, pos))
        del _RECENT_PREFIXES[_RECENT_MAX:]
    position, pos = _f64_array(buf, pos, end)
    velocity, pos = _f64_array(buf, pos, end)
    effort, _ = _f64_array(buf, pos, end)
    return names, position, velocity, effort, sec * 1_000_000_000 + nsec, frame_id


def encode_clock_ns(t_ns: int) -> bytes:
    """rosgraph_msgs/Clock CDR bytes for ``t_ns`` >= 0 (``encode_clock`` without a message)."""
    return HEADER_LE + _TIME.pack(*divmod(t_ns, 1_000_000_000))


def decode_clock_ns(data: bytes | memoryview) -> int:
    """rosgraph_msgs/Clock CDR bytes -> nanoseconds (what a node clock keeps)."""
    if len(data) < 12 or bytes(data[:2]) != b"\x00\x01":
        raise CdrError("not an XCDR1 little-endian rosgraph_msgs/Clock sample")
    sec, nsec = _TIME.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec
