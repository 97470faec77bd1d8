"""Reading dualarm's YAML files (ROS 2 parameter-file format) with errors that name the culprit.

Every loader in the project raises :class:`ConfigError` (errors.py; imported from here
too) carrying the file and the dotted field, so the command line can print one line and
exit with status 2.
"""

from __future__ import annotations

import math
import os
import re
import site
import sys
import sysconfig
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

WILDCARD_NODE = "/**"
SHARE_ENV = "DUALARM_SHARE"
SHARE_PACKAGE = "dualarm_description"


def _is_share(folder: Path) -> bool:
    return (folder / "config" / "dualarm.yaml").is_file() and (folder / "urdf").is_dir()


def _installed_shares() -> list[Path]:
    """Where an install put dualarm_description's share: ament_index first (colcon), then
    the data folder of a pip install (`<prefix>/share/dualarm_description`, from setup.py
    data_files)."""
    found: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory

        found.append(Path(get_package_share_directory(SHARE_PACKAGE)))
    except (ImportError, LookupError, ValueError, OSError):  # no ROS, or not in the index
        pass
    prefixes = [sysconfig.get_path("data"), sys.prefix, sys.base_prefix, site.USER_BASE]
    found += [Path(p) / "share" / SHARE_PACKAGE for p in prefixes if p]
    return found


def share_root() -> Path:
    """Folder holding `config/` and `urdf/`, so relative paths work from any directory.

    Order: $DUALARM_SHARE; the source checkout this module lives in; dualarm_description's
    ament_index share (colcon install); the installed data of a pip wheel.
    """
    env = os.environ.get(SHARE_ENV)
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for folder in [*here.parents, *_installed_shares()]:
        if _is_share(folder):
            return folder
    raise ConfigError(SHARE_ENV, "", "cannot find the dualarm share folder; set DUALARM_SHARE")


#: The files a run uses unless told otherwise (relative to the share folder): one owner.
DEFAULT_DESCRIPTION_FILE = "config/dualarm.yaml"
DEFAULT_SCENARIO_FILE = "config/study_paper.yaml"
DEFAULT_CONTROLLER_FILE = "config/controller.yaml"
DEFAULT_SIMULATOR_FILE = "config/simulator.yaml"


def given_by(path: str | os.PathLike[str]) -> str:
    """How a node is given the parameters of a file: the end of a 'missing' error."""
    return f"start with --ros-args --params-file {path}"


def resolve_path(path: str | os.PathLike[str], base: Path | None = None) -> Path:
    """An absolute path as given; a relative one against `base`, else the working
    directory when it exists there, else the share root."""
    p = Path(path)
    if p.is_absolute():
        return p
    if base is not None:
        return base / p
    if p.exists():
        return p.resolve()
    return share_root() / p


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads 1e9 and 1.0e9 as floats, as YAML 1.2 and ROS 2's parameter
    parser do (YAML 1.1 wants a dot and a signed exponent: 1.0e+9)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"""),
    list("-+0123456789."))


def load_yaml(path: str | os.PathLike[str]) -> Any:
    """Parse a YAML file; a missing or unreadable file or a syntax error is a ConfigError
    naming the file (and line)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(p, "", "file not found")
    try:
        with p.open(encoding="utf-8") as fh:
            return yaml.load(fh, Loader=_Loader)
    except OSError as exc:  # there, but not ours to read (permissions)
        raise ConfigError(p, "", f"cannot read it ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(p, "", f"not UTF-8 text (at byte {exc.start})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(p, line, f"invalid YAML: {problem}") from None


def unflatten(params: Mapping[str, Any]) -> dict[str, Any]:
    """Turn ROS 2 dotted parameter names (`gains.k`) back into nested dicts."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        node = out
        parts = str(key).split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError("parameters", str(key), "conflicts with a scalar parameter")
        if isinstance(value, Mapping):
            node.setdefault(parts[-1], {}).update(unflatten(value))
        else:
            node[parts[-1]] = value
    return out


def node_parameters(path: str | os.PathLike[str], node_name: str) -> dict[str, Any]:
    """The `ros__parameters` of `node_name` in a ROS 2 parameter file, merged over `/**`."""
    return _node_parameters(load_yaml(path), path, node_name)


def _node_parameters(data: Any, path: str | os.PathLike[str], node_name: str) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise ConfigError(path, "", "expected a mapping of node names to ros__parameters")
    merged: dict[str, Any] = {}
    found = False
    for key in dict.fromkeys((WILDCARD_NODE, node_name, "/" + node_name.lstrip("/"))):
        if key not in data:
            continue
        section = data[key]
        if not isinstance(section, Mapping) or "ros__parameters" not in section:
            raise ConfigError(path, str(key), "expected a 'ros__parameters' mapping")
        params = section["ros__parameters"]
        if not isinstance(params, Mapping):
            raise ConfigError(path, f"{key}.ros__parameters", "expected a mapping")
        _deep_update(merged, unflatten(params))
        found = True
    if not found:
        raise ConfigError(path, node_name, f"no parameters for node '{node_name}' (nor '/**')")
    return merged


#: The graph's control rate (Hz), named once: under `/**` of the controller file, so that
#: every node started with that file as a parameter file (a launch file, `--params-file`)
#: gets the same value from ROS, as ros2_control_demos name `update_rate` once.
RATE_PARAMETER = "rate_hz"
#: The control rates a node accepts (Hz).
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 10000.0


def control_rate_hz(path: str | os.PathLike[str] | None = None) -> float:
    """The graph's control rate: `rate_hz` under `/**` of a controller file (default
    config/controller.yaml).

    Raises:
        ConfigError: it is missing there, out of range, or named again under a node.
    """
    resolved = resolve_path(path or DEFAULT_CONTROLLER_FILE)
    data = load_yaml(resolved)
    if not isinstance(data, Mapping):
        raise ConfigError(resolved, "", "expected a mapping of node names to ros__parameters")
    for key, section in data.items():
        params = section.get("ros__parameters") if isinstance(section, Mapping) else None
        if key != WILDCARD_NODE and isinstance(params, Mapping) and RATE_PARAMETER in params:
            raise ConfigError(resolved, f"{key}.{RATE_PARAMETER}",
                              f"the control rate is named once, under {WILDCARD_NODE} "
                              "(every node reads it there)")
    shared = _node_parameters(data, resolved, WILDCARD_NODE) if WILDCARD_NODE in data else {}
    if RATE_PARAMETER not in shared:
        raise ConfigError(resolved, f"{WILDCARD_NODE}.{RATE_PARAMETER}",
                          "missing: the graph's control rate (Hz), for every node")
    return Fields(shared, resolved, WILDCARD_NODE).number(RATE_PARAMETER, low=MIN_RATE_HZ,
                                                          high=MAX_RATE_HZ)


def parameter_file_text(nodes: Mapping[str, Mapping[str, Any]],
                        source: str | os.PathLike[str] = "parameters") -> str:
    """``nodes`` (node name or `/**` -> its parameters, nested) as the text of a ROS 2
    parameter file that rcl loads (`--ros-args --params-file`).

    rcl's parser takes no empty mapping, no empty list and no list that mixes integers and
    doubles: an empty mapping names no parameter and is left out, a mixed list becomes
    doubles (the validators read both as numbers), an empty list is refused.

    Raises:
        ConfigError: a value rcl cannot take (an empty list), naming ``source`` and field.
    """
    body = {node: {"ros__parameters": _rcl_values(params, source, node)}
            for node, params in nodes.items()}
    return yaml.safe_dump(body, sort_keys=False, default_flow_style=None)


def write_parameter_file(nodes: Mapping[str, Mapping[str, Any]],
                         path: str | os.PathLike[str]) -> Path:
    """Write ``nodes`` to ``path`` as a ROS 2 parameter file (parameter_file_text)."""
    out = Path(path)
    out.write_text(parameter_file_text(nodes, out))
    return out


def _rcl_values(data: Mapping[str, Any], source: str | os.PathLike[str],
                field: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        where = f"{field}.{key}"
        if isinstance(value, Mapping):
            if value:
                out[str(key)] = _rcl_values(value, source, where)
        elif isinstance(value, list | tuple):
            if not value:
                raise ConfigError(source, where, "an empty list cannot be a ROS parameter")
            numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            mixed = numbers and any(isinstance(v, float) for v in value)
            out[str(key)] = [float(v) for v in value] if mixed else list(value)
        else:
            out[str(key)] = value
    return out


def _deep_update(dst: dict[str, Any], src: Mapping[str, Any]) -> None:
    for key, value in src.items():
        if isinstance(value, Mapping) and isinstance(dst.get(key), dict):
            _deep_update(dst[key], value)
        else:
            dst[key] = value


class Fields:
    """Typed access to one mapping of a config file; every error names file and field."""

    def __init__(self, data: Any, source: str | os.PathLike[str], prefix: str = "") -> None:
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ConfigError(source, prefix, "expected a mapping")
        self.data = data
        self.source = str(source)
        self.prefix = prefix

    def field(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(self.source, self.field(key), message)

    def has(self, key: str) -> bool:
        return key in self.data

    def keys(self) -> list[str]:
        return [str(k) for k in self.data]

    def sub(self, key: str, required: bool = False) -> Fields:
        if key not in self.data:
            if required:
                raise self.error(key, "missing")
            return Fields({}, self.source, self.field(key))
        return Fields(self.data[key], self.source, self.field(key))

    def raw(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def string(self, key: str, default: str | None = None) -> str:
        value = self.data.get(key, default)
        if value is None:
            raise self.error(key, "missing")
        if not isinstance(value, str) or not value:
            raise self.error(key, f"expected a non-empty string, got {value!r}")
        return value

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        low: float | None = None,
        high: float | None = None,
        strictly_positive: bool = False,
    ) -> float:
        value = self.data.get(key, default)
        if value is None:
            raise self.error(key, "missing")
        return check_number(value, self.source, self.field(key), low, high, strictly_positive)

    def numbers(
        self,
        key: str,
        default: Sequence[float] | None = None,
        *,
        length: int | None = None,
        allowed_lengths: Sequence[int] | None = None,
        low: float | None = None,
        strictly_positive: bool = False,
    ) -> list[float]:
        value = self.data.get(key, default)
        if value is None:
            raise self.error(key, "missing")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, Sequence) or isinstance(value, str):
            raise self.error(key, f"expected a list of numbers, got {value!r}")
        out = [
            check_number(v, self.source, f"{self.field(key)}[{i}]", low, None, strictly_positive)
            for i, v in enumerate(value)
        ]
        if length is not None and len(out) != length:
            raise self.error(key, f"expected {length} numbers, got {len(out)}")
        if allowed_lengths is not None and len(out) not in allowed_lengths:
            allowed = " or ".join(str(n) for n in allowed_lengths)
            raise self.error(key, f"expected {allowed} numbers, got {len(out)}")
        return out

    def strings(self, key: str, default: Sequence[str] | None = None) -> list[str]:
        value = self.data.get(key, default)
        if value is None:
            raise self.error(key, "missing")
        if not isinstance(value, Sequence) or isinstance(value, str):
            raise self.error(key, f"expected a list of strings, got {value!r}")
        for i, v in enumerate(value):
            if not isinstance(v, str) or not v:
                raise ConfigError(self.source, f"{self.field(key)}[{i}]", "expected a string")
        return list(value)


def check_number(
    value: Any,
    source: str,
    field: str,
    low: float | None = None,
    high: float | None = None,
    strictly_positive: bool = False,
) -> float:
    """A finite float within bounds, else a ConfigError naming `field`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, field, f"expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(source, field, f"must be finite, got {value!r}")
    if strictly_positive and x <= 0.0:
        raise ConfigError(source, field, f"must be > 0, got {x:g}")
    if low is not None and x < low:
        raise ConfigError(source, field, f"must be >= {low:g}, got {x:g}")
    if high is not None and x > high:
        raise ConfigError(source, field, f"must be <= {high:g}, got {x:g}")
    return x


def per_joint(
    values: Sequence[float], n_arms: int, n_joints: int, source: str, field: str
) -> list[float]:
    """Expand a per-joint setting given as 1, n or K*n numbers to K*n, arm1-then-arm2."""
    if len(values) == 1:
        return list(values) * (n_arms * n_joints)
    if len(values) == n_joints:
        return list(values) * n_arms
    if len(values) == n_arms * n_joints:
        return list(values)
    raise ConfigError(
        source, field, f"expected 1, {n_joints} or {n_arms * n_joints} values, got {len(values)}"
    )
