"""The rclpy adapter against rclpy's real Jazzy API, without rclpy installed.

rclpy cannot be installed here, so ``rclpy_jazzy_api.json`` records the Jazzy
signatures the adapter relies on (transcribed from the ros2/rclpy sources it names)
plus the calls rclpy itself makes into methods the adapter overrides. The tests parse
``runtime/rclpy_backend.py`` and check every rclpy name it uses exists with compatible
parameters, and that our overrides still accept rclpy's internal calls. A small fake
rclpy that reproduces the recorded behaviours then runs the adapter's parameter code.
"""

from __future__ import annotations

import ast
import enum
import importlib.util
import inspect
import json
import sys
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from dualarm_msgs_util.runtime import params as rt_params

HERE = Path(__file__).resolve().parent
API = json.loads((HERE / "rclpy_jazzy_api.json").read_text())
ADAPTER = (HERE.parents[1] / "ros2_ws/src/dualarm_msgs_util/dualarm_msgs_util/runtime"
           / "rclpy_backend.py")
TREE = ast.parse(ADAPTER.read_text())
_KINDS = {"pos": inspect.Parameter.POSITIONAL_OR_KEYWORD,
          "kwonly": inspect.Parameter.KEYWORD_ONLY,
          "varargs": inspect.Parameter.VAR_POSITIONAL,
          "varkw": inspect.Parameter.VAR_KEYWORD}


def recorded(params: list[list[Any]], drop_self: bool = False) -> inspect.Signature:
    """inspect.Signature from the fixture's [name, kind, has_default] triples."""
    out = [inspect.Parameter(n, _KINDS[k], default=None if d else inspect.Parameter.empty)
           for n, k, d in params]
    return inspect.Signature(out[1:] if drop_self and out and out[0].name == "self" else out)


def from_ast(fn: ast.FunctionDef) -> inspect.Signature:
    """inspect.Signature of a function in the adapter's source."""
    a = fn.args
    P = inspect.Parameter
    pos = a.posonlyargs + a.args
    defaults = [P.empty] * (len(pos) - len(a.defaults)) + [None] * len(a.defaults)
    ps = [P(x.arg, P.POSITIONAL_OR_KEYWORD, default=d) for x, d in zip(pos, defaults, strict=True)]
    if a.vararg:
        ps.append(P(a.vararg.arg, P.VAR_POSITIONAL))
    ps += [P(x.arg, P.KEYWORD_ONLY, default=P.empty if d is None else None)
           for x, d in zip(a.kwonlyargs, a.kw_defaults, strict=True)]
    if a.kwarg:
        ps.append(P(a.kwarg.arg, P.VAR_KEYWORD))
    return inspect.Signature(ps)


def bind_call(sig: inspect.Signature, call: ast.Call, extra_positional: int = 0) -> None:
    """Bind a call's shape to ``sig`` (TypeError if incompatible). ``*x``/``**x`` parts are
    skipped: they forward whatever the adapter itself was given."""
    n_pos = extra_positional + sum(not isinstance(a, ast.Starred) for a in call.args)
    kws = {k.arg: None for k in call.keywords if k.arg is not None}
    sig.bind_partial(*[None] * n_pos, **kws) if any(
        isinstance(a, ast.Starred) for a in call.args) or any(
        k.arg is None for k in call.keywords) else sig.bind(*[None] * n_pos, **kws)


def aliases() -> dict[str, str]:
    """Local names bound to rclpy objects by the adapter's imports."""
    out: dict[str, str] = {}
    for node in ast.walk(TREE):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "rclpy":
                    out[a.asname or "rclpy"] = a.name if a.asname else "rclpy"
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("rclpy"):
            for a in node.names:
                out[a.asname or a.name] = f"{node.module}.{a.name}"
    return out


def dotted(expr: ast.AST, names: dict[str, str]) -> str | None:
    """``rclpy.qos.HistoryPolicy.KEEP_ALL`` for an attribute chain rooted at an rclpy name."""
    parts: list[str] = []
    while isinstance(expr, ast.Attribute):
        parts.append(expr.attr)
        expr = expr.value
    if isinstance(expr, ast.Name) and expr.id in names:
        return ".".join([names[expr.id], *reversed(parts)])
    return None


def known(name: str) -> bool:
    """Is ``name`` a recorded rclpy function, class, enum (member) or exception?"""
    everything = [*API["functions"], *API["classes"], *API["enums"], *API["names"]]
    if name in everything:
        return True
    parent, _, member = name.rpartition(".")
    if parent in API["enums"]:
        return member in API["enums"][parent]
    if parent in API["classes"]:
        return member in API["classes"][parent]
    return any(e.startswith(name + ".") for e in everything)  # a module, e.g. rclpy.qos


def rclpy_uses() -> Iterator[tuple[str, ast.AST]]:
    names = aliases()
    for node in ast.walk(TREE):
        if isinstance(node, (ast.Attribute, ast.Name)) and isinstance(node.ctx, ast.Load):
            full = dotted(node, names) if isinstance(node, ast.Attribute) else names.get(node.id)
            if full:
                yield full, node


def our_class(name: str) -> ast.ClassDef:
    return next(n for n in TREE.body if isinstance(n, ast.ClassDef) and n.name == name)


def methods(cls: ast.ClassDef) -> dict[str, ast.FunctionDef]:
    return {f.name: f for f in cls.body if isinstance(f, ast.FunctionDef)}


RCLPY_NODE = API["classes"]["rclpy.node.Node"]
RCLPY_EXECUTOR = API["classes"]["rclpy.executors.SingleThreadedExecutor"]


# ------------------------------------------------------------------ static conformance


def test_every_rclpy_name_the_adapter_uses_exists_in_jazzy() -> None:
    used = {name for name, _ in rclpy_uses()}
    assert used, "the adapter should use rclpy"
    missing = sorted(n for n in used if not known(n))
    assert not missing, f"not in rclpy Jazzy (per {API['sources']}): {missing}"


def test_calls_to_rclpy_functions_and_classes_bind_to_jazzy_signatures() -> None:
    names = aliases()
    checked = 0
    for call in (n for n in ast.walk(TREE) if isinstance(n, ast.Call)):
        target = dotted(call.func, names) if isinstance(call.func, ast.Attribute) else (
            names.get(call.func.id) if isinstance(call.func, ast.Name) else None)
        if target in API["functions"]:
            bind_call(recorded(API["functions"][target]), call)
        elif target in API["classes"]:
            spec = API["classes"][target]
            bind_call(recorded(spec["__init__"], drop_self=True), call)
            if "@kwargs" in spec:
                assert {k.arg for k in call.keywords} <= set(spec["@kwargs"]), target
        elif target and target.rsplit(".", 1)[0] in API["enums"]:
            pass  # Enum(value) lookups, e.g. Parameter.Type(int)
        else:
            continue
        checked += 1
    assert checked >= 5


def test_node_subclass_calls_only_existing_node_methods() -> None:
    cls = our_class("Node")
    ours = methods(cls)
    for call in (n for n in ast.walk(cls) if isinstance(n, ast.Call)):
        f = call.func
        if not isinstance(f, ast.Attribute):
            continue
        is_super = isinstance(f.value, ast.Call) and getattr(f.value.func, "id", "") == "super"
        is_self = isinstance(f.value, ast.Name) and f.value.id == "self" and f.attr not in ours
        if is_super or is_self:
            assert f.attr in RCLPY_NODE, f"rclpy Node has no method {f.attr!r}"
            bind_call(recorded(RCLPY_NODE[f.attr], drop_self=True), call)
    for node in ast.walk(cls):  # private rclpy attributes read with getattr(self, "...")
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "getattr":
            attr = node.args[1].value  # type: ignore[attr-defined]
            assert attr in RCLPY_NODE["@attributes"], attr


def test_overrides_accept_rclpy_signatures_and_rclpy_internal_calls() -> None:
    """rclpy calls some of these methods on itself (declare_parameter -> declare_parameters):
    an override must take every argument rclpy's version takes, the same way."""
    ours = methods(our_class("Node"))
    for name, fn in ours.items():
        if name not in RCLPY_NODE:
            continue
        mine = from_ast(fn)
        theirs = recorded(RCLPY_NODE[name])
        has_varkw = any(p.kind is p.VAR_KEYWORD for p in mine.parameters.values())
        mine_pos = [p.name for p in mine.parameters.values() if p.kind is p.POSITIONAL_OR_KEYWORD]
        for i, p in enumerate(theirs.parameters.values()):
            if p.kind is p.POSITIONAL_OR_KEYWORD:
                assert i < len(mine_pos) and mine_pos[i] == p.name, (name, p.name)
                if p.default is not p.empty:
                    assert mine.parameters[p.name].default is not p.empty, (name, p.name)
            elif p.kind is p.KEYWORD_ONLY:
                assert p.name in mine.parameters or has_varkw, (name, p.name)
    for call in API["internal_calls"]:
        if call["method"] in ours:
            mine = from_ast(ours[call["method"]])
            mine.bind(*[None] * (1 + call["positional"]), **dict.fromkeys(call["keywords"]))


def test_executor_wrapper_calls_existing_executor_methods() -> None:
    cls = our_class("Executor")
    seen = set()
    for call in (n for n in ast.walk(cls) if isinstance(n, ast.Call)):
        f = call.func
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Attribute) \
                and f.value.attr == "_ex":
            assert f.attr in RCLPY_EXECUTOR, f.attr
            bind_call(recorded(RCLPY_EXECUTOR[f.attr], drop_self=True), call)
            seen.add(f.attr)
    assert {"add_node", "spin_once", "shutdown"} <= seen


def test_parameter_type_numbers_match_rclpy() -> None:
    """The adapter converts ParameterType to Parameter.Type by number."""
    assert {t.name: int(t) for t in rt_params.ParameterType} == \
        API["enums"]["rclpy.parameter.Parameter.Type"]


# ------------------------------------------------------------------ behaviour on a fake rclpy


def _fake_rclpy() -> dict[str, types.ModuleType]:
    """Just enough rclpy to run the adapter, following the recorded Jazzy behaviour:
    declare_parameter delegates to self.declare_parameters; undeclared/uninitialised
    parameters raise ParameterNotDeclared/UninitializedException; the parameter service
    catches those from node.get_parameter."""
    mods = {n: types.ModuleType(n) for n in (
        "rclpy", "rclpy.node", "rclpy.qos", "rclpy.executors", "rclpy.parameter",
        "rclpy.exceptions")}
    ex = mods["rclpy.exceptions"]
    for n in API["names"]:
        mod, _, cls = n.rpartition(".")
        setattr(mods[mod], cls, type(cls, (Exception,), {}))

    class Parameter:
        Type = enum.Enum("Type", API["enums"]["rclpy.parameter.Parameter.Type"])

        def __init__(self, name: str, type_: Any = None, value: Any = None) -> None:
            self.name, self.value = name, value
            self.type_ = type_ or _type_of(value)

    def _type_of(value: Any) -> Any:
        T = Parameter.Type
        if value is None:
            return T.NOT_SET
        if isinstance(value, bool):
            return T.BOOL
        if isinstance(value, int):
            return T.INTEGER  # an IntEnum such as our ParameterType lands here
        if isinstance(value, float):
            return T.DOUBLE
        if isinstance(value, str):
            return T.STRING
        return T.DOUBLE_ARRAY if all(isinstance(v, float) for v in value) else T.STRING_ARRAY

    class Node:
        def __init__(self, node_name: str, *, namespace: Any = None, cli_args: Any = None,
                     parameter_overrides: Any = None, **_: Any) -> None:
            self._name = node_name
            self._parameters: dict[str, Any] = {}
            self._parameter_overrides = {p.name: p for p in parameter_overrides or []}
            if not self.has_parameter("use_sim_time"):  # TimeSource.attach_node
                self.declare_parameter("use_sim_time", False)
            self.get_parameter("use_sim_time")

        def get_fully_qualified_name(self) -> str:
            return "/" + self._name

        def has_parameter(self, name: str) -> bool:
            return name in self._parameters

        def declare_parameter(self, name: str, value: Any = None, descriptor: Any = None,
                              ignore_override: bool = False) -> Any:
            args = (name,) if value is None and descriptor is None else (name, value, descriptor)
            return self.declare_parameters("", [args], ignore_override)[0]

        def declare_parameters(self, namespace: str, parameters: Any,
                               ignore_override: bool = False) -> list[Any]:
            out = []
            for entry in parameters:
                name = f"{namespace}.{entry[0]}" if namespace else entry[0]
                if name in self._parameters:
                    raise ex.ParameterAlreadyDeclaredException([name])
                second = entry[1] if len(entry) > 1 else None
                typ = second if isinstance(second, Parameter.Type) else _type_of(second)
                value = None if isinstance(second, Parameter.Type) else second
                if not ignore_override and name in self._parameter_overrides:
                    value = self._parameter_overrides[name].value
                    if _type_of(value) != typ:
                        raise ex.InvalidParameterTypeException(name)
                self._parameters[name] = Parameter(name, typ if value is None else None, value)
                self._parameters[name].static = value is None
                out.append(self._parameters[name])
            return out

        def get_parameter(self, name: str) -> Any:
            if name not in self._parameters:
                raise ex.ParameterNotDeclaredException(name)
            if getattr(self._parameters[name], "static", False):
                raise ex.ParameterUninitializedException(name)
            return self._parameters[name]

    mods["rclpy.parameter"].Parameter = Parameter
    mods["rclpy.node"].Node = Node
    for enum_name, members in API["enums"].items():
        if enum_name.startswith("rclpy.qos."):
            setattr(mods["rclpy.qos"], enum_name.rsplit(".", 1)[1], enum.IntEnum("P", members))
    mods["rclpy.qos"].QoSProfile = type("QoSProfile", (), {"__init__": lambda s, **k: None})
    mods["rclpy.executors"].SingleThreadedExecutor = object
    for sub in ("node", "qos", "executors", "parameter", "exceptions"):
        setattr(mods["rclpy"], sub, mods[f"rclpy.{sub}"])
    return mods


@pytest.fixture
def adapter(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """rclpy_backend imported against the fake rclpy (removed again afterwards)."""
    for name, mod in _fake_rclpy().items():
        monkeypatch.setitem(sys.modules, name, mod)
    name = "dualarm_msgs_util.runtime._rclpy_backend_under_test"
    spec = importlib.util.spec_from_file_location(name, ADAPTER)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)
    spec.loader.exec_module(module)
    yield module


def test_declare_parameter_does_not_recurse_and_converts_types(adapter: Any) -> None:
    """rclpy's declare_parameter calls self.declare_parameters: no infinite recursion, and
    our ParameterType arrives as Parameter.Type (not as an INTEGER default)."""
    node = adapter.Node("n", parameter_overrides=[])
    T = sys.modules["rclpy.parameter"].Parameter.Type
    assert node.declare_parameter("gains", rt_params.ParameterType.DOUBLE_ARRAY).type_ == \
        T.DOUBLE_ARRAY
    assert node.declare_parameter("joints", ("a", "b")).value == ["a", "b"]
    got = node.declare_parameters("ns", [("x", 1.5), ("y", rt_params.ParameterType.STRING)])
    assert [p.type_ for p in got] == [T.DOUBLE, T.STRING]


def test_parameter_errors_are_ours_and_still_rclpys(adapter: Any) -> None:
    """Our callers catch ParameterError; rclpy's parameter service (``ros2 param get``)
    catches ParameterNotDeclaredException from node.get_parameter - both must work."""
    exc = sys.modules["rclpy.exceptions"]
    node = adapter.Node("n")
    with pytest.raises(rt_params.ParameterError) as info:
        node.get_parameter("nope")
    assert isinstance(info.value, exc.ParameterNotDeclaredException)
    assert "nope" in str(info.value) and "/n" in str(info.value)
    node.declare_parameter("gains", rt_params.ParameterType.DOUBLE_ARRAY)
    with pytest.raises(exc.ParameterUninitializedException):
        node.get_parameter("gains")
    with pytest.raises(rt_params.ParameterError):
        node.declare_parameter("gains", 1.0)
