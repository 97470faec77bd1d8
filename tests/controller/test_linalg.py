"""dualarm_controller.linalg: numpy's solve and inv, the same bits and errors, cheaper."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_controller import linalg


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_the_same_bits_as_numpy(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        a = rng.normal(size=(n, n)) + n * np.eye(n)
        b, bs = rng.normal(size=n), rng.normal(size=(n, 2))
        assert np.array_equal(linalg.solve(a, b), np.linalg.solve(a, b))
        assert np.array_equal(linalg.solve(a, bs), np.linalg.solve(a, bs))
        assert np.array_equal(linalg.inv(a), np.linalg.inv(a))


def test_a_singular_matrix_raises_like_numpy():
    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    with pytest.raises(np.linalg.LinAlgError, match="Singular"):
        linalg.solve(singular, np.ones(2))
    with pytest.raises(np.linalg.LinAlgError, match="Singular"):
        linalg.inv(singular)


def test_other_dtypes_go_through_numpy():
    a = np.array([[2, 0], [0, 4]])
    assert np.array_equal(linalg.solve(a, np.array([2, 4])), [1.0, 1.0])
    assert np.array_equal(linalg.inv(a), np.linalg.inv(a))
