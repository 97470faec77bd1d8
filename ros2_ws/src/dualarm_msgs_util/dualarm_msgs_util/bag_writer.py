"""Writing rosbag2 bags as Jazzy's rosbag2 does (see bag.py for the format), through
rosbags' writers made safe for a recorder: the storage file is locked while it is
written (so `dualarm bag recover` refuses a live bag) and `flush()` hands what was
written to the operating system (a closed mcap chunk, a sqlite3 commit), so a writer
killed outright leaves a file a recovery can read up to its last flush.
"""

from __future__ import annotations

import fcntl
import os
import sqlite3
import struct
from collections.abc import Iterable
from io import BytesIO
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as RbTime
from rosbags.rosbag2 import CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from . import topics as tp
from .bag import BagError, typestore
from .bag_options import DEFAULT_STORAGE
from .topics import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Jazzy's rosbag2 metadata version (offered_qos_profiles as a YAML sequence).
METADATA_VERSION = 9
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
#: RMW_DURATION_INFINITE as Jazzy writes it for default deadline/lifespan/lease.
_INFINITE = RbTime(9223372036, 854775807)
#: mcap Message record: opcode, record length, then channel id, sequence, log time,
#: publish time (the data follows); rosbags closes a chunk past 1 MiB.
_MCAP_MESSAGE = struct.Struct("<BQHIQQ")
_MCAP_OP_MESSAGE = 0x05
_MCAP_MESSAGE_FIELDS_BYTES = 2 + 4 + 8 + 8
_MCAP_CHUNK_BYTES = 2**20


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
