"""`dualarm` on bad input: status 2, one line naming the culprit, no traceback; and
`dualarm fault` setting the running scenario node's fault parameters over DDS."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from dualarm_msgs_util import topics
from dualarm_msgs_util.stamps import NS_PER_S
from dualarm_sim.faults import decode
from dualarm_sim.scenario_node import ScenarioNode
from dualarm_study.node_processes import overrides, params_file_args

from ..conftest import CONFIG, REPO, assert_one_line_error, dualarm, dualarm_in_process


def test_unknown_controller(tmp_path):
    assert_one_line_error(dualarm("study", "--headless", "--controllers", "pid", "--out",
                             str(tmp_path)), "pid", "proposed")


def test_unknown_option():
    assert_one_line_error(dualarm("study", "--headless", "--speed", "fast"), "--speed")


def test_missing_scenario_file(tmp_path):
    missing = tmp_path / "missing.yaml"
    assert_one_line_error(dualarm("study", "--headless", "--scenario", str(missing)), str(missing))


def test_malformed_scenario_names_file_and_field(tmp_path):
    text = (CONFIG / "study_paper.yaml").read_text().replace("arm2_joint1: -1.0",
                                                             "arm2_joint9: -1.0")
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert_one_line_error(dualarm("study", "--headless", "--scenario", str(path)),
                    str(path), "phases.p4_arm2_joint1_reversed.direction.arm2_joint9")


def test_malformed_urdf_is_one_line(tmp_path):
    (tmp_path / "urdf").mkdir()
    (tmp_path / "urdf" / "arm.urdf").write_text("<robot name='x'><link name='a'>")
    text = (CONFIG / "dualarm.yaml").read_text().replace("urdf/rrr_arm.urdf",
                                                         str(tmp_path / "urdf" / "arm.urdf"))
    desc = tmp_path / "dualarm.yaml"
    desc.write_text(text)
    result = dualarm("study", "--headless", "--description", str(desc))
    assert_one_line_error(result, "arm.urdf", "malformed URDF")
    assert "urdfdom" not in result.stderr


@pytest.mark.parametrize("verb", [[], ["frobnicate"]])
def test_bad_verb(verb):
    assert_one_line_error(dualarm(*verb))


def test_short_study_writes_metrics_and_report(tmp_path):
    text = (CONFIG / "study_paper.yaml").read_text()
    text = text[: text.index("      p3_arm1_joint1_reversed:")].replace("duration_s: 40.0",
                                                                        "duration_s: 12.0")
    scenario = tmp_path / "short.yaml"
    scenario.write_text(text)
    out = tmp_path / "out"
    result = dualarm("study", "--headless", "--controllers", "proposed,ctc", "--scenario",
                      str(scenario), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"proposed", "ctc", "meta"}
    phases = metrics["proposed"]["phases"]
    assert [p["name"] for p in phases][:2] == ["p1_nominal", "p2_external_force"]
    assert (out / "report.md").read_text().count("| proposed |") == len(phases)
    assert str(out / "report.md") in result.stdout


def test_an_unwritable_out_fails_before_the_run(tmp_path):
    """It used to fail only after the whole study had run."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    result = dualarm("study", "--headless", "--controllers", "proposed",
                      "--out", str(blocker / "out"))
    assert_one_line_error(result, str(blocker / "out"), "cannot write")
    assert "proposed: " not in result.stderr, "the study ran before the check"


@pytest.mark.parametrize("args, needle", [
    (["--direction", "arm1_joint1"], "--direction 'arm1_joint1'"),
    (["--wrench", "arm2=0,0"], "--wrench arm2"),
    (["--mass-scale", "arm2=big"], "values must be numbers"),
    ([], "give at least one of"),
])
def test_fault_arguments_are_checked_before_any_traffic(args, needle):
    assert_one_line_error(dualarm("fault", *args), needle)


class FaultGraph:
    """The scenario node on the test's domain, and a probe that reads /scenario/faults and
    can drive /clock; `dualarm fault` runs as its own process against them."""

    def __init__(self, executor, domain_id: int) -> None:
        self.executor, self.domain_id = executor, domain_id
        self.scenario = ScenarioNode(
            cli_args=params_file_args(CONFIG / "dualarm.yaml", CONFIG / "study_paper.yaml"),
            parameter_overrides=overrides({"use_sim_time": True}))
        self.probe = Node("fault_probe")
        self.messages: list[ParameterEvent] = []
        self.probe.create_subscription(ParameterEvent, topics.FAULTS.name, self.messages.append,
                                       topics.FAULTS.qos)
        self.pub_clock = self.probe.create_publisher(Clock, topics.CLOCK.name, topics.CLOCK.qos)
        for node in (self.scenario, self.probe):
            executor.add_node(node)
        assert self._spin_until(lambda: len(self.messages) == len(self.scenario.messages))

    def _spin_until(self, predicate, timeout_s: float = 10.0,
                    clock_ns: Callable[[], int] | None = None) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            if clock_ns is not None:
                self.pub_clock.publish(Clock(clock=_time_msg(clock_ns())))
            self.executor.spin_once(0.01)
        return predicate()

    def fault(self, *args: str,
              clock_ns: Callable[[], int] | None = None) -> subprocess.CompletedProcess:
        """`dualarm fault ARGS` on this domain, spinning the graph until it exits
        (publishing /clock = ``clock_ns()`` meanwhile, if given)."""
        cmd = [sys.executable, "-m", "dualarm_study.cli", "fault", "--domain-id",
               str(self.domain_id), *args]
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            self._spin_until(lambda: proc.poll() is not None, 120.0, clock_ns)
        finally:
            if proc.poll() is None:
                proc.kill()
        out, err = proc.communicate()
        if proc.returncode == 0:  # the scenario node forwards what it took
            self._spin_until(lambda: self.manual(), 10.0)
        self._spin_until(lambda: False, 0.2)  # ... and nothing more
        return subprocess.CompletedProcess(cmd, proc.returncode, out, err)

    def fault_values(self) -> dict:
        """The scenario node's fault parameters now (arrays as lists: rclpy keeps a value
        set over the parameter service as array('d'))."""
        values = {n: self.scenario.get_parameter(n).value for n in self.scenario._fault_values}
        return {n: list(v) if not isinstance(v, float) else v for n, v in values.items()}

    def manual(self) -> list[ParameterEvent]:
        """The fault messages the scenario node forwarded after a parameter was set: partial
        ones (changed_parameters), where the schedule's are complete (new_parameters)."""
        return [m for m in self.messages if len(m.changed_parameters)]

    def close(self) -> None:
        for node in (self.scenario, self.probe):
            self.executor.remove_node(node)
            node.destroy_node()


def _time_msg(t_ns: int) -> Time:
    sec, nanosec = divmod(t_ns, NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


@pytest.fixture()
def fault_graph(executor, ros_domain) -> Iterator[FaultGraph]:
    graph = FaultGraph(executor, ros_domain)
    yield graph
    graph.close()


def test_fault_sets_the_scenario_parameters_and_the_simulator_gets_one_message(fault_graph):
    before = fault_graph.fault_values()
    result = fault_graph.fault("--direction", "arm1_joint1=-1", "--wrench", "arm2=0,0,10",
                               "--friction", "default=0.5,0.2", "--mass-scale", "arm2=1.5")
    assert result.returncode == 0, result.stderr
    assert "fault set at t = " in result.stdout and "direction.arm1_joint1 = -1.0" in result.stdout
    values = fault_graph.fault_values()
    assert values["direction.arm1_joint1"] == -1.0
    assert values["wrench.arm2.force_n"] == [0.0, 0.0, 10.0]
    assert values["wrench.arm2.torque_nm"] == [0.0, 0.0, 0.0]
    assert values["mass_scale.arm2"] == 1.5
    joints = fault_graph.scenario.joints
    for joint in joints:
        assert values[f"friction.{joint}.viscous_nm_s_rad"] == 0.5
        assert values[f"friction.{joint}.coulomb_nm"] == 0.2
        eps = f"friction.{joint}.epsilon_rad_s"
        assert values[eps] == before[eps]  # not given: kept
    changed = {n for n in values if values[n] != before[n]}
    assert changed <= {"direction.arm1_joint1", "wrench.arm2.force_n", "mass_scale.arm2"} | {
        f"friction.{j}.{k}" for j in joints for k in ("viscous_nm_s_rad", "coulomb_nm")}
    # All of it in one message, which the simulator's decoder accepts as it stands.
    (msg,) = fault_graph.manual()
    scenario = fault_graph.scenario
    assert msg.node == "/scenario" and not msg.new_parameters
    fault = decode(msg, scenario.events[0][2], joints, scenario.arms)
    assert fault.onset_s == 0.0  # no /clock yet: sim time 0
    assert fault.state.direction_gain[joints.index("arm1_joint1")] == -1.0
    assert list(fault.state.wrench_world[scenario.arms.index("arm2"), :3]) == [0.0, 0.0, 10.0]
    assert fault.state.mass_scale[scenario.arms.index("arm2")] == 1.5
    assert list(fault.state.viscous_nm_s_rad) == [0.5] * len(joints)


@pytest.mark.parametrize("args, needles", [
    (["--direction", "arm1_joint2=0"], ["direction.arm1_joint2", "uncontrollable"]),
    (["--mass-scale", "arm2=-1"], ["mass_scale.arm2", "out of range", "value: -1.0"]),
    # One bad value refuses the whole fault: the good direction gain is not set either.
    (["--direction", "arm2_joint2=-0.5", "--wrench", "arm2=0,0,2000"],
     ["wrench.arm2.force_n", "beyond 1000 N"]),
    (["--direction", "arm3_joint1=-1"], ["direction.arm3_joint1", "no such fault parameter",
                                         "arm1_joint1"]),
])
def test_a_refused_fault_exits_2_with_the_reason_and_changes_nothing(fault_graph, args,
                                                                     needles):
    before = fault_graph.fault_values()
    result = fault_graph.fault(*args)
    assert_one_line_error(result, "/scenario", *needles)
    assert fault_graph.fault_values() == before
    assert fault_graph.manual() == []


def test_fault_at_waits_for_sim_time(fault_graph):
    """/clock stays at 0 until `dualarm fault` listens to it, then runs at 0.1x real time
    (capped before the schedule's next phase at 10 s): set without waiting, the gain
    would arrive well before 0.3 s of sim time."""
    started: list[float] = []  # wall time at which the tool subscribed to /clock

    def clock_ns() -> int:
        if not started:
            if fault_graph.pub_clock.get_subscription_count() < 2:  # scenario + the tool
                return 0
            started.append(time.monotonic())
        return min(int(0.1 * (time.monotonic() - started[0]) * 1e9), 5_000_000_000)

    result = fault_graph.fault("--direction", "arm2_joint1=-0.3", "--at", "0.3",
                               clock_ns=clock_ns)
    assert result.returncode == 0, result.stderr
    assert "waiting for sim time 0.3 s" in result.stderr
    scenario = fault_graph.scenario
    (msg,) = fault_graph.manual()
    fault = decode(msg, scenario.events[0][2], scenario.joints, scenario.arms)
    assert 0.3 <= fault.onset_s < 5.0
    assert fault.state.direction_gain[scenario.joints.index("arm2_joint1")] == -0.3
    assert scenario.get_parameter("direction.arm2_joint1").value == -0.3


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_up_ends_at_duration_with_status_0(tmp_path, domain_id, mode) -> None:
    """`dualarm up --duration` stops every node and exits 0; in lockstep the controller
    alone is enough for the graph to advance."""
    console_script = Path(sys.executable).with_name("dualarm")
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path)}
    done = subprocess.run([str(console_script), "up", "--mode", mode, "--duration", "1.5",
                           "--domain-id", str(domain_id)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "reached --duration 1.5 s" in done.stderr


def test_up_stopped_by_sigterm_exits_143_with_its_nodes_stopped(tmp_path, domain_id) -> None:
    """It exited 0 after a signal, so a script could not tell a stop from a clean end."""
    console_script = Path(sys.executable).with_name("dualarm")
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path)}
    proc = subprocess.Popen([str(console_script), "up", "--mode", "realtime", "--domain-id",
                             str(domain_id)], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert "Ctrl-C stops them" in proc.stderr.readline()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 128 + signal.SIGTERM
        assert "stopped by SIGTERM" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("value", ["-5", "nan", "inf", "soon"])
def test_up_refuses_a_bad_duration(value) -> None:
    console_script = Path(sys.executable).with_name("dualarm")
    done = subprocess.run([str(console_script), "up", "--duration", value], cwd=REPO,
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert "--duration" in done.stderr and value in done.stderr


#: Verbs that take a domain id, each with what else it needs to get that far.
DOMAIN_VERBS = {
    "study": ["study", "--controllers", "proposed"],
    "study --headless": ["study", "--headless", "--controllers", "proposed"],
    "up": ["up"],
    "fault": ["fault", "--direction", "arm1_joint1=-1"],
    "record": ["record", "--duration", "1"],
    "replay": ["replay", "no_such_bag"],
}


@pytest.mark.parametrize("value", ["300", "233", "-1"])
@pytest.mark.parametrize("verb", list(DOMAIN_VERBS))
def test_a_domain_id_fast_dds_cannot_map_is_refused(capsys, tmp_path, verb, value):
    """Fast DDS maps domain D to UDP ports 7400 + 250 D + up to 11: over 232 it exited 1
    with "Calculated port number is too high" (and the headless study took it)."""
    args = [*DOMAIN_VERBS[verb], "--domain-id", value]
    if verb.startswith("study") or verb == "record":
        args += ["--out", str(tmp_path / "out")]
    result = dualarm_in_process(capsys, *args)
    assert_one_line_error(result, "--domain-id", value, "0..232")
    assert not (tmp_path / "out").exists()


def test_the_largest_domain_id_fast_dds_maps_is_taken():
    from dualarm_study.cli import build_parser

    assert build_parser().parse_args(["study", "--domain-id", "232"]).domain_id == 232


@pytest.mark.parametrize("verb", ["study", "up", "fault", "record"])
def test_a_bad_ros_domain_id_is_refused(capsys, monkeypatch, tmp_path, verb):
    """ROS_DOMAIN_ID is read when no --domain-id is given: checked the same way."""
    monkeypatch.setenv("ROS_DOMAIN_ID", "300")
    args = [*DOMAIN_VERBS[verb]] + (["--out", str(tmp_path / "out")]
                                    if verb in ("study", "record") else [])
    assert_one_line_error(dualarm_in_process(capsys, *args), "ROS_DOMAIN_ID", "300", "0..232")


@pytest.mark.parametrize("value", ["nan", "inf", "1e300", "-1", "2147483648", "soon"])
def test_fault_at_must_be_a_ros_time(capsys, domain_id, value):
    """`--at nan` or `--at 1e300` waited for ever: a ROS time holds 0..2^31-1 s."""
    result = dualarm_in_process(capsys, "fault", "--direction", "arm1_joint1=-1", "--at",
                                value, "--domain-id", str(domain_id))
    assert_one_line_error(result, "--at", value)


@pytest.mark.parametrize("args, needles", [
    (["--direction", "arm1_joint1=-1", "--direction", "arm1_joint1=1"],
     ["--direction", "arm1_joint1", "more than once"]),
    (["--wrench", "arm2=0,0,10", "--wrench", "arm2=0,0,5"], ["--wrench", "arm2"]),
    (["--friction", "arm1_joint2=0.1,0.2", "--friction", "arm1_joint2=0.3,0.2"],
     ["--friction", "arm1_joint2"]),
    (["--mass-scale", "arm2=1.5", "--direction", "arm1_joint1=-1", "--mass-scale", "arm2=2"],
     ["--mass-scale", "arm2"]),
])
def test_a_fault_given_twice_for_one_joint_or_arm_is_refused(capsys, domain_id, args, needles):
    """The last value silently won; refused before any traffic."""
    result = dualarm_in_process(capsys, "fault", *args, "--domain-id", str(domain_id))
    assert_one_line_error(result, *needles)


def _read_until(proc: subprocess.Popen, needle: str, timeout_s: float,
                spin: Callable[[], None] = lambda: None) -> str:
    """The process's stderr up to a line holding ``needle`` (``spin`` between reads)."""
    seen = ""
    deadline = time.monotonic() + timeout_s
    while needle not in seen:
        assert time.monotonic() < deadline and proc.poll() is None, f"no {needle!r} in {seen}"
        spin()
        if select.select([proc.stderr], [], [], 0.01)[0]:
            seen += os.read(proc.stderr.fileno(), 65536).decode(errors="replace")
    return seen


def test_fault_stopped_while_waiting_says_nothing_was_set(fault_graph):
    """Its SIGTERM line said "node processes stopped, bags closed", neither of which it has."""
    before = fault_graph.fault_values()
    proc = subprocess.Popen(
        [sys.executable, "-m", "dualarm_study.cli", "fault", "--domain-id",
         str(fault_graph.domain_id), "--direction", "arm1_joint1=-1", "--at", "5"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _read_until(proc, "waiting for sim time 5 s", 60.0,
                    lambda: fault_graph.executor.spin_once(0.01))
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 128 + signal.SIGTERM
    finally:
        if proc.poll() is None:
            proc.kill()
    last = proc.stderr.read().decode(errors="replace").strip().splitlines()[-1]
    assert last == "dualarm: terminated (SIGTERM); no fault was set", last
    assert fault_graph.fault_values() == before


def test_a_headless_study_stopped_claims_no_nodes_or_bags(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "dualarm_study.cli", "study", "--headless", "--controllers",
         "proposed", "--out", str(tmp_path / "out")],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _read_until(proc, "proposed: ", 60.0)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 128 + signal.SIGINT
    finally:
        if proc.poll() is None:
            proc.kill()
    last = proc.stderr.read().decode(errors="replace").strip().splitlines()[-1]
    assert last == "dualarm: interrupted", last


@pytest.mark.parametrize("order", ["default first", "joint first"])
def test_friction_of_a_joint_outranks_the_default_in_either_order(order):
    from dualarm_study.graph_cli import fault_parameters_from_fields

    entries = [("default", {"viscous_nm_s_rad": 0.5}), ("arm1_joint2", {"viscous_nm_s_rad": 2.0})]
    if order == "joint first":
        entries.reverse()
    joints = ["arm1_joint1", "arm1_joint2"]
    params = fault_parameters_from_fields({"friction": dict(entries)}, joints)
    assert sorted(params) == [("friction.arm1_joint1.viscous_nm_s_rad", 0.5),
                              ("friction.arm1_joint2.viscous_nm_s_rad", 2.0)]
