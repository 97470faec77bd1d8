"""Two runs' metrics compared field by field (graph against headless)."""

from __future__ import annotations

import math


def assert_same_metrics(a: dict, b: dict, tol: float = 1e-9) -> None:
    """The same keys and list lengths all the way down, floats within ``tol``, the
    rest equal; a failure names the path of the first difference."""

    def walk(x, y, path):
        if isinstance(x, dict):
            assert set(x) == set(y), path
            for k in x:
                walk(x[k], y[k], f"{path}.{k}")
        elif isinstance(x, list):
            assert len(x) == len(y), path
            for i, (u, v) in enumerate(zip(x, y, strict=True)):
                walk(u, v, f"{path}[{i}]")
        elif isinstance(x, float) and isinstance(y, float):
            assert math.isclose(x, y, rel_tol=tol, abs_tol=tol), f"{path}: {x} != {y}"
        else:
            assert x == y, f"{path}: {x!r} != {y!r}"

    walk(a, b, "metrics")
