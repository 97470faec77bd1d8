"""The bag recorder: raw subscriptions to the graph's topics, every sample's CDR bytes
written as it arrived (no re-serialisation), so a bag replays bit-identical samples.

Record timestamps are **sim time**: the header stamp for messages that have one
(`/joint_states`, `/effort_commands`, `/controller/internals`, the ground truth, and
`/clock`'s own value), else the reception time mapped onto sim time, i.e. the latest
`/clock` sample the recorder took before it (0 before the first one): the fault
schedule (whose `stamp` is each fault's onset, not when it was sent), `/controller/info`,
`/study/events` and Float64MultiArray commands.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from . import topics as tp
from .bag import BagError, stamp_reader
from .bag_options import DEFAULT_STORAGE
from .bag_writer import add_topic, open_writer
from .errors import ConfigError
from .topics import HistoryPolicy, QoSProfile

#: The recorder hands what it has to the operating system at least this often (wall s):
#: an mcap chunk is closed and written, a sqlite3 transaction committed. A recorder
#: killed outright (SIGKILL, OOM) then leaves all but the last ~0.25 s on disk, and
#: `dualarm bag recover` rebuilds a bag from it (bag_recovery.py).
FLUSH_INTERVAL_S = 0.25


def recorder_qos(qos: QoSProfile) -> QoSProfile:
    """The contract's reliability and durability (so every writer matches) with KEEP_ALL
    history: a reliable keep-all reader never drops a sample the writer sent."""
    return tp.with_history(qos, HistoryPolicy.KEEP_ALL)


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
