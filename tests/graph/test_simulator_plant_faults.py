"""The simulator with a hostile plant: stiff friction it must survive, joint limits it must
report, and a broken plant it must report as a plant fault while it serves on (issue 11,
items 1 and 6). SimulatorCore without middleware, then the node on real DDS."""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import arrays_to_joint_state, joint_state_to_arrays
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim.fault_messages import encode
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.simulator import SimulatorCore
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import overrides, params_file_args

from ..conftest import STUDY_FILES

JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
#: The RRR URDF's limits (urdf/rrr_arm.urdf).
URDF_Q_LIMIT_RAD = 6.2832
URDF_DQ_LIMIT_RAD_S = 10.0
VISCOUS, COULOMB = "friction.default.viscous_nm_s_rad", "friction.default.coulomb_nm"
HOSTILE_FRICTION = [
    {VISCOUS: 1000.0, COULOMB: 0.0},   # dualarm fault default=1000,0
    {VISCOUS: 1e9, COULOMB: 0.0},
    {VISCOUS: 0.0, COULOMB: 1e6, "friction.default.epsilon_rad_s": 1e-12},
]


def _nan_gravity() -> pin.Motion:
    return pin.Motion(np.array([0.0, 0.0, np.nan]), np.zeros(3))


@pytest.fixture()
def core(plant_arms) -> SimulatorCore:
    q0 = np.deg2rad([90.0, 10.0, -20.0, 90.0, 10.0, -20.0])
    return SimulatorCore(MultiArmPlant(plant_arms), 10_000_000, 5.0, q0)


def test_the_core_reports_each_joint_reaching_its_limits(core):
    """1e12 N*m commands (saturated to 100 N*m) used to reach 540 rad/s and |q| 3,900 rad."""
    core.offer_command(JOINTS, np.full(6, 1e12), None)
    reported: list[tuple[str, str]] = []
    for _ in range(300):
        result = core.step()
        reported += result.limit_hits
        assert np.max(np.abs(core.plant.q_rad)) <= URDF_Q_LIMIT_RAD + 1e-12
        assert np.max(np.abs(core.plant.dq_rad_s)) <= URDF_DQ_LIMIT_RAD_S * (1 + 1e-9)
    assert {(j, "velocity") for j in JOINTS} <= set(reported)
    assert {(j, "position") for j in JOINTS} <= set(reported)
    counts = core.plant.limit_hit_counts()
    assert sum(counts["position"].values()) == sum(k == "position" for _, k in reported)


def test_a_broken_plant_is_a_plant_fault_of_the_core_not_a_crash(core):
    core.offer_command(JOINTS, np.zeros(6), None)
    core.step()
    q = core.plant.q_rad.copy()
    core.plant.model.gravity = _nan_gravity()
    results = [core.step() for _ in range(3)]
    assert all(r.plant_fault and "non-finite" in r.plant_fault for r in results)
    assert core.plant_faults == 3 and core.t_ns == 40_000_000
    np.testing.assert_array_equal(core.plant.q_rad, q)


class Probe(Node):
    """Answers every state with a fixed command, records states and /study/events."""

    def __init__(self, command_nm: np.ndarray) -> None:
        super().__init__("plant_probe")
        self.command_nm = command_nm
        self.states: list[tuple[int, np.ndarray, np.ndarray]] = []
        self.events: list[dict] = []
        self.pub_cmd = self.create_publisher(JointState, topics.EFFORT_COMMANDS.name,
                                             topics.EFFORT_COMMANDS.qos)
        self.pub_fault = self.create_publisher(ParameterEvent, topics.FAULTS.name,
                                               topics.FAULTS.qos)
        self.create_subscription(JointState, topics.JOINT_STATES.name, self._on_state,
                                 topics.JOINT_STATES.qos)
        self.create_subscription(String, topics.STUDY_EVENTS.name,
                                 lambda m: self.events.append(json.loads(m.data)),
                                 topics.STUDY_EVENTS.qos)

    def _on_state(self, msg: JointState) -> None:
        q, dq, _, stamp = joint_state_to_arrays(msg, JOINTS)
        self.states.append((stamp, q, dq))
        self.pub_cmd.publish(arrays_to_joint_state(JointState, JOINTS, None, None,
                                                   self.command_nm, stamp))

    def events_named(self, name: str) -> list[dict]:
        return [e for e in self.events if e.get("event") == name]


@pytest.fixture()
def lockstep(spin_nodes) -> Callable[[np.ndarray], tuple[SimulatorNode, Probe]]:
    """Start a lockstep simulator and a probe answering each state with ``command_nm``."""

    def start(command_nm: np.ndarray) -> tuple[SimulatorNode, Probe]:
        sim = SimulatorNode(cli_args=params_file_args(*STUDY_FILES),
                            parameter_overrides=overrides({"mode": "lockstep"}))
        probe = Probe(command_nm)
        spin_nodes(sim, probe)
        return sim, probe

    return start


def test_the_node_survives_hostile_friction_and_keeps_publishing_finite_states(executor,
                                                                              lockstep):
    """`dualarm fault --friction default=1000,0` crashed the simulator (JointNameError:
    q has non-finite values) and the whole graph with it."""
    sim, probe = lockstep(np.array([0.0, 30.0, 10.0, 0.0, 30.0, 10.0]))
    assert spin_until(executor, lambda: len(probe.states) >= 2, 20.0)
    for k, friction in enumerate(HOSTILE_FRICTION):
        onset = sim.core.t_s
        probe.pub_fault.publish(encode(onset, friction, complete=False, source="/probe"))
        assert spin_until(executor, lambda t=onset: sim.core.t_s >= t + 0.3, 20.0), k
        assert sim.core.faults.viscous_nm_s_rad[0] == friction[VISCOUS]
    assert all(np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) for _, q, dq in probe.states)
    assert sim.core.plant_faults == 0 and not probe.events_named("plant_fault")


def test_the_node_reports_limit_hits_and_a_plant_fault_on_study_events(executor, lockstep):
    sim, probe = lockstep(np.full(6, 1e12))
    assert spin_until(executor, lambda: len(probe.events_named("joint_limit")) >= 12, 30.0), \
        probe.events
    events = probe.events_named("joint_limit")
    assert {(e["joint"], e["kind"]) for e in events} == {
        (j, k) for j in JOINTS for k in ("position", "velocity")}
    firsts = {}
    for e in events:
        firsts.setdefault((e["joint"], e["kind"]), e)
    assert all(e["count"] == 1 for e in firsts.values())  # each joint's first hit at once
    counts = sim.core.plant.limit_hit_counts()
    assert all(e["count"] <= counts[e["kind"]][e["joint"]] for e in events)
    sim.core.plant.model.gravity = _nan_gravity()  # a plant broken from outside
    t_fault = sim.core.t_s
    assert spin_until(executor, lambda: probe.events_named("plant_fault"), 20.0), probe.events
    (event,) = probe.events_named("plant_fault")
    assert event["t_s"] >= t_fault and "last finite state is kept" in event["reason"]
    served = len(probe.states)
    assert spin_until(executor, lambda: len(probe.states) >= served + 20, 20.0)
    assert all(np.all(np.isfinite(q)) for _, q, _ in probe.states)
    assert len(probe.events_named("plant_fault")) == 1  # one event while the fault lasts
