"""`dualarm bag recover`: a complete bag from one whose writer was killed.

A recorder killed outright (SIGKILL, out of memory, power to the process cut) never
writes the mcap summary and footer or `metadata.yaml`, and its last sqlite3
transaction stays open: neither rosbags nor `ros2 bag` opens such a bag. What it did
write is sound, because bag_recorder.Recorder flushes at least every
bag_recorder.FLUSH_INTERVAL_S:

- mcap: whole chunks, each followed by its message index. An mcap file is a stream of
  (opcode, length, body) records, so a reader can walk it from the magic up to the
  first record the file does not hold whole; everything before is kept, the rest is
  counted as discarded bytes.
- sqlite3 (written in WAL mode): SQLite itself replays the committed transactions from
  the `-wal` file and drops the uncommitted tail, whose size we report.

The salvaged messages are written, in their recorded order and with their recorded
definitions, QoS and type hashes, to a new bag of the same storage (index, summary,
metadata.yaml); it takes the damaged file's place and the damaged file is kept beside
it as `<file>.damaged`. A bag that reads fully is left alone.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import decompress

from .bag import BagError, bag_counts, read_bag, typestore
from .bag_writer import open_writer, storage_file_in_use

METADATA = "metadata.yaml"
STORAGE_SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}
#: The damaged original is kept beside the rebuilt file under its name plus this.
DAMAGED_SUFFIX = ".damaged"
#: Where the new bag is built before it replaces the damaged one (inside the bag folder).
WORK_DIR = ".recovering"
#: SQLite's files beside a database while it is open (WAL mode, or a rollback journal).
SQLITE_SIDE_FILES = ("-wal", "-shm", "-journal")

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = (
    0x02, 0x03, 0x04, 0x05, 0x06, 0x0F)
_RECORD_HEAD = struct.Struct("<BQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, crc
#: What a damaged record raises while it is parsed.
_PARSE_ERRORS = (struct.error, ValueError, ReaderError, IndexError, KeyError)

#: SQLite WAL: 32-byte header (salts at bytes 16..24), frames of a 24-byte header (the
#: database size after commit at bytes 4..8, non-zero on a commit frame; salts at 8..16)
#: and one page.
_WAL_HEADER_BYTES = 32
_WAL_FRAME_HEADER_BYTES = 24
_WAL_HEADER = struct.Struct(">IIIIII")
_WAL_FRAME = struct.Struct(">IIII")


@dataclass
class RecoveredTopic:
    """A topic as the damaged bag declared it (definition, hash, offered QoS)."""

    name: str
    ros_type: str
    msgdef: str
    type_hash: str
    serialization_format: str
    qos: list[Qos]


@dataclass
class Recovery:
    """What `recover_bag` found and did."""

    bag: Path
    storage: str
    source: Path
    counts: dict[str, int]
    damaged: bool
    discarded_bytes: int = 0
    #: Where the discarded bytes were: "of <file> from offset N", "of the WAL".
    discarded_where: str = ""
    kept_as: Path | None = None
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        """A few lines for the user: per topic counts, the bytes thrown away, where the
        original is."""
        total = sum(self.counts.values())
        if not self.damaged:
            return (f"{self.bag}: not damaged ({self.storage}, {total} messages, it reads "
                    "completely); nothing changed")
        lines = [f"{self.bag}: rebuilt a complete {self.storage} bag from {self.source.name}, "
                 f"{total} messages:"]
        width = max((len(n) for n in self.counts), default=0)
        lines += [f"  {name:<{width}}  {n:>8}" for name, n in self.counts.items()]
        where = f" {self.discarded_where}" if self.discarded_where else ""
        lines.append(f"  discarded: {self.discarded_bytes} bytes at the end{where}")
        lines += [f"  {note}" for note in self.notes]
        if self.kept_as is not None:
            lines.append(f"  the damaged original is kept as {self.kept_as}")
        return "\n".join(lines)


# ------------------------------------------------------------------ mcap


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError("string beyond its record")
    return buf[pos + 4:end].decode(), end


def _channel_metadata(buf: bytes, pos: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    end = pos + n
    out = {}
    while pos < end:
        key, pos = _string(buf, pos)
        out[key], pos = _string(buf, pos)
    return out, end


class McapSalvage:
    """Walks an mcap file record by record up to its first incomplete or damaged record.

    `messages()` yields (channel id, log time ns, data) of every whole record, a chunk's
    only once the whole chunk parsed; `topics` learns each channel before its messages.
    Afterwards `good_end` is the offset after the last record kept, `size` the file's.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = path.stat().st_size
        self.good_end = 0
        self.reached_data_end = False
        self.topics: dict[int, RecoveredTopic] = {}
        self.orphans = 0
        self._schemas: dict[int, tuple[str, str]] = {}

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        with self.path.open("rb") as f:
            magic = f.read(len(MCAP_MAGIC))
            if magic != MCAP_MAGIC:
                what = "empty: the recorder was killed before it wrote anything" if not magic \
                    else "not an mcap file (its magic bytes are wrong)"
                raise BagError(f"{self.path}: {what}; nothing to recover")
            self.good_end = pos = len(MCAP_MAGIC)
            while True:
                head = f.read(_RECORD_HEAD.size)
                if len(head) < _RECORD_HEAD.size:
                    return
                op, length = _RECORD_HEAD.unpack(head)
                if length > self.size - pos - _RECORD_HEAD.size:
                    return  # the record runs past the end of the file: cut off here
                body = f.read(length)
                try:
                    found = self._record(op, body)
                except _PARSE_ERRORS:
                    return  # a damaged record: keep what came before it
                yield from found
                pos += _RECORD_HEAD.size + length
                self.good_end = pos
                if op in (_OP_DATA_END, _OP_FOOTER):
                    self.reached_data_end = True
                    return

    def _record(self, op: int, body: bytes) -> list[tuple[int, int, bytes]]:
        """The messages of one record (schemas and channels are taken in passing)."""
        if op == _OP_SCHEMA:
            self._schema(body)
        elif op == _OP_CHANNEL:
            self._channel(body)
        elif op == _OP_MESSAGE:
            return self._message(body)
        elif op == _OP_CHUNK:
            return self._chunk(body)
        return []

    def _schema(self, body: bytes) -> None:
        (sid,) = _U16.unpack_from(body, 0)
        name, pos = _string(body, 2)
        _encoding, pos = _string(body, pos)
        (n,) = _U32.unpack_from(body, pos)
        self._schemas[sid] = (name, body[pos + 4:pos + 4 + n].decode())

    def _channel(self, body: bytes) -> None:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, pos = _string(body, 4)
        encoding, pos = _string(body, pos)
        meta, _ = _channel_metadata(body, pos)
        if sid not in self._schemas:
            return  # schemaless: its messages cannot be typed, they count as orphans
        ros_type, msgdef = self._schemas[sid]
        self.topics.setdefault(cid, RecoveredTopic(
            topic, ros_type, msgdef, meta.get("topic_type_hash", ""), encoding,
            parse_qos(meta.get("offered_qos_profiles", ""))))

    def _message(self, body: bytes) -> list[tuple[int, int, bytes]]:
        cid, _seq, log_time, _pub = _MESSAGE_HEAD.unpack_from(body, 0)
        if cid not in self.topics:
            self.orphans += 1
            return []
        return [(cid, log_time, body[_MESSAGE_HEAD.size:])]

    def _chunk(self, body: bytes) -> list[tuple[int, int, bytes]]:
        _start, _end, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
        compression, pos = _string(body, _CHUNK_HEAD.size)
        (n,) = _U64.unpack_from(body, pos)
        pos += 8
        if pos + n > len(body):
            raise ValueError("chunk data beyond its record")
        inner = decompress(body[pos:pos + n], compression, size, crc)
        out: list[tuple[int, int, bytes]] = []
        pos = 0
        while pos < len(inner):
            op, length = _RECORD_HEAD.unpack_from(inner, pos)
            start = pos + _RECORD_HEAD.size
            if start + length > len(inner):
                raise ValueError("record beyond its chunk")
            out += self._record(op, inner[start:start + length])
            pos = start + length
        return out


# ------------------------------------------------------------------ sqlite3


def wal_uncommitted_bytes(wal: Path) -> int:
    """Bytes at the end of a WAL file that no commit covers (SQLite drops them)."""
    if not wal.is_file():
        return 0
    data = wal.read_bytes()
    if len(data) < _WAL_HEADER_BYTES:
        return len(data)
    _magic, _version, page_size, _seq, salt1, salt2 = _WAL_HEADER.unpack_from(data, 0)
    frame = _WAL_FRAME_HEADER_BYTES + page_size
    pos = committed_end = _WAL_HEADER_BYTES
    while pos + frame <= len(data):
        _page, db_size, s1, s2 = _WAL_FRAME.unpack_from(data, pos)
        if (s1, s2) != (salt1, salt2):
            break  # frames of an earlier WAL generation: not this writer's
        pos += frame
        if db_size:
            committed_end = pos
    tail = len(data) - pos if pos + frame > len(data) else 0
    return pos - committed_end + tail


def _columns(conn: sqlite3.Connection, table: str) -> set[str]:
    return {row[1] for row in conn.execute(f"PRAGMA table_info({table})")}


class Sqlite3Salvage:
    """The committed rows of a rosbag2 sqlite3 database (SQLite replays its WAL)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.discarded_bytes = wal_uncommitted_bytes(path.with_name(path.name + "-wal"))
        self.topics: dict[int, RecoveredTopic] = {}

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        try:
            conn = sqlite3.connect(f"file:{self.path}?mode=rw", uri=True)
        except sqlite3.Error as exc:
            raise BagError(f"{self.path}: cannot open the database: {exc}") from None
        try:
            try:
                tables = _tables(conn)
                if not {"topics", "messages"} <= tables:
                    raise BagError(f"{self.path}: not a rosbag2 database (no topics or "
                                   "messages table); nothing to recover")
                self._read_topics(conn, tables)
                rows = conn.execute(
                    "SELECT topic_id, timestamp, data FROM messages ORDER BY id")
                for cid, t_ns, data in rows:
                    if cid in self.topics:
                        yield cid, int(t_ns), bytes(data)
            except sqlite3.DatabaseError as exc:
                raise BagError(f"{self.path}: damaged database: {exc}") from None
        finally:
            conn.close()  # the last connection checkpoints and removes the WAL

    def _read_topics(self, conn: sqlite3.Connection, tables: set[str]) -> None:
        defs: dict[str, str] = {}
        if "message_definitions" in tables:
            defs = dict(conn.execute(
                "SELECT topic_type, encoded_message_definition FROM message_definitions"))
        cols = _columns(conn, "topics")
        qos_col = "offered_qos_profiles" if "offered_qos_profiles" in cols else "''"
        hash_col = "type_description_hash" if "type_description_hash" in cols else "''"
        for cid, name, ros_type, fmt, qos, digest in conn.execute(
                f"SELECT id, name, type, serialization_format, {qos_col}, {hash_col} "
                "FROM topics ORDER BY id"):
            self.topics[cid] = RecoveredTopic(name, ros_type, defs.get(ros_type, ""),
                                              digest or "", fmt, parse_qos(qos or ""))


def _tables(conn: sqlite3.Connection) -> set[str]:
    return {row[0] for row in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}


# ------------------------------------------------------------------ the rebuild


def _storage_files(bag: Path) -> list[Path]:
    return sorted(p for p in bag.iterdir() if p.is_file() and p.suffix in STORAGE_SUFFIXES)


def _add_topic(writer: Any, topic: RecoveredTopic) -> Any:
    """The topic on the new bag with the damaged bag's definition, hash and QoS (from our
    type store when the damaged bag lost them)."""
    msgdef, type_hash = topic.msgdef, topic.type_hash
    try:
        if not msgdef:
            msgdef = typestore().generate_msgdef(topic.ros_type, ros_version=2)[0]
        if not type_hash:
            type_hash = typestore().hash_rihs01(topic.ros_type)
    except Exception as exc:  # a type outside Jazzy's store, without a definition
        raise BagError(f"topic {topic.name}: no definition of {topic.ros_type} in the bag or "
                       f"in ROS 2 Jazzy's types ({exc})") from None
    return writer.add_connection(topic.name, topic.ros_type, msgdef=msgdef, rihs01=type_hash,
                                 serialization_format=topic.serialization_format,
                                 offered_qos_profiles=topic.qos)


def _rebuild(salvage: McapSalvage | Sqlite3Salvage, new_bag: Path,
             storage: str) -> dict[str, int]:
    """Write the salvaged messages to a new bag; messages per topic."""
    writer = open_writer(new_bag, storage)
    conns: dict[int, Any] = {}
    counts: dict[str, int] = {}
    try:
        for cid, t_ns, data in salvage.messages():
            if cid not in conns:
                conns[cid] = _add_topic(writer, salvage.topics[cid])
                counts.setdefault(salvage.topics[cid].name, 0)
            writer.write(conns[cid], t_ns, data)
            counts[salvage.topics[cid].name] += 1
        for cid, topic in salvage.topics.items():  # topics that never got a message
            if cid not in conns:
                conns[cid] = _add_topic(writer, topic)
                counts.setdefault(topic.name, 0)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return counts


def _free_name(path: Path) -> Path:
    candidate = path.with_name(path.name + DAMAGED_SUFFIX)
    k = 1
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.name}{DAMAGED_SUFFIX}-{k}")
    return candidate


def recover_bag(path: str | os.PathLike[str]) -> Recovery:
    """Make the bag at `path` (its folder or its storage file) complete and readable.

    A bag that reads fully is left as it is (Recovery.damaged False). BagError names
    the folder or file when it is not a bag or nothing can be recovered from it.
    """
    bag = Path(path)
    if bag.is_file() and bag.suffix in STORAGE_SUFFIXES:
        bag = bag.parent
    if not bag.is_dir():
        raise BagError(f"{bag}: no such bag folder")
    files = _storage_files(bag)
    if not files:
        raise BagError(f"{bag}: not a rosbag2 bag (no .mcap or .db3 file in it)")
    if len(files) > 1:
        raise BagError(f"{bag}: holds {len(files)} storage files "
                       f"({', '.join(f.name for f in files)}); recover rebuilds one-file bags")
    source = files[0]
    storage = STORAGE_SUFFIXES[source.suffix]
    if storage_file_in_use(source):
        raise BagError(f"{source}: a recorder is still writing it; stop the recorder first "
                       "(it completes the bag itself on SIGINT or SIGTERM)")
    if (bag / METADATA).is_file():
        try:
            contents = read_bag(bag)
        except BagError:
            pass  # damaged: rebuild below
        else:
            return Recovery(bag, storage, source, dict(bag_counts(contents)), damaged=False)
    work = bag / WORK_DIR
    shutil.rmtree(work, ignore_errors=True)  # a recovery interrupted earlier
    try:
        work.mkdir()
    except OSError as exc:  # a bag in a folder we may read but not write
        raise BagError(f"{bag}: cannot rebuild the bag there ({exc.strerror or exc})") from None
    try:
        salvage: McapSalvage | Sqlite3Salvage = (McapSalvage(source) if storage == "mcap"
                                                 else Sqlite3Salvage(source))
        new_bag = work / bag.name
        counts = _rebuild(salvage, new_bag, storage)
        if not salvage.topics:
            raise BagError(f"{source}: holds no complete topic record; nothing to recover")
        recovery = Recovery(bag, storage, source, counts, damaged=True)
        if isinstance(salvage, McapSalvage):
            recovery.discarded_bytes = salvage.size - salvage.good_end
            if recovery.discarded_bytes:
                recovery.discarded_where = (f"of {source.name} from offset {salvage.good_end} "
                                            "(an incomplete record)")
            if salvage.orphans:
                recovery.notes.append(f"{salvage.orphans} messages of a channel the file "
                                      "never declared were left out")
        else:
            recovery.discarded_bytes = salvage.discarded_bytes
            recovery.discarded_where = "of the write-ahead log (never committed)"
        recovery.kept_as = _swap_in(bag, source, new_bag)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    read_bag(bag)  # the result must read completely, or BagError says why
    return recovery


def _swap_in(bag: Path, source: Path, new_bag: Path) -> Path:
    """Put the rebuilt files in place of the damaged ones; metadata.yaml last, so an
    interrupted swap leaves a bag that `recover` still sees as damaged."""
    kept = _free_name(source)
    source.rename(kept)
    for side in SQLITE_SIDE_FILES:
        extra = source.with_name(source.name + side)
        if extra.exists():
            extra.rename(kept.with_name(kept.name + side))
    if (bag / METADATA).exists():
        (bag / METADATA).rename(_free_name(bag / METADATA))
    rebuilt = next(p for p in new_bag.iterdir() if p.suffix in STORAGE_SUFFIXES)
    rebuilt.rename(bag / rebuilt.name)
    (new_bag / METADATA).rename(bag / METADATA)
    return kept
