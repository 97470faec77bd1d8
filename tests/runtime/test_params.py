"""Parameters from --ros-args exactly like ROS 2: -p, --params-file, /**, precedence, errors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util.runtime import params as P

PARAMS = """\
/**:
  ros__parameters:
    use_sim_time: true
    rate_hz: 100
controller:
  ros__parameters:
    law: proposed
    rate_hz: 50
    gains:
      lambda: 2.5
      k: [1.0, 2.0, 3.0]
    joints: [arm1_j1, arm1_j2]
    quoted: "42"
    enabled: yes
/arm2:
  simulator:
    ros__parameters:
      dt: 1.0e-3
"""


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    path = tmp_path / "dualarm.yaml"
    path.write_text(PARAMS)
    return path


def _node(args: list[str], name: str, namespace: str = "", domain: int = 0) -> object:
    rt.init(args=args, domain_id=domain)
    return rt.create_node(name, namespace=namespace)


def test_params_file_and_override(params_file: Path, domain_id: int) -> None:
    """-p overrides the file; like rclpy, a plain -p (a /** entry) only beats /** entries
    of the file, a node-specific file entry needs a node-prefixed -p (node:name:=value)."""
    argv = ["ctrl_exe", "--ros-args", "--params-file", str(params_file),
            "-p", "controller:gains.lambda:=4.0", "-p", "law:=ssmc", "-p", "rate_hz:=200",
            "--", "user_arg"]
    try:
        node = _node(argv, "controller", domain=domain_id)
        get = lambda n: node.get_parameter(n).value  # noqa: E731
        assert node.declare_parameter("law", "none").value == "proposed"  # rclpy precedence
        node.declare_parameters("gains", [("lambda", 1.0), ("k", [0.0])])
        assert get("gains.lambda") == 4.0
        assert get("gains.k") == [1.0, 2.0, 3.0]
        assert node.declare_parameter("joints", rt.ParameterType.STRING_ARRAY).value == [
            "arm1_j1", "arm1_j2"]
        assert node.declare_parameter("quoted", "").value == "42"
        assert node.declare_parameter("enabled", False).value is True
        assert node.declare_parameter("rate_hz", 1).value == 50  # node entry beats /**
        assert get("use_sim_time") is True  # from /**
        assert node.declare_parameter("missing", 7).value == 7
        assert node.get_parameters_by_prefix("gains")["lambda"].value == 4.0
        with pytest.raises(rt.ParameterError, match="not declared"):
            node.get_parameter("nope")
        assert rt.create_node("simulator", namespace="/arm2").declare_parameter(
            "dt", 0.0).value == 1e-3
        other = rt.create_node("scenario")
        assert other.declare_parameter("rate_hz", 1).value == 200  # -p beat the file's /**
        assert other.declare_parameter("law", "none").value == "ssmc"
    finally:
        rt.shutdown()


def test_wildcard_and_p_override_order() -> None:
    """-p goes under /** and later sources override earlier ones."""
    a = P.parse_ros_args(["--ros-args", "-p", "x:=1", "-p", "x:=2"])
    assert a.overrides_for("/any")["x"].value == 2
    b = P.parse_ros_args(["--ros-args", "-p", "controller:x:=3", "-p", "x:=1"])
    assert b.overrides_for("/controller")["x"].value == 3
    assert b.overrides_for("/other")["x"].value == 1


def test_value_typing_like_rcl() -> None:
    pv = P.parse_value
    assert pv("1") == 1 and isinstance(pv("1"), int)
    assert pv("1.0") == 1.0 and isinstance(pv("1.0"), float)
    assert pv("-2e3") == -2000.0
    assert pv("true") is True and pv("Off") is False
    assert pv("'true'") == "true" and pv('"3"') == "3"
    assert pv("hello") == "hello" and pv("null") == "null"
    assert pv("[1, 2]") == [1, 2] and pv("[a, 'b']") == ["a", "b"]
    assert pv("[1.5, 2.0]") == [1.5, 2.0] and pv("[true, false]") == [True, False]
    assert math.isinf(pv(".inf"))
    with pytest.raises(rt.ParameterError, match="homogeneous"):
        pv("[1, 2.5]")
    with pytest.raises(rt.ParameterError, match="mapping"):
        pv("{a: 1}")


@pytest.mark.parametrize("text, match", [
    ("controller:\n  ros__parameters:\n    a: [1, 2\n", "invalid YAML"),
    ("controller:\n  gains: 3\n", "ros__parameters"),
    ("- a\n- b\n", "top level"),
    ("c:\n  ros__parameters:\n    k: [1, x]\n", "homogeneous"),
    ("c:\n  ros__parameters: 5\n", "must be a mapping"),
])
def test_bad_params_file_names_the_file(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(rt.ParameterError, match=match) as err:
        P.parse_ros_args(["--ros-args", "--params-file", str(path)])
    assert str(path) in str(err.value)


def test_missing_params_file_and_init_raise(tmp_path: Path, domain_id: int) -> None:
    path = tmp_path / "absent.yaml"
    with pytest.raises(rt.ParameterError, match="absent.yaml"):
        rt.init(args=["x", "--ros-args", "--params-file", str(path)], domain_id=domain_id)
    assert not rt.ok()


@pytest.mark.parametrize("rule, match", [
    ("gain=3", "gain=3"), ("gain:=", "no value"), ("bad name:=1", "bad parameter name"),
    ("a..b:=1", "bad parameter name"),
])
def test_bad_p_syntax_names_the_rule(rule: str, match: str) -> None:
    with pytest.raises(rt.ParameterError, match=match) as err:
        P.parse_ros_args(["--ros-args", "-p", rule])
    assert rule.split(":=")[0] in str(err.value)


def test_unknown_ros_args_and_trailing_flag() -> None:
    with pytest.raises(rt.ParameterError, match="unknown ROS argument '--frobnicate'"):
        P.parse_ros_args(["--ros-args", "--frobnicate"])
    with pytest.raises(rt.ParameterError, match="trailing '-p'"):
        P.parse_ros_args(["--ros-args", "-p"])
    a = P.parse_ros_args(["prog", "--frobnicate", "--ros-args", "-p", "a:=1", "--", "tail"])
    assert a.non_ros == ["prog", "--frobnicate", "tail"]


def test_ill_typed_override_is_an_error(domain_id: int) -> None:
    try:
        rt.init(args=["x", "--ros-args", "-p", "gain:=3", "-p", "joints:=[a, b]"],
                domain_id=domain_id)
        node = rt.create_node("controller")
        with pytest.raises(rt.ParameterError, match="'gain'.*DOUBLE.*'-p gain:=3'.*INTEGER"):
            node.declare_parameter("gain", 1.0)
        with pytest.raises(rt.ParameterError, match="BYTE_ARRAY"):
            node.declare_parameter("joints", [])  # rclpy's rule: [] is a byte array
        assert node.declare_parameter("joints2", rt.ParameterType.STRING_ARRAY).type_ is \
            rt.ParameterType.STRING_ARRAY
        with pytest.raises(rt.ParameterError, match="without a default"):
            node.get_parameter("joints2")
        assert node.undeclared_overrides() == ["gain", "joints"]
    finally:
        rt.shutdown()


def test_node_name_and_namespace_remaps(domain_id: int) -> None:
    try:
        rt.init(args=["x", "--ros-args", "-r", "__node:=ctrl2", "-r", "__ns:=/arm1",
                      "-r", "commands:=/other/commands"], domain_id=domain_id)
        node = rt.create_node("controller")
        assert node.get_fully_qualified_name() == "/arm1/ctrl2"
        assert node.resolve_topic_name("commands") == "/other/commands"
        assert node.resolve_topic_name("~/state") == "/arm1/ctrl2/state"
        node2 = rt.create_node("sim", args=["--ros-args", "-p", "dt:=0.002"])
        assert node2.declare_parameter("dt", 0.001).value == 0.002
    finally:
        rt.shutdown()
