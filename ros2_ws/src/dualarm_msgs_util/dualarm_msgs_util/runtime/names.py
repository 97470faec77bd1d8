"""ROS 2 name rules (node names, namespaces, topic resolution, remapping) for Cyclone."""

from __future__ import annotations

import re

_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$|^[0-9][A-Za-z0-9_]*$")
_NODE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def validate_node_name(name: str) -> str:
    """Return ``name`` if it is a valid ROS node name, else raise ValueError."""
    if not _NODE.match(name or ""):
        raise ValueError(f"invalid node name {name!r}: use letters, digits and '_'")
    return name


def normalize_namespace(ns: str) -> str:
    """'' or 'a/b' or '/a/b/' -> '/' or '/a/b' (validated)."""
    ns = "/" + (ns or "").strip("/")
    if ns != "/":
        for tok in ns[1:].split("/"):
            if not _TOKEN.match(tok) or tok[0].isdigit():
                raise ValueError(f"invalid namespace {ns!r} (token {tok!r})")
    return ns


def resolve(name: str, node_name: str, namespace: str) -> str:
    """Expand a topic name to its fully qualified form like rcl (``~``, relative, ``{node}``)."""
    if not name:
        raise ValueError("empty topic name")
    ns = normalize_namespace(namespace)
    name = name.replace("{node}", node_name).replace("{ns}", ns).replace("{namespace}", ns)
    if name == "~" or name.startswith("~/"):
        base = ns.rstrip("/") + "/" + node_name
        name = base + name[1:]
    elif not name.startswith("/"):
        name = ns.rstrip("/") + "/" + name
    if name.endswith("/") or "//" in name:
        raise ValueError(f"invalid topic name {name!r}")
    for tok in name[1:].split("/"):
        if not _TOKEN.match(tok):
            raise ValueError(f"invalid topic name {name!r} (token {tok!r})")
    return name


def dds_topic(fqn: str) -> str:
    """ROS topic ``/a/b`` -> DDS topic ``rt/a/b`` (rmw_cyclonedds_cpp convention)."""
    return "rt" + fqn


def apply_remaps(fqn: str, remaps: list[tuple[str | None, str, str]], node_name: str,
                 namespace: str) -> str:
    """Apply the first matching ``[node:]from:=to`` rule (names resolved in the node's scope)."""
    for node, src, dst in remaps:
        if node is not None and node != node_name:
            continue
        if src.startswith("__"):
            continue
        if resolve(src, node_name, namespace) == fqn:
            return resolve(dst, node_name, namespace)
    return fqn
