"""np.linalg.solve and np.linalg.inv for the laws' small float64 systems, at a fifth of
the cost.

On a 6 x 6 system np.linalg.solve spends ~14 of its ~18 us in Python: it checks and
converts its arguments, then calls numpy's LAPACK gufunc (dgesv) under an errstate that
turns a singular matrix into LinAlgError. These functions call the same gufunc under the
same errstate for arrays that are already float64, so they give the same bits and raise
the same error; anything else (another dtype) goes through numpy's own function.
"""

from __future__ import annotations

import numpy as np
from numpy.linalg import LinAlgError

try:  # numpy's private module (1.x and 2.x alike); without it, numpy's own functions
    from numpy.linalg import _umath_linalg as _gufuncs
except ImportError:  # pragma: no cover - a numpy that moved it
    _gufuncs = None

_REAL = "dd->d"


def _raise_singular(err: str, flag: int) -> None:
    raise LinAlgError("Singular matrix")


def _errstate() -> np.errstate:
    """np.linalg's own: a singular matrix raises, the rest of LAPACK's flags are quiet."""
    return np.errstate(call=_raise_singular, invalid="call", over="ignore", divide="ignore",
                       under="ignore")


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.linalg.solve(a, b): b one right-hand side (1-D) or one per column (2-D)."""
    if _gufuncs is None or a.dtype != np.float64 or b.dtype != np.float64 or a.ndim != 2:
        return np.linalg.solve(a, b)
    with _errstate():
        return (_gufuncs.solve1 if b.ndim == 1 else _gufuncs.solve)(a, b, signature=_REAL)


def inv(a: np.ndarray) -> np.ndarray:
    """np.linalg.inv(a) of a square float64 matrix."""
    if _gufuncs is None or a.dtype != np.float64 or a.ndim != 2:
        return np.linalg.inv(a)
    with _errstate():
        return _gufuncs.inv(a, signature="d->d")
