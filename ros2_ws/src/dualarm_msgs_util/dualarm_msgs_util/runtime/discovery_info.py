"""Announce the Cyclone backend's nodes on ``ros_discovery_info`` so ROS 2 tools list them.

``ros2 topic list/echo`` see our bare DDS endpoints, but ``ros2 node list`` (and the
node names in ``ros2 topic info -v``) come from rmw_dds_common's graph cache, which
only learns about nodes from ``ParticipantEntitiesInfo`` samples on the DDS topic
``ros_discovery_info`` (no ``rt/`` prefix). Like rmw_cyclonedds_cpp we publish one
sample per participant - its 16-byte GUID and, per node, namespace, name and the
GUIDs of the node's readers and writers - on a reliable, transient-local, keep-last-1
writer, and republish whenever a node or endpoint comes or goes.

The graph hook in ``cyclone`` calls :class:`Announcer` on the thread making the
change. Nothing here reads built-in discovery topics (cyclonedds 11.0.1 crashes on
``take()`` from them).
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any

from cyclonedds._clayer import ddspy_write
from cyclonedds.core import DDSException, Policy, Qos
from cyclonedds.pub import DataWriter

from . import typesys

if TYPE_CHECKING:
    from .cyclone import GraphSnapshot, _Context

TOPIC = "ros_discovery_info"
ROS_TYPE = "rmw_dds_common/msg/ParticipantEntitiesInfo"
#: Jazzy's hash (rmw_dds_common 3.x, Gid = char[16]); rosbags' own is wrong for char fields.
TYPE_HASH = "RIHS01_91a0593bacdcc50ea9bdcf849a938b128412cc1ea821245c663bcd26f83c295e"
#: Participant USER_DATA rmw_cyclonedds_cpp sets; the graph cache reads the enclave from it.
ENCLAVE_USER_DATA = b"enclave=/;"
GID_SIZE = 16
_DDS_INFINITY = 0x7FFFFFFFFFFFFFFF


def participant_qos() -> Qos:
    """Participant QoS carrying ``enclave=/;`` like a ROS 2 participant."""
    return Qos(Policy.Userdata(ENCLAVE_USER_DATA))


def writer_qos() -> Qos:
    """rmw_cyclonedds_cpp's ros_discovery_info writer: reliable, transient-local, keep-last 1."""
    history = Policy.History.KeepLast(1)
    return Qos(
        history,
        Policy.Reliability.Reliable(_DDS_INFINITY),
        Policy.Durability.TransientLocal,
        Policy.DurabilityService(0, history, -1, -1, -1),
        Policy.WriterDataLifecycle(autodispose=False),
        Policy.Userdata(f"typehash={TYPE_HASH};".encode()),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def _gid(cls: type, guid: bytes) -> Any:
    if len(guid) != GID_SIZE:
        raise ValueError(f"a GUID has {GID_SIZE} bytes, got {len(guid)}")
    return cls(data=list(guid))


def build_message(snapshot: GraphSnapshot) -> Any:
    """The ParticipantEntitiesInfo (Cyclone backend class) describing ``snapshot``."""
    info_cls = typesys.message_class(ROS_TYPE)
    node_cls = typesys.message_class("rmw_dds_common/msg/NodeEntitiesInfo")
    gid_cls = typesys.message_class("rmw_dds_common/msg/Gid")
    nodes = [node_cls(node_namespace=n.namespace, node_name=n.name,
                      reader_gid_seq=[_gid(gid_cls, g) for g in n.reader_gids],
                      writer_gid_seq=[_gid(gid_cls, g) for g in n.writer_gids])
             for n in snapshot.nodes]
    return info_cls(gid=_gid(gid_cls, snapshot.participant_gid), node_entities_info_seq=nodes)


def encode(snapshot: GraphSnapshot) -> bytes:
    """XCDR1 little-endian bytes of the announcement, padded to 4 as a DDS writer sends them."""
    data = build_message(snapshot).serialize(use_version_2=False)
    return data + b"\0" * (-len(data) & 3)


class Announcer:
    """Graph hook: keeps one ros_discovery_info writer per context and writes on change."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._ctx: _Context | None = None
        self._writer: DataWriter | None = None
        self._last: bytes | None = None

    def __call__(self, ctx: _Context, snapshot: GraphSnapshot) -> None:
        """Publish ``snapshot`` if it differs from the last one; release on shutdown."""
        with self._lock:
            if self._ctx is not ctx:  # a new init(): the old writer died with its participant
                self._ctx, self._writer, self._last = ctx, None, None
            closing = ctx.shutdown_event.is_set()
            if closing and self._writer is None:
                return
            data = encode(snapshot)
            if data != self._last:
                self._write(ctx, data)
                self._last = data
            if closing and not snapshot.nodes:
                self._release()

    def _write(self, ctx: _Context, data: bytes) -> None:
        if self._writer is None:
            topic = ctx.topic(TOPIC, ROS_TYPE)
            self._writer = DataWriter(ctx.participant, topic, writer_qos())
        ret = ddspy_write(self._writer._ref, data)
        if ret < 0:
            raise DDSException(ret, f"writing on '{TOPIC}'")

    def _release(self) -> None:
        from .cyclone import _dds_delete

        _dds_delete(self._writer)
        self._writer, self._ctx, self._last = None, None, None


def install() -> Announcer:
    """Register a fresh announcer as the Cyclone backend's graph hook (done on import)."""
    from . import cyclone

    announcer = Announcer()
    cyclone.set_graph_hook(announcer)
    return announcer
