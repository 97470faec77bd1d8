"""A stalled or restarted controller over the real graph, each node in its own process
(#22 items 3 and 10).

- Realtime, fault-free paper scenario: the controller is stopped by SIGSTOP for 3 s,
  then continued. Goal: no direction switch, no joint limit hit, and the error back
  under 1 deg within 1 s of SIGCONT. Before the fix it worked through its backlog as if
  its commands had acted; arm1_joint1's estimate went to -0.97 and the arms to their
  stops.
- Then it is killed (SIGKILL) and started again: the simulator takes the new one's
  commands within 2 s. Before the fix the dead controller's endpoints lingered for
  Fast DDS's 20 s lease and the simulator held the arms, reporting another graph.
- The same restart in lockstep.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import joint_state_to_arrays
from dualarm_msgs_util.node_main import spin_until, supervised_env
from dualarm_msgs_util.stamps import NS_PER_S, stamp_ns
from dualarm_study.node_processes import spawn_nodes, stop_processes
from dualarm_study.spec import load_spec

from .scenarios import paper_first_phase

PAUSE_AT_S = 2.0
PAUSE_WALL_S = 3.0
GOAL_ERROR_DEG = 1.0
GOAL_WITHIN_S = 1.0
RESTART_GOAL_S = 2.0
#: Start-up of the node processes (imports, discovery) on a loaded 2-core machine (s).
STARTUP_TIMEOUT_S = 60.0


class GraphWatch(Node):
    """Reads the true state and the direction gains the controller applies, the
    commands it sends, the effort the drives report and the graph's events."""

    def __init__(self, joints: list[str]) -> None:
        super().__init__("stall_watch")
        self.joints = joints
        self.truth: dict[int, np.ndarray] = {}
        self.gains: dict[int, np.ndarray] = {}
        self.commands: dict[int, tuple[np.ndarray, float]] = {}
        self.efforts: dict[int, np.ndarray] = {}
        self.events: list[str] = []
        self.create_subscription(JointState, topics.GROUND_TRUTH.name, self._on_truth,
                                 topics.GROUND_TRUTH.qos)
        self.create_subscription(JointState, topics.CONTROLLER_INTERNALS.name,
                                 self._on_internals, topics.CONTROLLER_INTERNALS.qos)
        self.create_subscription(JointState, topics.EFFORT_COMMANDS.name, self._on_command,
                                 topics.EFFORT_COMMANDS.qos)
        self.create_subscription(JointState, topics.JOINT_STATES.name, self._on_state,
                                 topics.JOINT_STATES.qos)
        self.create_subscription(String, topics.STUDY_EVENTS.name,
                                 lambda m: self.events.append(m.data), topics.STUDY_EVENTS.qos)

    def _on_truth(self, msg: JointState) -> None:
        signals = topics.unpack_signals(msg.name, msg.position, self.joints)
        self.truth[stamp_ns(msg.header.stamp)] = signals["q"]

    def _on_internals(self, msg: JointState) -> None:
        signals = topics.unpack_signals(msg.name, msg.position, self.joints)
        self.gains[stamp_ns(msg.header.stamp)] = signals["nussbaum_gain"]

    def _on_command(self, msg: JointState) -> None:
        _, _, effort, stamp = joint_state_to_arrays(msg, self.joints, require=("effort",))
        self.commands.setdefault(stamp, (effort, time.monotonic()))

    def _on_state(self, msg: JointState) -> None:
        _, _, effort, stamp = joint_state_to_arrays(msg, self.joints, require=("effort",))
        self.efforts[stamp] = effort

    @property
    def sim_time_s(self) -> float:
        return max(self.truth, default=0) / NS_PER_S

    def taken_since(self, wall_s: float, period_ns: int) -> float | None:
        """Wall time of the first command sent after `wall_s` that the drives applied (the
        next state's reported effort is that command), or None."""
        for stamp, (torque, sent_wall) in sorted(self.commands.items()):
            applied = self.efforts.get(stamp + period_ns)
            if sent_wall >= wall_s and applied is not None and np.array_equal(applied, torque):
                return sent_wall
        return None


def _graph(tmp_path: Path, domain_id: int, mode: str):
    spec = load_spec(paper_first_phase(tmp_path, duration_s=40.0))
    params = spec.node_parameters()
    params["simulator"].update(mode=mode, wait_for_scenario=mode == "lockstep",
                               min_state_subscribers=1)
    params["controller"].update(publish_ros2_control=mode == "realtime",
                                min_command_subscribers=1)
    procs = spawn_nodes(params, domain_id, log_dir=tmp_path)
    return spec, dict(procs), procs


def _restart_controller(procs: dict[str, subprocess.Popen],
                        listed: list[tuple[str, subprocess.Popen]], tmp_path: Path,
                        domain_id: int) -> subprocess.Popen:
    """SIGKILL the controller and start it again as spawn_nodes did (supervised by this
    process, and in `listed` so that the test's end stops it)."""
    old = procs["controller"]
    old.kill()
    old.wait()
    env = supervised_env({**os.environ, "ROS_DOMAIN_ID": str(domain_id)})
    with (tmp_path / "controller-restarted.log").open("w") as log:
        new = subprocess.Popen(old.args, env=env, stdout=log, stderr=subprocess.STDOUT)
    procs["controller"] = new
    listed.append(("controller", new))
    return new


def _logs(tmp_path: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in tmp_path.glob("*.log"))


def test_realtime_controller_survives_a_3_s_stop_and_a_kill(tmp_path, ros_domain) -> None:
    spec, procs, listed = _graph(tmp_path, ros_domain, "realtime")
    watch = GraphWatch(list(spec.model.joint_names))
    executor = SingleThreadedExecutor()
    executor.add_node(watch)
    try:
        assert spin_until(executor, lambda: watch.sim_time_s >= PAUSE_AT_S and watch.gains,
                          STARTUP_TIMEOUT_S), _logs(tmp_path)
        controller = procs["controller"]
        controller.send_signal(signal.SIGSTOP)
        spin_until(executor, lambda: False, PAUSE_WALL_S)
        controller.send_signal(signal.SIGCONT)
        resumed_s = watch.sim_time_s
        assert spin_until(executor, lambda: watch.sim_time_s >= resumed_s + 2.0, 30.0)

        stamps = np.array(sorted(watch.truth))
        t = stamps / NS_PER_S
        q = np.array([watch.truth[s] for s in stamps])
        q_d = np.array([spec.timeline.reference.evaluate(x)[0] for x in t])
        error_deg = np.rad2deg(np.max(np.abs(q - q_d), axis=1))
        late = t >= resumed_s + GOAL_WITHIN_S
        assert late.any() and np.max(error_deg[late]) < GOAL_ERROR_DEG, (
            f"error {np.max(error_deg[late]):.2f} deg more than {GOAL_WITHIN_S} s after "
            f"SIGCONT\n{_logs(tmp_path)}")
        gains = np.array([watch.gains[s] for s in sorted(watch.gains)])
        assert np.all(gains > 0.0), "a direction estimate changed sign"
        assert not [e for e in watch.events if '"joint_limit"' in e], watch.events

        killed_wall = time.monotonic()
        _restart_controller(procs, listed, tmp_path, ros_domain)
        assert spin_until(executor, lambda: watch.taken_since(killed_wall, spec_period(spec))
                          is not None, 30.0), _logs(tmp_path)
        first = min(wall for _, wall in watch.commands.values() if wall >= killed_wall)
        taken = watch.taken_since(killed_wall, spec_period(spec))
        assert taken - first <= RESTART_GOAL_S, (
            f"the restarted controller's commands were taken {taken - first:.2f} s after its "
            f"first\n{_logs(tmp_path)}")
    finally:
        executor.remove_node(watch)
        watch.destroy_node()
        stop_processes(listed)


def spec_period(spec) -> int:
    return int(round(NS_PER_S / spec.rate_hz))


@pytest.mark.parametrize("mode", ["lockstep"])
def test_a_controller_restarted_after_kill_is_taken_within_2_s(tmp_path, ros_domain,
                                                               mode) -> None:
    spec, procs, listed = _graph(tmp_path, ros_domain, mode)
    watch = GraphWatch(list(spec.model.joint_names))
    executor = SingleThreadedExecutor()
    executor.add_node(watch)
    try:
        assert spin_until(executor, lambda: watch.sim_time_s >= 1.0, STARTUP_TIMEOUT_S), (
            _logs(tmp_path))
        killed_wall = time.monotonic()
        _restart_controller(procs, listed, tmp_path, ros_domain)
        stopped_at = watch.sim_time_s
        assert spin_until(executor, lambda: watch.taken_since(killed_wall, spec_period(spec))
                          is not None and watch.sim_time_s > stopped_at + 0.5, 30.0), (
            _logs(tmp_path))
        first = min(wall for _, wall in watch.commands.values() if wall >= killed_wall)
        taken = watch.taken_since(killed_wall, spec_period(spec))
        assert taken - first <= RESTART_GOAL_S, _logs(tmp_path)
    finally:
        executor.remove_node(watch)
        watch.destroy_node()
        stop_processes(listed)
