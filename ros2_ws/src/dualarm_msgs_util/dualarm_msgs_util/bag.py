"""rosbag2 bags (mcap by default, sqlite3 on request) written and read with `rosbags`.

Recording keeps the CDR bytes exactly as they arrived (no re-serialisation), so a bag
replays bit-identical samples. What is written is what `ros2 bag info/play` on Jazzy
reads: metadata version 9 with `offered_qos_profiles` as a YAML list of string enums,
`type_description_hash` (RIHS01) per topic, `serialization_format: cdr`; in mcap the
full `.msg` definition as each schema (`ros2msg`), QoS and, like Jazzy's own writer,
`topic_type_hash` in each channel's metadata.

Record timestamps are **sim time**: the header stamp for messages that have one
(`/joint_states`, `/effort_commands`, `/controller/internals`, the ground truth, and
`/clock`'s own value), else the reception time mapped onto sim time, i.e. the latest
`/clock` sample the recorder took before it (0 before the first one): the fault
schedule (whose `stamp` is each fault's onset, not when it was sent), `/controller/info`,
`/study/events` and Float64MultiArray commands.

Only rclpy's QoS types and rosbags are imported at module level (no matplotlib), so
nodes may import this module cheaply.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import sqlite3
import struct
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as RbTime
from rosbags.rosbag2 import CompressionMode, Reader, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.base import Nodetype

from . import topics as tp
from .bag_options import DEFAULT_STORAGE
from .errors import BagError, ConfigError
from .stamps import NS_PER_S
from .topics import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Jazzy's rosbag2 metadata version (offered_qos_profiles as a YAML sequence).
METADATA_VERSION = 9
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
#: RMW_DURATION_INFINITE as Jazzy writes it for default deadline/lifespan/lease.
_INFINITE = RbTime(9223372036, 854775807)
_CDR_HEADER_BYTES = 4
_STAMP_LE = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")
#: A sample's time is its Header's stamp, or a Clock's own value. (A fault message's
#: stamp is its onset: the schedule goes out up front, its onsets in the future.)
_STAMPED_FIRST_FIELD = "std_msgs/msg/Header"
_STAMPED_TYPES = (tp.CLOCK.ros_type,)
#: mcap Message record: opcode, record length, then channel id, sequence, log time,
#: publish time (the data follows); rosbags closes a chunk past 1 MiB.
_MCAP_MESSAGE = struct.Struct("<BQHIQQ")
_MCAP_OP_MESSAGE = 0x05
_MCAP_MESSAGE_FIELDS_BYTES = 2 + 4 + 8 + 8
_MCAP_CHUNK_BYTES = 2**20
#: The recorder hands what it has to the operating system at least this often (wall s):
#: an mcap chunk is closed and written, a sqlite3 transaction committed. A recorder
#: killed outright (SIGKILL, OOM) then leaves all but the last ~0.25 s on disk, and
#: `dualarm bag recover` rebuilds a bag from it (bag_recovery.py).
FLUSH_INTERVAL_S = 0.25


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """rosbags' store of every ROS 2 Jazzy message definition (schemas, hashes, CDR)."""
    return get_typestore(Stores.ROS2_JAZZY)


# ------------------------------------------------------------------ writing


def rosbags_qos(qos: QoSProfile) -> Qos:
    """Our QoS profile as the offered profile `ros2 bag record` on Jazzy stores."""
    return Qos(
        QosHistory.KEEP_ALL if qos.history is HistoryPolicy.KEEP_ALL else QosHistory.KEEP_LAST,
        qos.depth,
        QosReliability.RELIABLE if qos.reliability is ReliabilityPolicy.RELIABLE
        else QosReliability.BEST_EFFORT,
        QosDurability.TRANSIENT_LOCAL if qos.durability is DurabilityPolicy.TRANSIENT_LOCAL
        else QosDurability.VOLATILE,
        _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)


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


def _lock_storage_file(path: Path) -> int:
    """Hold an exclusive flock on a storage file while it is written (the kernel drops it
    when the writer dies), so `dualarm bag recover` can refuse a bag still being written."""
    fd = os.open(path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    return fd


def _unlock_storage_file(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)


def storage_file_in_use(path: Path) -> bool:
    """Whether a live writer holds `path` (see _lock_storage_file)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


class _LockedStorage:
    """Mixin of our storage writers: the storage file stays locked while it is written
    (so `dualarm bag recover` refuses a live bag), and closing or aborting unlocks it."""

    _lock_fd: int | None = None

    def _unlock(self) -> None:
        _unlock_storage_file(self._lock_fd)
        self._lock_fd = None

    def abort(self) -> None:
        try:
            super().abort()  # type: ignore[misc]
        finally:
            self._unlock()


class _JazzyMcapWriter(_LockedStorage, McapWriter):
    """rosbags' mcap writer plus `topic_type_hash` in channel metadata, as Jazzy writes it,
    and `flush()`: every closed chunk goes to the file at once, so the file always ends
    with whole records a recovery can stream up to (rosbags buffers the file otherwise)."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        self.bio.flush()  # the magic and header: the file is an mcap from the start
        self._lock_fd: int | None = _lock_storage_file(self.path)

    def close_chunk(self) -> None:
        if not self.chunk.msgs:  # the mcap spec: a chunk without messages has times 0
            self.chunk.message_start_time = self.chunk.message_end_time = 0
        super().close_chunk()
        self.bio.flush()

    def flush(self) -> None:
        """Close the pending chunk (if it holds anything) and hand it to the OS."""
        if self.chunk.bio.tell():
            self.close_chunk()

    def close(self, version: int, metadata: str) -> None:
        try:
            super().close(version, metadata)
        finally:
            self._unlock()

    def add_connection(self, connection: Any, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        for key, value in (("offered_qos_profiles", offered_qos_profiles),
                           ("topic_type_hash", connection.digest or "")):
            write_string(metadata, key)
            write_string(metadata, value)
        self.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                     connection.ext.serialization_format,
                                     metadata.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        """The same Message record as rosbags writes, packed in one go (the recorder's hot
        path: ~3x faster than the generic field-by-field writer)."""
        chunk = self.chunk
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        cid = connection.id
        self.channel_stats[cid] += 1
        bio = chunk.bio
        chunk.msgs[cid].append((timestamp, bio.tell()))
        bio.write(_MCAP_MESSAGE.pack(_MCAP_OP_MESSAGE, _MCAP_MESSAGE_FIELDS_BYTES + len(data),
                                     cid, 0, timestamp, timestamp))
        bio.write(data)
        if bio.tell() > _MCAP_CHUNK_BYTES:
            self.close_chunk()


class _AnyThreadSqlite3Writer(_LockedStorage, Sqlite3Writer):
    """rosbags' sqlite3 writer usable from the executor thread as well as the creating one
    (the Recorder serialises every call with its lock), in WAL mode while it writes:
    `flush()` commits, and a writer killed after that leaves the committed rows intact
    (rolling back only the open transaction). `close()` returns the database to a plain
    rollback journal, a single .db3 file as rosbags and rosbag2 write it."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        if compression == CompressionMode.STORAGE:
            raise BagError(f"{path}: the sqlite3 storage has no storage-side compression")
        self.path = path / f"{path.name}.db3"
        self.conn = sqlite3.connect(f"file:{self.path}", uri=True, check_same_thread=False)
        # NORMAL: a commit is durable against a killed process (not a power cut) without
        # an fsync per commit; the schema below is committed by executescript itself.
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=NORMAL")
        self.conn.executescript(self.SQLITE_SCHEMA)
        self.cursor = self.conn.cursor()
        self._lock_fd: int | None = _lock_storage_file(self.path)

    def flush(self) -> None:
        """Commit what was written so far."""
        self.conn.commit()

    def close(self, version: int, metadata: str) -> None:
        try:
            self.cursor.execute("INSERT INTO metadata(metadata_version, metadata) "
                                "VALUES(?, ?)", (version, metadata))
            self.conn.commit()
            self.conn.execute("PRAGMA journal_mode=DELETE")  # checkpoints, removes the WAL
            self.conn.execute("PRAGMA optimize")
            self.conn.close()
        finally:
            self._unlock()


class _JazzyWriter(Writer):
    STORAGE_PLUGINS = {StoragePlugin.MCAP: _JazzyMcapWriter,
                       StoragePlugin.SQLITE3: _AnyThreadSqlite3Writer}


def open_writer(path: str | os.PathLike[str], storage: str = DEFAULT_STORAGE) -> Writer:
    """An opened rosbag2 writer for a new bag folder (BagError if it exists)."""
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {', '.join(STORAGES)}, not {storage!r}")
    bag = Path(path)
    if bag.exists():
        raise BagError(f"{bag}: exists already; a bag is always written to a new folder")
    writer = _JazzyWriter(bag, version=METADATA_VERSION, storage_plugin=STORAGES[storage])
    try:
        writer.open()
    except Exception as exc:  # rosbags raises WriterError, OSError, sqlite3.Error
        raise BagError(f"{bag}: cannot create the bag: {exc}") from None
    return writer


def add_topic(writer: Writer, spec: tp.TopicSpec) -> Any:
    """Register a topic with its definition, RIHS01 hash and offered QoS."""
    return writer.add_connection(spec.name, spec.ros_type, typestore=typestore(),
                                 serialization_format="cdr",
                                 offered_qos_profiles=[rosbags_qos(spec.qos)])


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


def recorder_qos(qos: QoSProfile) -> QoSProfile:
    """The contract's reliability and durability (so every writer matches) with KEEP_ALL
    history: a reliable keep-all reader never drops a sample the writer sent."""
    return tp.with_history(qos, HistoryPolicy.KEEP_ALL)


def topic_spec(name: str, arms: Sequence[str] = ()) -> tp.TopicSpec:
    """The contract's spec for a topic name (ConfigError naming it when unknown: the
    names come from `--topics`)."""
    known = {s.name: s for s in tp.GRAPH_TOPICS}
    known.update({s.name: s for s in (tp.ros2_control_topic(a) for a in arms)})
    if name in known:
        return known[name]
    prefix, suffix = "/", "_effort_controller/commands"
    if name.startswith(prefix) and name.endswith(suffix) and len(name) > len(prefix + suffix):
        return tp.ros2_control_topic(name[len(prefix):-len(suffix)])
    raise ConfigError("", name, f"unknown topic (known: {', '.join(sorted(known))}, "
                      "/<arm>_effort_controller/commands)")


class Recorder:
    """Subscribes raw to `topics` on `node` and writes every sample's CDR bytes to a bag.

    `node` must be spun by the caller's executor (callbacks write on that thread).
    Subscriptions are reliable keep-all with the contract's durability, so nothing is
    dropped and transient-local topics (fault schedule, controller info) arrive even
    when published before the recorder started. Timestamps: see the module docstring.
    `counts` holds the messages written per topic. `close()` finalises the bag (index,
    summary, metadata.yaml). Until then the bag is flushed at least every
    FLUSH_INTERVAL_S of wall time (a closed mcap chunk, a sqlite3 commit), checked on each
    sample and in `flush_if_due()` (call it from an idle loop): a process killed before
    it could close leaves everything but the last interval on disk, and
    bag_recovery.recover_bag (`dualarm bag recover`) makes a complete bag of that.
    """

    def __init__(self, node: Any, bag_dir: str | os.PathLike[str],
                 topics: Iterable[tp.TopicSpec] | None = None,
                 storage: str = DEFAULT_STORAGE) -> None:
        specs = list(tp.GRAPH_TOPICS if topics is None else topics)
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ConfigError("--topics", "", f"a topic is listed twice: {names}")
        self.path = Path(bag_dir)
        self.storage = storage
        self.counts: dict[str, int] = {s.name: 0 for s in specs}
        self.dropped_after_close = 0
        self._node = node
        self._lock = threading.Lock()
        self._clock_ns = 0
        self._closed = False
        self._writer = open_writer(self.path, storage)
        self._flush_due = time.monotonic() + FLUSH_INTERVAL_S
        self._subs: list[Any] = []
        self._recorded: dict[str, Any] = {}
        # /clock last: an executor batch takes header-less samples before the clock
        # samples of the same batch, so they get a sim time never later than their
        # reception (one batch early at worst).
        for spec in sorted(specs, key=lambda s: s.name == tp.CLOCK.name):
            self._subscribe(spec, add_topic(self._writer, spec))
        if tp.CLOCK.name not in self.counts:
            self._subscribe(tp.CLOCK, None)
        with self._lock:  # topics and definitions on disk before the first sample
            self._flush_locked()

    def _flush_locked(self) -> None:
        self._writer.storage.flush()
        self._flush_due = time.monotonic() + FLUSH_INTERVAL_S

    def flush_if_due(self) -> None:
        """Flush when FLUSH_INTERVAL_S has passed since the last flush (cheap otherwise)."""
        if time.monotonic() < self._flush_due:
            return
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _subscribe(self, spec: tp.TopicSpec, connection: Any) -> None:
        stamp = stamp_reader(spec.ros_type)
        is_clock = spec.name == tp.CLOCK.name
        name = spec.name

        def on_sample(data: bytes) -> None:
            t_ns = stamp(data) if stamp is not None else self._clock_ns
            if is_clock:
                self._clock_ns = t_ns
            if connection is None:
                return
            with self._lock:
                if self._closed:
                    self.dropped_after_close += 1
                    return
                self._writer.write(connection, t_ns, data)
                self.counts[name] += 1
                if time.monotonic() >= self._flush_due:
                    self._flush_locked()

        sub = self._node.create_subscription(
            tp.message_class(spec.ros_type), spec.name, on_sample, recorder_qos(spec.qos),
            raw=True)
        self._subs.append(sub)
        if connection is not None:
            self._recorded[spec.name] = sub

    @property
    def node(self) -> Any:
        """The node the recorder's subscriptions live on."""
        return self._node

    @property
    def closed(self) -> bool:
        return self._closed

    def publisher_counts(self) -> dict[str, int]:
        """Writers matched per recorded topic (to wait for a graph before it starts)."""
        return {name: sub.get_publisher_count() for name, sub in self._recorded.items()}

    def close(self) -> Path:
        """Stop recording and finalise the bag; safe to call twice. Returns the bag folder."""
        with self._lock:
            if self._closed:
                return self.path
            self._closed = True
            try:
                self._writer.close()
            except Exception as exc:
                raise BagError(f"{self.path}: finalising the bag failed: {exc}") from None
        for sub in self._subs:
            try:
                self._node.destroy_subscription(sub)
            except Exception:  # the node may already be destroyed at shutdown
                pass
        self._subs.clear()
        self._recorded.clear()
        return self.path

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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


# ------------------------------------------------------------------ study logs as bags


def _joint_state(names: Sequence[str], stamp_ns: int, position: Any = (), velocity: Any = (),
                 effort: Any = ()) -> bytes:
    store = typestore()
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    time_t = store.types["builtin_interfaces/msg/Time"]
    header = store.types["std_msgs/msg/Header"](stamp=time_t(sec=sec, nanosec=nsec),
                                                frame_id="")
    msg = store.types["sensor_msgs/msg/JointState"](
        header=header, name=list(names),
        position=np.asarray(position, dtype=np.float64).reshape(-1),
        velocity=np.asarray(velocity, dtype=np.float64).reshape(-1),
        effort=np.asarray(effort, dtype=np.float64).reshape(-1))
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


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


def _string(text: str) -> bytes:
    store = typestore()
    return bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data=text),
                                     "std_msgs/msg/String"))


def _clock(stamp_ns: int) -> bytes:
    store = typestore()
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    msg = store.types["rosgraph_msgs/msg/Clock"](
        clock=store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec))
    return bytes(store.serialize_cdr(msg, "rosgraph_msgs/msg/Clock"))


def controller_info_json(law: str, joints: Sequence[str], n_arms: int, rate_hz: float,
                         gain_set: str = "", signals: Sequence[str] = ()) -> str:
    """The `/controller/info` JSON the controller node latches (see topics.CONTROLLER_INFO)."""
    return json.dumps({"law": law, "joints": list(joints), "n_arms": int(n_arms),
                       "gain_set": gain_set, "rate_hz": float(rate_hz),
                       "signals": list(signals)}, separators=(",", ":"))


def study_log_messages(log: Any, fault_messages: Sequence[Any], period_ns: int,
                       duration_s: float | None = None,
                       gain_set: str = "") -> list[tuple[tp.TopicSpec, int, bytes]]:
    """The graph's messages for a headless run (dualarm_study's RunSamples), as the nodes
    publish them.

    Per control step k at stamp t_k = k * period_ns: /clock, /joint_states (q, dq,
    effort = the command held from step k-1, zeros at k = 0, as the simulator reports
    it), /effort_commands (the command answering t_k), /controller/internals (the law's
    internals plus q_d), /simulator/ground_truth (true_accel = true disturbance +
    nominal_accel, direction_gain). Up front: the fault schedule (`fault_messages`, the
    rclpy ParameterEvents of dualarm_sim.faults.schedule_messages), /controller/info and
    a /study/events "started" event carrying `duration_s` (the scenario's length, so
    phases after a divergence keep their planned end); a diverged run ends with a
    "diverged" event, a plant fault with a "plant_fault" event, and joint-limit hits are
    "joint_limit" events.
    """
    joints = list(log.joint_names)
    nv = len(joints)
    steps = len(log.t_s)
    internals = dict(log.internals)
    internals["q_d"] = log.q_d_rad
    nominal = internals.get("nominal_accel")
    out: list[tuple[tp.TopicSpec, int, bytes]] = [
        (tp.FAULTS, 0, bytes(typestore().serialize_cdr(
            rosbags_message(msg, tp.FAULTS.ros_type), tp.FAULTS.ros_type)))
        for msg in fault_messages]
    out.append((tp.CONTROLLER_INFO, 0, _string(controller_info_json(
        log.law, joints, log.n_arms, NS_PER_S / period_ns, gain_set, list(internals)))))
    if duration_s is not None:
        out.append((tp.STUDY_EVENTS, 0, _string(tp.study_event_json("started", 0.0,
                                                                 duration_s=duration_s))))
    held = np.zeros(nv)
    for k in range(steps):
        t_ns = k * period_ns
        out.append((tp.CLOCK, t_ns, _clock(t_ns)))
        out.append((tp.JOINT_STATES, t_ns, _joint_state(joints, t_ns, log.q_rad[k],
                                                        log.dq_rad_s[k], held)))
        names, values = tp.pack_signals({s: v[k] for s, v in internals.items()}, joints)
        out.append((tp.CONTROLLER_INTERNALS, t_ns, _joint_state(names, t_ns, values)))
        out.append((tp.EFFORT_COMMANDS, t_ns, _joint_state(joints, t_ns,
                                                           effort=log.torque_nm[k])))
        truth = {"direction_gain": log.direction_gain[k]}
        if nominal is not None:
            truth["true_accel"] = log.true_disturbance[k] + nominal[k]
        names, values = tp.pack_signals(truth, joints)
        out.append((tp.GROUND_TRUTH, t_ns, _joint_state(names, t_ns, values)))
        held = log.torque_nm[k]
    if log.diverged_at_s is not None:
        t_ns = int(round(log.diverged_at_s * NS_PER_S))
        out.append((tp.STUDY_EVENTS, t_ns, _string(tp.study_event_json(
            "diverged", log.diverged_at_s, reason=log.divergence_reason or "diverged"))))
    if log.plant_fault is not None:
        t_s = log.plant_fault["t_s"]
        out.append((tp.STUDY_EVENTS, int(round(t_s * NS_PER_S)), _string(tp.study_event_json(
            "plant_fault", t_s, reason=log.plant_fault["reason"] or "plant fault"))))
    # The simulator announces limit hits as they come; here the run's totals, at its end.
    end_ns = (steps - 1) * period_ns if steps else 0
    for kind, joints_hit in (log.joint_limit_hits or {}).items():
        for joint, count in joints_hit.items():
            if count:
                out.append((tp.STUDY_EVENTS, end_ns, _string(tp.study_event_json(
                    "joint_limit", end_ns / NS_PER_S, joint=joint, kind=kind,
                    count=int(count)))))
    return out


def write_messages(path: str | os.PathLike[str],
                   messages: Iterable[tuple[tp.TopicSpec, int, bytes]],
                   storage: str = DEFAULT_STORAGE) -> Path:
    """Write (spec, timestamp_ns, cdr bytes) triples to a new bag; returns its folder."""
    writer = open_writer(path, storage)
    conns: dict[str, Any] = {}
    try:
        for spec, t_ns, data in messages:
            if spec.name not in conns:
                conns[spec.name] = add_topic(writer, spec)
            writer.write(conns[spec.name], int(t_ns), data)
    finally:
        writer.close()
    return Path(path)


def write_study_log_bag(path: str | os.PathLike[str], log: Any,
                        fault_messages: Sequence[Any], period_ns: int,
                        duration_s: float | None = None, storage: str = DEFAULT_STORAGE,
                        gain_set: str = "") -> Path:
    """A bag of a headless run exactly as a recorder on the node graph would write it."""
    return write_messages(path, study_log_messages(log, fault_messages, period_ns, duration_s,
                                                   gain_set), storage)


def bag_counts(contents: BagContents) -> Mapping[str, int]:
    """Messages per topic actually read back."""
    counts: dict[str, int] = dict.fromkeys(contents.topics, 0)
    for name, _, _ in contents.messages:
        counts[name] += 1
    return counts
