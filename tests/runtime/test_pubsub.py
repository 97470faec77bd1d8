"""Pub/sub round trips through real Cyclone DDS on 127.0.0.1 via the Executor."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util.runtime import typesys

RELIABLE = rt.QOS_DEFAULT
BEST_EFFORT = rt.QoSProfile(depth=10, reliability=rt.ReliabilityPolicy.BEST_EFFORT)
KEEP_ALL = rt.QoSProfile(history=rt.HistoryPolicy.KEEP_ALL)


def _js(i: int) -> object:
    js_cls = rt.message_type("sensor_msgs/msg/JointState")
    msg = js_cls(name=["arm1_j1", "arm2_j1"], position=[float(i), -float(i)],
                 velocity=[0.5, 0.25], effort=[])
    msg.header.stamp.sec, msg.header.stamp.nanosec = i, 7
    return msg


@pytest.mark.parametrize("qos", [RELIABLE, BEST_EFFORT, KEEP_ALL, rt.QOS_SYSTEM_DEFAULT],
                         ids=["reliable", "best_effort", "keep_all", "system_default"])
def test_round_trip_between_two_nodes(executor: rt.Executor, qos: rt.QoSProfile) -> None:
    js_cls = rt.message_type("sensor_msgs/msg/JointState")
    talker, listener = rt.create_node("talker"), rt.create_node("listener")
    got: list[object] = []
    sub = listener.create_subscription(js_cls, "/joint_states", got.append, qos)
    pub = talker.create_publisher(js_cls, "/joint_states", qos)
    executor.add_node(talker)
    executor.add_node(listener)
    assert executor.spin_until(lambda: pub.get_subscription_count() == 1, 10)
    assert sub.get_publisher_count() == 1
    sent = [_js(i) for i in range(5)]
    for i, msg in enumerate(sent):
        pub.publish(msg)
        if qos.depth == 1:  # keep-last 1: wait for each one before the next
            assert executor.spin_until(lambda i=i: len(got) > i, 10)
    assert executor.spin_until(lambda: len(got) >= len(sent), 10)
    assert got == sent


def test_transient_local_late_joiner_gets_latched_message(executor: rt.Executor) -> None:
    str_cls = rt.message_type("std_msgs/msg/String")
    talker = rt.create_node("scenario")
    pub = talker.create_publisher(str_cls, "/fault", rt.QOS_LATCHED)
    pub.publish(str_cls(data="old"))
    pub.publish(str_cls(data="latched"))
    listener = rt.create_node("late")
    got: list[object] = []
    listener.create_subscription(str_cls, "/fault", got.append, rt.QOS_LATCHED)
    executor.add_node(listener)
    assert executor.spin_until(lambda: got, 10)
    executor.spin_once(0.2)
    assert [m.data for m in got] == ["latched"]  # keep-last 1 history


def test_volatile_late_joiner_gets_nothing(executor: rt.Executor) -> None:
    str_cls = rt.message_type("std_msgs/msg/String")
    talker = rt.create_node("t")
    pub = talker.create_publisher(str_cls, "/chatter", rt.QOS_DEFAULT)
    pub.publish(str_cls(data="before"))
    listener = rt.create_node("l")
    got: list[object] = []
    listener.create_subscription(str_cls, "/chatter", got.append, rt.QOS_DEFAULT)
    executor.add_node(listener)
    assert executor.spin_until(lambda: pub.get_subscription_count() == 1, 10)
    pub.publish(str_cls(data="after"))
    assert executor.spin_until(lambda: got, 10)
    assert [m.data for m in got] == ["after"]


def test_raw_subscription_bytes_deserialise_with_rosbags(executor: rt.Executor) -> None:
    fma_cls = rt.message_type("std_msgs/msg/Float64MultiArray")
    dim_cls = rt.message_type("std_msgs/msg/MultiArrayDimension")
    node = rt.create_node("rec")
    raw: list[bytes] = []
    node.create_subscription(fma_cls, "/arm1_effort_controller/commands", raw.append,
                             rt.QOS_DEFAULT, raw=True)
    pub = node.create_publisher(fma_cls, "/arm1_effort_controller/commands", rt.QOS_DEFAULT)
    executor.add_node(node)
    assert executor.spin_until(lambda: pub.get_subscription_count() == 1, 10)
    msg = fma_cls(data=[1.5, -2.0, 3.25])
    msg.layout.dim = [dim_cls(label="joints", size=3, stride=3)]
    pub.publish(msg)
    assert executor.spin_until(lambda: raw, 10)
    assert isinstance(raw[0], bytes)
    back = typesys.typestore().deserialize_cdr(raw[0], "std_msgs/msg/Float64MultiArray")
    assert back.data.tolist() == [1.5, -2.0, 3.25]
    assert back.layout.dim[0].label == "joints"


def test_publishing_ready_bytes_reaches_typed_subscribers(executor: rt.Executor) -> None:
    """The replayer path: bytes from rosbags go out unchanged and decode on the other side."""
    wrench_cls = rt.message_type("geometry_msgs/msg/WrenchStamped")  # generic codec path
    node = rt.create_node("replayer")
    got: list[object] = []
    node.create_subscription(wrench_cls, "/ext_force", got.append, rt.QOS_DEFAULT)
    pub = node.create_publisher(wrench_cls, "/ext_force", rt.QOS_DEFAULT)
    executor.add_node(node)
    assert executor.spin_until(lambda: pub.get_subscription_count() == 1, 10)
    msg = wrench_cls()
    msg.header.frame_id = "arm1_tool"
    msg.wrench.force.x, msg.wrench.torque.z = 4.0, -1.0
    data = bytes(typesys.typestore().serialize_cdr(typesys.to_rosbags(msg),
                                                   "geometry_msgs/msg/WrenchStamped"))
    pub.publish(data)
    pub.publish(msg)
    assert executor.spin_until(lambda: len(got) == 2, 10)
    assert got == [msg, msg]


def test_background_spin_with_publishing_from_main_thread(executor: rt.Executor) -> None:
    import threading

    clock_cls = rt.message_type("rosgraph_msgs/msg/Clock")
    node = rt.create_node("bg")
    done = threading.Event()
    got: list[int] = []

    def on_clock(msg: object) -> None:
        got.append(msg.clock.sec)  # type: ignore[attr-defined]
        if len(got) == 20:
            done.set()

    executor.add_node(node)
    executor.spin_in_background()
    node.create_subscription(clock_cls, "/clock", on_clock, KEEP_ALL)  # added while spinning
    pub = node.create_publisher(clock_cls, "/clock", KEEP_ALL)
    for _ in range(200):
        if pub.get_subscription_count():
            break
        threading.Event().wait(0.02)
    for sec in range(20):
        msg = clock_cls()
        msg.clock.sec = sec
        pub.publish(msg)
    assert done.wait(10)
    assert got == list(range(20))


def test_two_processes_discover_each_other_on_localhost(executor: rt.Executor,
                                                        runtime: int) -> None:
    """A second process publishes; unicast-only localhost discovery must find it."""
    str_cls = rt.message_type("std_msgs/msg/String")
    node = rt.create_node("listener")
    got: list[str] = []
    node.create_subscription(str_cls, "/hello", lambda m: got.append(m.data), rt.QOS_LATCHED)
    executor.add_node(node)
    script = textwrap.dedent(f"""
        import time
        from dualarm_msgs_util import runtime as rt
        rt.init(args=[], domain_id={runtime})
        node = rt.create_node("talker")
        pub = node.create_publisher(rt.message_type("std_msgs/msg/String"), "/hello",
                                    rt.QOS_LATCHED)
        pub.publish(rt.message_type("std_msgs/msg/String")(data="from another process"))
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        rt.shutdown()
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-c", script], env=env)
    try:
        assert executor.spin_until(lambda: got, 20)
    finally:
        proc.wait(30)
    assert got == ["from another process"]
    assert proc.returncode == 0


def test_destroying_nodes_and_endpoints_while_executor_runs(executor: rt.Executor) -> None:
    str_cls = rt.message_type("std_msgs/msg/String")
    node = rt.create_node("short_lived")
    sub = node.create_subscription(str_cls, "/x", lambda m: None, RELIABLE)
    executor.add_node(node)
    executor.spin_once(0.05)
    node.destroy_subscription(sub)
    executor.spin_once(0.05)
    node.destroy_node()
    executor.spin_once(0.05)
    with pytest.raises(TypeError):
        rt.create_node("n2").create_publisher(rt.message_type("std_msgs/msg/Header"), "/x", 1)
