"""A hostile neighbour on the domain: malformed messages and parameter requests.

For the fuzz test (tests/graph/test_fuzz.py) and its longer form (bench/bench_fuzz.py):
every message type a graph node reads gets random instances that are wrong in the ways
a broken or hostile publisher's are (unknown, missing and repeated names, wrong lengths
up to tens of thousands of elements, NaN, inf and extreme numbers, negative and
out-of-range stamps), mixed with well-formed ones; `parameter_request` draws
SetParameters requests of existing and unknown names with values of every type.
Everything is drawn from one seeded generator, so a failure reproduces from its seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import (
    Parameter,
    ParameterDescriptor,
    ParameterEvent,
    ParameterType,
    ParameterValue,
)
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from dualarm_description.reference import SCENARIO_TREE
from dualarm_msgs_util import topics
from dualarm_msgs_util.config import (
    DEFAULT_SCENARIO_FILE,
    WILDCARD_NODE,
    parameter_file_text,
    resolve_path,
)
from dualarm_msgs_util.errors import GraphError
from dualarm_msgs_util.node_main import spin_until
from dualarm_msgs_util.stamps import stamp_ns
from dualarm_sim.scenario import scenario_tree

#: Numbers that break arithmetic that forgot to check (and ordinary ones).
EXTREME_NUMBERS = (0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, 5e-324, 1e6, -1e6, 1e150, 1e300,
                   1.7976931348623157e308, -1.7976931348623157e308, math.inf, -math.inf,
                   math.nan, 2.0**31, 2.0**63)
#: Integers at the edges of int32, uint32 and int64 (stamps, counts, indices).
EXTREME_INTEGERS = (0, 1, -1, 2**31 - 1, -(2**31), 2**32 - 1, 999_999_999, 1_000_000_000,
                    2**63 - 1, -(2**63))
#: The longest array a message gets (elements): big enough to cost a careless reader
#: time, small enough that a few hundred messages stay quick to send.
MAX_LENGTH = 20_000
#: Fault-parameter stems a fault message may name.
FAULT_STEMS = ("direction", "friction", "wrench", "mass_scale", "schedule")


class HostileNeighbour:
    """Random malformed (and some well-formed) messages of the graph's input types."""

    def __init__(self, seed: int, joints: Sequence[str], arms: Sequence[str]) -> None:
        self.rng = np.random.default_rng(seed)
        self.joints = list(joints)
        self.arms = list(arms)
        #: Message builders by ROS type name.
        self.builders: dict[str, Callable[[], object]] = {
            "sensor_msgs/msg/JointState": self.joint_state,
            "std_msgs/msg/Float64MultiArray": self.float_array,
            "rcl_interfaces/msg/ParameterEvent": self.parameter_event,
            "rosgraph_msgs/msg/Clock": self.clock,
            "std_msgs/msg/String": self.string,
        }

    # -- pieces ----------------------------------------------------------------------------
    def _chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def _length(self, usual: int) -> int:
        """Mostly the usual length, sometimes none, one off, or huge."""
        pick = self.rng.random()
        if pick < 0.5:
            return usual
        if pick < 0.65:
            return 0
        if pick < 0.85:
            return max(0, usual + int(self.rng.choice([-1, 1, 2])))
        return int(self.rng.integers(usual + 1, MAX_LENGTH))

    def number(self) -> float:
        if self._chance(0.4):
            return float(self.rng.choice(EXTREME_NUMBERS))
        return float(self.rng.normal(0.0, 10.0))

    def numbers(self, n: int) -> list[float]:
        if n > 64:  # a long array: one draw per element would be slow to build
            return self.rng.normal(0.0, 1e6, n).tolist()
        return [self.number() for _ in range(n)]

    def integer(self) -> int:
        if self._chance(0.5):
            return int(self.rng.choice(EXTREME_INTEGERS))
        return int(self.rng.integers(-1000, 1000))

    def names(self, n: int) -> list[str]:
        """Joint names: right ones, unknown, repeated, empty."""
        out = []
        for i in range(n):
            pick = self.rng.random()
            if pick < 0.75 and self.joints:
                out.append(self.joints[i % len(self.joints)])
            elif pick < 0.85:
                out.append(str(self.rng.choice(self.joints)) if self.joints else "")
            elif pick < 0.95:
                out.append(f"joint_{int(self.rng.integers(0, 1 << 30))}")
            else:
                out.append("")
        return out

    def stamp(self, msg_stamp) -> None:
        """A stamp: ordinary, negative, or with nanoseconds out of range."""
        sec = self.integer() if self._chance(0.5) else int(self.rng.integers(0, 100))
        nanosec = (int(self.rng.integers(0, 10**9)) if self._chance(0.7)
                   else int(self.rng.choice([10**9, 2**32 - 1])))
        msg_stamp.sec = int(np.clip(sec, -(2**31), 2**31 - 1))
        msg_stamp.nanosec = int(np.clip(nanosec, 0, 2**32 - 1))

    # -- messages --------------------------------------------------------------------------
    def joint_state(self) -> JointState:
        msg = JointState()
        self.stamp(msg.header.stamp)
        n = self._length(len(self.joints))
        msg.name = self.names(min(n, 2048))
        msg.position = self.numbers(self._length(len(msg.name)))
        msg.velocity = self.numbers(self._length(len(msg.name)))
        msg.effort = self.numbers(self._length(len(msg.name)))
        return msg

    def float_array(self) -> Float64MultiArray:
        msg = Float64MultiArray()
        msg.data = self.numbers(self._length(len(self.joints) // max(1, len(self.arms))))
        if self._chance(0.2):
            msg.layout.dim = [MultiArrayDimension(label="x", size=self.integer() % 2**32,
                                                  stride=self.integer() % 2**32)]
        return msg

    def clock(self) -> Clock:
        msg = Clock()
        self.stamp(msg.clock)
        return msg

    def string(self) -> String:
        text = self.rng.choice(['{"event": "stopped", "t_s": 1e309}', "", "{", "null",
                                '{"event": 7}', "x" * int(self.rng.integers(0, MAX_LENGTH))])
        return String(data=str(text))

    def fault_name(self) -> str:
        stem = str(self.rng.choice(FAULT_STEMS))
        target = (str(self.rng.choice(self.joints + self.arms)) if self._chance(0.8)
                  else f"nobody_{int(self.rng.integers(0, 1000))}")
        if stem == "friction":
            field = str(self.rng.choice(["viscous_nm_s_rad", "coulomb_nm", "epsilon_rad_s",
                                         "bogus"]))
            return f"friction.{target}.{field}"
        if stem == "wrench":
            return f"wrench.{target}.{self.rng.choice(['force_n', 'torque_nm', 'x'])}"
        if stem == "schedule":
            return f"schedule.{self.rng.choice(['phase', 'index', 'count', 'other'])}"
        return f"{stem}.{target}"

    def parameter_value(self, wanted: int | None = None) -> ParameterValue:
        """A value of type `wanted` (None: any type, its content random)."""
        kind = int(self.rng.integers(0, 10)) if wanted is None else wanted
        value = ParameterValue(type=kind)
        if kind == ParameterType.PARAMETER_BOOL:
            value.bool_value = self._chance(0.5)
        elif kind == ParameterType.PARAMETER_INTEGER:
            value.integer_value = self.integer()
        elif kind == ParameterType.PARAMETER_DOUBLE:
            value.double_value = self.number()
        elif kind == ParameterType.PARAMETER_STRING:
            value.string_value = str(self.rng.choice(["", "hold", "realtime", "x" * 5000,
                                                      "proposed", "\u00e9"]))
        elif kind == ParameterType.PARAMETER_BYTE_ARRAY:
            value.byte_array_value = [bytes([int(b)]) for b in self.rng.integers(0, 256, 4)]
        elif kind == ParameterType.PARAMETER_BOOL_ARRAY:
            value.bool_array_value = [self._chance(0.5) for _ in range(self._length(3))]
        elif kind == ParameterType.PARAMETER_INTEGER_ARRAY:
            value.integer_array_value = [self.integer() for _ in range(min(self._length(3), 64))]
        elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
            value.double_array_value = self.numbers(self._length(3))
        elif kind == ParameterType.PARAMETER_STRING_ARRAY:
            value.string_array_value = self.names(min(self._length(3), 64))
        return value

    def parameter_event(self) -> ParameterEvent:
        msg = ParameterEvent(node=str(self.rng.choice(["/scenario", "/x", ""])))
        self.stamp(msg.stamp)
        params = [Parameter(name=self.fault_name(),
                            value=self.parameter_value(
                                None if self._chance(0.3)
                                else (ParameterType.PARAMETER_DOUBLE_ARRAY
                                      if self._chance(0.3) else ParameterType.PARAMETER_DOUBLE)))
                  for _ in range(min(self._length(4), 256))]
        where = self.rng.random()
        if where < 0.45:
            msg.new_parameters = params
        elif where < 0.9:
            msg.changed_parameters = params
        else:
            msg.deleted_parameters = params
        return msg

    def message(self, ros_type: str) -> object:
        """A random message of `ros_type` (one of `builders`)."""
        return self.builders[ros_type]()

    # -- parameter requests ----------------------------------------------------------------
    def parameter_request(self, descriptors: dict[str, ParameterDescriptor]) -> list[Parameter]:
        """One to three parameters for a SetParameters request: existing names with a
        value of their own type (mostly extreme) or of another, and unknown names."""
        out = []
        names = list(descriptors)
        for _ in range(int(self.rng.integers(1, 4))):
            if names and self._chance(0.85):
                name = str(self.rng.choice(names))
                own = descriptors[name].type
                value = self.parameter_value(own if self._chance(0.6) else None)
            else:
                name = f"no_such_parameter_{int(self.rng.integers(0, 100))}"
                value = self.parameter_value()
            out.append(Parameter(name=name, value=value))
        return out


def edge_values(descriptor: ParameterDescriptor) -> list[ParameterValue]:
    """The values at the edges of a numeric parameter's declared range (both ends), and
    for a double without one the numbers that break arithmetic: a node must honour or
    refuse each (1e300 s as a command age once overflowed the realtime simulator)."""
    kind = descriptor.type
    if kind == ParameterType.PARAMETER_DOUBLE:
        ends = [v for r in descriptor.floating_point_range for v in (r.from_value, r.to_value)]
        numbers = ends or [1e300, -1e300, math.inf, math.nan, 5e-324]
        return [ParameterValue(type=kind, double_value=float(x)) for x in numbers]
    if kind == ParameterType.PARAMETER_INTEGER:
        ends = [v for r in descriptor.integer_range for v in (r.from_value, r.to_value)]
        numbers = ends or [2**63 - 1, -(2**63)]
        return [ParameterValue(type=kind, integer_value=int(x)) for x in numbers]
    return []

#: The graph's nodes the fuzz goes after.
FUZZED_NODES = ("simulator", "controller", "scenario")
#: How long a parameter service may take to answer one request (s).
REQUEST_TIMEOUT_S = 10.0
#: Messages are sent in bursts of this many, then the executor spins briefly: a reliable
#: writer far ahead of a reader blocks, and the nodes get the CPU too.
BURST = 20
#: The start-up of three node processes on a loaded 2-core machine (s).
STARTUP_TIMEOUT_S = 60.0
#: How much of each node's output a failure report shows (characters).
LOG_TAIL_CHARS = 4000
#: Sim time (s) the graph has run before the neighbour starts: beyond the simulator's
#: window for refusing to start (graph_watch.GRAPH_REFUSAL_WINDOW_S, counted from its
#: start, about a second before t = 0).
SETTLED_SIM_S = 5.0


@dataclass(frozen=True)
class Rates:
    """What the graph delivered over a window after the fuzz (Hz)."""

    states_hz: float
    answers_hz: float


class FuzzGraph:
    """The graph's three nodes as processes (realtime or lockstep, the fault-free paper
    scenario) and a neighbour node in this process that attacks them. Use as a context
    manager; rclpy must be initialised on `domain_id`."""

    def __init__(self, folder: Path, domain_id: int, mode: str, seed: int,
                 duration_s: float = 600.0) -> None:
        from .node_processes import spawn_nodes
        from .spec import load_spec

        self.folder = Path(folder)
        scenario = self.folder / "fuzz_scenario.yaml"
        scenario.write_text(_fault_free_scenario(duration_s))
        self.spec = load_spec(scenario)
        params = self.spec.node_parameters()
        params["simulator"].update(mode=mode, wait_for_scenario=mode == "lockstep",
                                   min_state_subscribers=1)
        params["controller"].update(publish_ros2_control=mode == "realtime",
                                    min_command_subscribers=1)
        self.rate_hz = self.spec.rate_hz
        self.procs = spawn_nodes(params, domain_id, log_dir=self.folder)
        joints = list(self.spec.model.joint_names)
        self.hostile = HostileNeighbour(seed, joints, list(self.spec.description.arm_names))
        self.node = Node("hostile_neighbour")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._joints = joints
        self._states: list[tuple[float, int]] = []
        self._answers: list[tuple[float, int]] = []
        self.node.create_subscription(JointState, topics.JOINT_STATES.name,
                                      lambda m: self._stamp(self._states, m),
                                      topics.JOINT_STATES.qos)
        self.node.create_subscription(JointState, topics.EFFORT_COMMANDS.name,
                                      lambda m: self._stamp(self._answers, m),
                                      topics.EFFORT_COMMANDS.qos)
        self.clients = {name: AsyncParameterClient(self.node, f"/{name}")
                        for name in FUZZED_NODES}
        self._originals: dict[str, list[Parameter]] = {}

    def __enter__(self) -> FuzzGraph:
        # A writer on the graph's topics in the simulator's first seconds makes it refuse
        # to start (another graph, graph_guard): the neighbour comes once that is past.
        settled_ns = int(SETTLED_SIM_S * 1e9)
        ready = spin_until(self.executor, lambda: bool(self._states)
                           and self._states[-1][1] >= settled_ns
                           and all(c.services_are_ready() for c in self.clients.values()),
                           STARTUP_TIMEOUT_S)
        if not ready:
            self.close()
            raise GraphError(f"the graph did not come up:\n{self.logs()}")
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        from .node_processes import stop_processes

        stop_processes(self.procs)
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown(2.0)

    @staticmethod
    def _stamp(log: list[tuple[float, int]], msg: JointState) -> None:
        log.append((time.monotonic(), stamp_ns(msg.header.stamp)))

    def dead(self) -> list[str]:
        """The node processes that exited (name and status)."""
        return [f"{name} exited with {proc.poll()}" for name, proc in self.procs
                if proc.poll() is not None]

    def logs(self, full: bool = False) -> str:
        """The node processes' output (the end of each, or all of it)."""
        return "\n".join(f"--- {p.name}\n"
                         + (text if full else text[-LOG_TAIL_CHARS:])
                         for p in sorted(self.folder.glob("*.log"))
                         for text in [p.read_text(errors="replace")])

    def subscribed_topics(self) -> dict[str, list[tuple[str, str]]]:
        """Per node, the (topic, type) it subscribes to, from the graph API."""
        out = {}
        for name in FUZZED_NODES:
            pairs = self.node.get_subscriber_names_and_types_by_node(name, "/")
            out[name] = [(topic, types[0]) for topic, types in pairs
                         if types and types[0] in self.hostile.builders]
        return out

    def fuzz_topics(self, found: dict[str, list[tuple[str, str]]],
                    per_topic: int) -> dict[str, int]:
        """Send `per_topic` random messages on every subscribed topic; counts by topic."""
        sent: dict[str, int] = {}
        pairs = sorted({pair for pairs in found.values() for pair in pairs})
        for topic, ros_type in pairs:
            publisher = self.node.create_publisher(topics.message_class(ros_type), topic,
                                                   _qos_of(topic))
            spin_until(self.executor, lambda p=publisher: p.get_subscription_count() > 0, 5.0)
            for k in range(per_topic):
                publisher.publish(self.hostile.message(ros_type))
                if k % BURST == BURST - 1:
                    self.executor.spin_once(timeout_sec=0.005)
            sent[topic] = per_topic
            self.node.destroy_publisher(publisher)
        return sent

    def fuzz_parameters(self, per_node: int) -> int:
        """Every numeric parameter of each node at the edges of its range (edge_values),
        one request each, then `per_node` random SetParameters requests to each node;
        returns the number of random requests answered."""
        answered = 0
        for name, client in self.clients.items():
            names = list(self._wait(client.list_parameters([], 0)).result.names)
            self._originals[name] = dict(zip(
                names, self._wait(client.get_parameters(names)).values, strict=True))
            descriptors = dict(zip(
                names, self._wait(client.describe_parameters(names)).descriptors, strict=True))
            for param, descriptor in descriptors.items():
                for value in edge_values(descriptor):
                    self._wait(client.set_parameters([Parameter(name=param, value=value)]))
            for _ in range(per_node):
                request = self.hostile.parameter_request(descriptors)
                future = (client.set_parameters_atomically(request) if self.hostile._chance(0.3)
                          else client.set_parameters(request))
                self._wait(future)
                answered += 1
        return answered

    def restore_parameters(self) -> None:
        """Put back every parameter the fuzz may have changed (one request per name)."""
        for name, client in self.clients.items():
            for param, value in self._originals[name].items():
                self._wait(client.set_parameters([Parameter(name=param, value=value)]))

    def rates(self, window_s: float) -> Rates:
        """States published and answered over `window_s` of wall time from now."""
        start = time.monotonic()
        spin_until(self.executor, lambda: False, window_s)
        states = {s for wall, s in self._states if wall >= start}
        answered = {s for wall, s in self._answers if wall >= start} & states
        return Rates(len(states) / window_s, len(answered) / window_s)

    def parameters_answer(self, name: str) -> bool:
        """The node answers a parameter request."""
        return bool(self._wait(self.clients[name].list_parameters([], 1)).result.names)

    def _wait(self, future):
        if not spin_until(self.executor, future.done, REQUEST_TIMEOUT_S):
            raise GraphError(f"no answer within {REQUEST_TIMEOUT_S:g} s:\n{self.logs()}")
        return future.result()


def _qos_of(topic: str):
    """The graph's QoS for its topics (topics.py), reliable for any other."""
    for spec in topics.GRAPH_TOPICS:
        if spec.name == topic:
            return spec.qos
    return topics.QOS_ROS2_CONTROL if topic.endswith("_effort_controller/commands") else (
        topics.QOS_STREAM)


def _fault_free_scenario(duration_s: float) -> str:
    """The shipped paper study (its reference, friction and plant errors) without its
    fault phases, `duration_s` long, as a scenario file's text."""
    tree = scenario_tree(resolve_path(DEFAULT_SCENARIO_FILE))
    tree = {key: value for key, value in tree.items() if key != "phases"}
    tree["duration_s"] = float(duration_s)
    return parameter_file_text({WILDCARD_NODE: {SCENARIO_TREE: tree}})
