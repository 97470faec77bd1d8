"""Fixtures of the in-process graph tests."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

# A helper module's asserts get pytest's detailed messages only when registered before
# its import (pytest rewrites test modules and conftests by itself).
pytest.register_assert_rewrite("tests.graph.same_metrics")


@pytest.fixture()
def spin_nodes(executor: SingleThreadedExecutor) -> Iterator[Callable[..., None]]:
    """add(*nodes): spin the nodes on the test's executor; each is removed and destroyed
    when the test ends, so the next test on the domain never meets its endpoints."""
    nodes: list[Node] = []

    def add(*new: Node) -> None:
        for node in new:
            nodes.append(node)
            executor.add_node(node)

    yield add
    for node in reversed(nodes):
        executor.remove_node(node)
        node.destroy_node()
