"""ROS 2 command-line arguments and parameters, for the backend that has no rcl.

Mirrors rcl/rclpy (Jazzy) semantics so a node behaves the same on both backends:

* ``--ros-args ... [--]`` scopes ROS arguments; ``-p/--param [node:]name:=value``,
  ``--params-file FILE``, ``-r/--remap [node:]from:=to`` (incl. ``__node``/``__ns``),
  ``--log-level LEVEL``; anything else inside ``--ros-args`` is an error.
* Values are typed like rcl_yaml_param_parser: quoted scalars are strings; plain
  scalars are bool (``true/yes/on/y``...), int, double or string; lists must be
  homogeneous; nested maps in a params file flatten to dotted names.
* All sources are merged in order of appearance (later wins) per node key; ``-p``
  without a node prefix goes under ``/**``. A node gets the ``/**`` entries
  overlaid with the entries of its fully qualified name (rclpy's precedence: a
  node-specific file entry beats a ``/**`` one, whatever the order).
* Declared parameters are statically typed: an override of another type is an
  error (rclpy's InvalidParameterTypeException), not silently converted.
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*|[0-9]+[A-Za-z0-9_]*"
_PARAM_NAME = re.compile(rf"^(?:{_TOKEN})(?:\.(?:{_TOKEN}))*$")
_NODE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TRUE = {"Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
_FALSE = {"N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
_INT = re.compile(r"^[-+]?[0-9]+$")
_FLOAT = re.compile(
    r"^[-+]?(?:[0-9]+\.?[0-9]*(?:[eE][-+]?[0-9]+)?|\.[0-9]+(?:[eE][-+]?[0-9]+)?)$"
)
_SPECIAL_FLOATS = {
    ".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan,
    ".inf": math.inf, ".Inf": math.inf, ".INF": math.inf,
    "-.inf": -math.inf, "-.Inf": -math.inf, "-.INF": -math.inf,
}
WILDCARD = "/**"


class ParameterError(ValueError):
    """A parameter source (argv, params file) or value is malformed or ill-typed."""


class ParameterType(enum.IntEnum):
    """Parameter types, numbered like ``rcl_interfaces/msg/ParameterType``."""

    NOT_SET = 0
    BOOL = 1
    INTEGER = 2
    DOUBLE = 3
    STRING = 4
    BYTE_ARRAY = 5
    BOOL_ARRAY = 6
    INTEGER_ARRAY = 7
    DOUBLE_ARRAY = 8
    STRING_ARRAY = 9

    @classmethod
    def of(cls, value: Any) -> ParameterType:
        """Infer the type of a value exactly like rclpy's ``Parameter.Type.from_parameter_value``.

        Note that an empty list is a BYTE_ARRAY there; declare list parameters with
        an explicit ``ParameterType`` when the default is empty.
        """
        if value is None:
            return cls.NOT_SET
        if isinstance(value, bool):
            return cls.BOOL
        if isinstance(value, int):
            return cls.INTEGER
        if isinstance(value, float):
            return cls.DOUBLE
        if isinstance(value, str):
            return cls.STRING
        if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
            items = value.tolist() if hasattr(value, "tolist") else list(value)
            for kind, typ in ((cls.BYTE_ARRAY, bytes), (cls.BOOL_ARRAY, bool)):
                if all(isinstance(v, typ) for v in items):
                    return kind
            if all(isinstance(v, int) and not isinstance(v, bool) for v in items):
                return cls.INTEGER_ARRAY
            if all(isinstance(v, float) for v in items):
                return cls.DOUBLE_ARRAY
            if all(isinstance(v, str) for v in items):
                return cls.STRING_ARRAY
            raise TypeError(f"list parameter values must be homogeneous: {value!r}")
        raise TypeError(f"unsupported parameter value {value!r} ({type(value).__name__})")


@dataclass(frozen=True)
class Parameter:
    """A named, typed parameter value (the part of ``rclpy.parameter.Parameter`` nodes use)."""

    name: str
    value: Any
    type_: ParameterType

    @classmethod
    def from_value(cls, name: str, value: Any) -> Parameter:
        """Build a parameter whose type is inferred from the value."""
        if isinstance(value, tuple):
            value = list(value)
        return cls(name, value, ParameterType.of(value))


@dataclass(frozen=True)
class Override:
    """A value given for a node parameter, with where it came from (for error messages)."""

    value: Any
    source: str


@dataclass
class RosArgs:
    """The result of parsing one argv's ROS arguments."""

    params: dict[str, dict[str, Override]] = field(default_factory=dict)
    remaps: list[tuple[str | None, str, str]] = field(default_factory=list)
    node_name: dict[str | None, str] = field(default_factory=dict)
    namespace: dict[str | None, str] = field(default_factory=dict)
    log_level: str | None = None
    non_ros: list[str] = field(default_factory=list)

    def merged_with(self, later: RosArgs) -> RosArgs:
        """Combine global arguments with node-specific ones (``later`` wins)."""
        out = RosArgs(log_level=later.log_level or self.log_level)
        for src in (self, later):
            for node, values in src.params.items():
                out.params.setdefault(node, {}).update(values)
            out.remaps.extend(src.remaps)
            out.node_name.update(src.node_name)
            out.namespace.update(src.namespace)
        out.non_ros = list(later.non_ros or self.non_ros)
        return out

    def overrides_for(self, fqn: str) -> dict[str, Override]:
        """Parameter overrides for one node: ``/**`` then its fully qualified name."""
        merged = dict(self.params.get(WILDCARD, {}))
        merged.update(self.params.get(fqn, {}))
        return merged


def _node_key(parts: Iterable[str]) -> str:
    """Normalise a params-file node path (``ns: {node: ...}`` or ``/ns/node``) like rcl."""
    tokens = [t for p in parts for t in str(p).strip("/").split("/") if t]
    return "/" + "/".join(tokens)


def _scalar(node: yaml.ScalarNode, where: str) -> Any:
    """Type a YAML scalar with rcl_yaml_param_parser's rules (not YAML 1.1's)."""
    text = node.value
    if node.style in ("'", '"'):
        return text
    if text == "":
        raise ParameterError(f"{where}: no value given")
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _INT.match(text):
        return int(text)
    if text in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text]
    if _FLOAT.match(text):
        return float(text)
    return text


def _value(node: yaml.Node, where: str) -> Any:
    """Convert a YAML node to a parameter value: scalar or homogeneous list of scalars."""
    if isinstance(node, yaml.ScalarNode):
        return _scalar(node, where)
    if isinstance(node, yaml.SequenceNode):
        items = []
        for i, item in enumerate(node.value):
            if not isinstance(item, yaml.ScalarNode):
                raise ParameterError(f"{where}[{i}]: list items must be scalars")
            items.append(_scalar(item, f"{where}[{i}]"))
        kinds = {type(v) for v in items}
        if len(kinds) > 1:
            names = sorted(k.__name__ for k in kinds)
            raise ParameterError(f"{where}: list mixes types {names}; lists must be homogeneous")
        return items
    raise ParameterError(f"{where}: expected a value, found a mapping")


def parse_value(text: str, where: str = "value") -> Any:
    """Parse a ``-p name:=VALUE`` value the way rcl does (a YAML scalar or flow list)."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise ParameterError(f"{where}: invalid YAML value {text!r}: {exc}") from exc
    if node is None:
        raise ParameterError(f"{where}: no value given")
    return _value(node, where)


def _flatten(node: yaml.MappingNode, prefix: str, where: str, out: dict[str, Any]) -> None:
    for key_node, val_node in node.value:
        key = str(key_node.value)
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(val_node, yaml.MappingNode):
            _flatten(val_node, name, where, out)
        else:
            out[name] = _value(val_node, f"{where}: parameter '{name}'")


def load_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 params file into ``{node_fqn_or_wildcard: {dotted_name: value}}``.

    Raises ParameterError naming the file for unreadable files, YAML errors,
    sections without ``ros__parameters`` and ill-formed values.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"params file '{path}': cannot read: {exc}") from exc
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise ParameterError(f"params file '{path}': invalid YAML: {exc}") from exc
    if root is None:
        return {}
    if not isinstance(root, yaml.MappingNode):
        raise ParameterError(
            f"params file '{path}': top level must map node names to "
            "'ros__parameters' sections")
    result: dict[str, dict[str, Any]] = {}

    def walk(node: yaml.Node, parts: list[str]) -> None:
        if not isinstance(node, yaml.MappingNode):
            raise ParameterError(
                f"params file '{path}': '{'/'.join(parts)}' has no 'ros__parameters' section")
        for key_node, val_node in node.value:
            key = str(key_node.value)
            if key == "ros__parameters":
                if not parts:
                    raise ParameterError(
                        f"params file '{path}': 'ros__parameters' needs a node name above it")
                node_key = _node_key(parts)
                if isinstance(val_node, yaml.ScalarNode) and val_node.value in ("", "~", "null"):
                    result.setdefault(node_key, {})
                    continue
                if not isinstance(val_node, yaml.MappingNode):
                    raise ParameterError(
                        f"params file '{path}': '{node_key}/ros__parameters' must be a mapping")
                _flatten(val_node, "", f"params file '{path}' node '{node_key}'",
                         result.setdefault(node_key, {}))
            else:
                walk(val_node, parts + [key])

    walk(root, [])
    return result


def _split_rule(rule: str, flag: str) -> tuple[str | None, str, str]:
    """Split ``[node:]lhs:=rhs``; raise ParameterError naming the rule if malformed."""
    if ":=" not in rule:
        raise ParameterError(f"cannot parse '{flag} {rule}': expected [node:]name:=value")
    lhs, rhs = rule.split(":=", 1)
    node: str | None = None
    if ":" in lhs and not lhs.startswith(("rostopic:", "rosservice:")):
        node, lhs = lhs.split(":", 1)
        if not _NODE_NAME.match(node):
            raise ParameterError(f"cannot parse '{flag} {rule}': bad node name {node!r}")
    return node, lhs, rhs


def parse_ros_args(argv: Sequence[str] | None) -> RosArgs:
    """Parse the ROS arguments out of an argv (program name included or not).

    Raises ParameterError for malformed rules, unreadable params files and unknown
    ROS arguments, naming the offending argument.
    """
    out = RosArgs()
    args = list(argv or [])
    i, in_ros = 0, False
    while i < len(args):
        arg = args[i]
        if arg == "--ros-args":
            in_ros = True
            i += 1
            continue
        if not in_ros:
            out.non_ros.append(arg)
            i += 1
            continue
        if arg == "--":
            in_ros = False
            i += 1
            continue
        takes_value = {"-p", "--param", "--params-file", "-r", "--remap", "--log-level",
                       "--log-config-file"}
        if arg in takes_value:
            if i + 1 >= len(args):
                raise ParameterError(f"trailing '{arg}' without a value")
            _apply(out, arg, args[i + 1])
            i += 2
            continue
        if arg in ("--enable-stdout-logs", "--disable-stdout-logs", "--enable-rosout-logs",
                   "--disable-rosout-logs", "--enable-external-lib-logs",
                   "--disable-external-lib-logs"):
            i += 1
            continue
        raise ParameterError(f"unknown ROS argument '{arg}'")
    return out


def _apply(out: RosArgs, flag: str, rule: str) -> None:
    if flag in ("-p", "--param"):
        node, name, text = _split_rule(rule, flag)
        if not _PARAM_NAME.match(name):
            raise ParameterError(f"cannot parse '{flag} {rule}': bad parameter name {name!r}")
        if text == "":
            raise ParameterError(f"cannot parse '{flag} {rule}': no value after ':='")
        value = parse_value(text, f"'{flag} {rule}'")
        key = _node_key([node]) if node else WILDCARD
        out.params.setdefault(key, {})[name] = Override(value, f"'{flag} {rule}'")
    elif flag == "--params-file":
        for node_key, values in load_params_file(rule).items():
            target = out.params.setdefault(node_key, {})
            for name, value in values.items():
                target[name] = Override(value, f"params file '{rule}'")
    elif flag in ("-r", "--remap"):
        node, lhs, rhs = _split_rule(rule, flag)
        if lhs == "__node" or lhs == "__name":
            if not _NODE_NAME.match(rhs):
                raise ParameterError(f"cannot parse '{flag} {rule}': bad node name {rhs!r}")
            out.node_name[node] = rhs
        elif lhs == "__ns":
            if not rhs.startswith("/"):
                raise ParameterError(f"cannot parse '{flag} {rule}': namespace must be absolute")
            out.namespace[node] = rhs
        else:
            for prefix in ("rostopic://", "rosservice://"):
                lhs = lhs.removeprefix(prefix)
            if not lhs or not rhs:
                raise ParameterError(f"cannot parse '{flag} {rule}': empty name")
            out.remaps.append((node, lhs, rhs))
    elif flag == "--log-level":
        out.log_level = rule.split(":")[-1].lower()


def check_override(declared: ParameterType, name: str, fqn: str, ov: Override) -> Any:
    """Return an override's value if it fits the declared type, else raise ParameterError."""
    given = ParameterType.of(ov.value)
    if declared == ParameterType.NOT_SET or given == declared:
        return ov.value
    if isinstance(ov.value, list) and not ov.value and declared >= ParameterType.BYTE_ARRAY:
        return []
    raise ParameterError(
        f"parameter '{name}' of node '{fqn}' is declared {declared.name} but "
        f"{ov.source} gives {given.name} {ov.value!r}")
