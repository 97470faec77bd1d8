"""rosbag2 bags (mcap by default, sqlite3 on request) read with `rosbags`, and what
every side of a bag shares: the type store, BagError, the stamp of a sample's bytes.

What is written (bag_writer.py) is what `ros2 bag info/play` on Jazzy reads: metadata
version 9 with `offered_qos_profiles` as a YAML list of string enums,
`type_description_hash` (RIHS01) per topic, `serialization_format: cdr`; in mcap the
full `.msg` definition as each schema (`ros2msg`), QoS and, like Jazzy's own writer,
`topic_type_hash` in each channel's metadata. The recorder (bag_recorder.py) keeps the
CDR bytes exactly as they arrived, so a bag replays bit-identical samples.

Only rclpy's QoS types and rosbags are imported at module level (no matplotlib), so
nodes may import this module cheaply.
"""

from __future__ import annotations

import functools
import os
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.base import Nodetype

from . import topics as tp
from .bag_options import DEFAULT_STORAGE
from .errors import BagError
from .stamps import NS_PER_S
from .topics import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

_CDR_HEADER_BYTES = 4
_STAMP_LE = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")
#: A sample's time is its Header's stamp, or a Clock's own value. (A fault message's
#: stamp is its onset: the schedule goes out up front, its onsets in the future.)
_STAMPED_FIRST_FIELD = "std_msgs/msg/Header"
_STAMPED_TYPES = (tp.CLOCK.ros_type,)


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """rosbags' store of every ROS 2 Jazzy message definition (schemas, hashes, CDR)."""
    return get_typestore(Stores.ROS2_JAZZY)


def profile_from_rosbags(qos: Qos) -> QoSProfile:
    """A recorded offered profile back as ours (for the replayer's publishers)."""
    history = HistoryPolicy.KEEP_ALL if qos.history == QosHistory.KEEP_ALL else \
        HistoryPolicy.KEEP_LAST
    return tp.QoSProfile(
        depth=max(1, int(qos.depth)), history=history,
        reliability=ReliabilityPolicy.BEST_EFFORT if qos.reliability ==
        QosReliability.BEST_EFFORT else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if qos.durability ==
        QosDurability.TRANSIENT_LOCAL else DurabilityPolicy.VOLATILE)


def stamp_reader(ros_type: str) -> Callable[[bytes], int] | None:
    """For types whose first field is a Header, and for Clock: bytes -> stamp in ns.

    Reads the 8 stamp bytes right after the CDR encapsulation header, without
    deserialising; None for types without such a stamp.
    """
    fields = typestore().fielddefs[ros_type][1]
    if not fields:
        return None
    kind, rest = fields[0][1]
    if kind != Nodetype.NAME or not (rest == _STAMPED_FIRST_FIELD or ros_type in _STAMPED_TYPES):
        return None

    def read(data: bytes) -> int:
        layout = _STAMP_LE if data[1] == 1 else _STAMP_BE
        sec, nsec = layout.unpack_from(data, _CDR_HEADER_BYTES)
        return max(0, sec * NS_PER_S + nsec)

    return read


# ------------------------------------------------------------------ reading


@dataclass(frozen=True)
class BagTopic:
    name: str
    ros_type: str
    count: int
    qos: QoSProfile | None


@dataclass
class BagContents:
    """A whole bag in memory, messages in timestamp order (stable per topic)."""

    path: Path
    storage: str
    topics: dict[str, BagTopic]
    messages: list[tuple[str, int, bytes]] = field(default_factory=list)

    def of(self, topic: str) -> list[tuple[int, bytes]]:
        """(timestamp_ns, bytes) of one topic, in order."""
        return [(t, d) for name, t, d in self.messages if name == topic]


def _bag_folder(path: Path) -> Path:
    """Accept the bag folder or its storage file (foo/foo.mcap)."""
    if path.is_file() and (path.parent / "metadata.yaml").is_file():
        return path.parent
    return path


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> BagContents:
    """Read a bag fully (every record is parsed, so truncation or corruption shows here).

    BagError names the file for a missing, truncated, corrupted or foreign bag, and a
    requested topic the bag does not have.
    """
    bag = _bag_folder(Path(path))
    if not bag.exists():
        raise BagError(f"{bag}: no such bag")
    if not (bag / "metadata.yaml").is_file():
        raise BagError(f"{bag}: not a rosbag2 bag (no metadata.yaml; was the recording "
                       "closed? `dualarm bag recover` rebuilds it)")
    check_metadata_text(bag / "metadata.yaml")
    try:
        with Reader(bag) as reader:
            infos = {}
            for conn in reader.connections:
                profiles = getattr(conn.ext, "offered_qos_profiles", []) or []
                infos[conn.topic] = BagTopic(conn.topic, conn.msgtype, conn.msgcount,
                                             profile_from_rosbags(profiles[0]) if profiles
                                             else None)
            wanted = list(infos) if topics is None else list(topics)
            missing = [t for t in wanted if t not in infos]
            if missing:
                raise BagError(f"{bag}: no topic {missing[0]} in the bag (it has: "
                               f"{', '.join(sorted(infos)) or 'none'})")
            conns = [c for c in reader.connections if c.topic in wanted]
            messages = [(c.topic, int(t), bytes(d)) for c, t, d in reader.messages(conns)] \
                if conns else []
    except UnicodeDecodeError:  # a string record of the storage file is garbled
        raise BagError(f"{_storage_file(bag)}: unreadable bag (a text field is not "
                       "UTF-8: corrupted)") from None
    except BagError:
        raise
    except Exception as exc:  # ReaderError, struct/sqlite/yaml/zstd errors, short reads
        raise BagError(f"{_storage_file(bag)}: unreadable bag ({type(exc).__name__}: "
                       f"{str(exc).splitlines()[0] if str(exc) else 'corrupted'})") from None
    for name in wanted:
        got = sum(1 for m in messages if m[0] == name)
        if got != infos[name].count:
            raise BagError(f"{_storage_file(bag)}: topic {name} has {got} messages, the "
                           f"metadata says {infos[name].count} (truncated or corrupted)")
    messages.sort(key=lambda m: m[1])  # stable: equal stamps keep their recorded order
    storage = "sqlite3" if _storage_file(bag).suffix == ".db3" else DEFAULT_STORAGE
    return BagContents(bag, storage, {n: infos[n] for n in wanted}, messages)


def check_metadata_text(path: Path) -> None:
    """BagError naming `path` unless it is UTF-8 text (rosbags would raise a bare codec
    error that names no file)."""
    try:
        path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BagError(f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                       f"offset {exc.start}): the bag's metadata is damaged; "
                       "`dualarm bag recover` rebuilds it from the storage file") from None
    except OSError as exc:
        raise BagError(f"{path}: cannot read the bag's metadata: {exc.strerror}") from None


def _storage_file(bag: Path) -> Path:
    files = sorted(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3")) \
        if bag.is_dir() else []
    return files[0] if len(files) == 1 else bag


def decode(data: bytes, ros_type: str) -> Any:
    """CDR bytes -> rosbags message object."""
    return typestore().deserialize_cdr(data, ros_type)


def bag_counts(contents: BagContents) -> Mapping[str, int]:
    """Messages per topic actually read back."""
    counts: dict[str, int] = dict.fromkeys(contents.topics, 0)
    for name, _, _ in contents.messages:
        counts[name] += 1
    return counts


# ------------------------------------------------------------------ rclpy messages in rosbags


#: numpy dtypes of rosbags' primitive sequences, where the ROS name is no numpy name.
_NUMPY_DTYPES = {"byte": np.uint8, "char": np.uint8}


def rosbags_message(msg: Any, ros_type: str) -> Any:
    """An rclpy message as rosbags' own object, field by field.

    rclpy's stand-alone serialize_message leaves bytes after the message, which rosbags
    refuses ("CDR message size mismatch"); rosbags' serialisation of this is exact.
    """
    store = typestore()
    values: dict[str, Any] = {}
    for name, (kind, detail) in store.fielddefs[ros_type][1]:
        value = getattr(msg, name)
        if kind == Nodetype.NAME:
            values[name] = rosbags_message(value, detail)
            continue
        if kind == Nodetype.BASE:
            values[name] = value
            continue
        (element_kind, element), _ = detail  # an array or a sequence
        if element_kind == Nodetype.NAME:
            values[name] = [rosbags_message(v, element) for v in value]
        elif element[0] in ("string", "wstring"):
            values[name] = list(value)
        elif element[0] in _NUMPY_DTYPES:
            values[name] = np.frombuffer(b"".join(value), dtype=_NUMPY_DTYPES[element[0]])
        else:
            values[name] = np.asarray(value, dtype=element[0]).reshape(-1)
    return store.types[ros_type](**values)
