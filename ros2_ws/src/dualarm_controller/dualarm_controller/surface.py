"""Errors and the cross-coupled sliding surface of the synchronous controller.

    e   = q - q_d
    e_s = (L x I_n) e            synchronisation error (L: Laplacian of the coupling graph)
    e_c = (I + alpha (L x I_n)) e   cross-coupling error
    s   = de_c + lambda e_c

For two arms L = [[1, -1], [-1, 1]], so e1s = e1 - e2 and e2s = e2 - e1 (paper eq. 6).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def coupling_laplacian(n_arms: int, graph: str = "complete") -> np.ndarray:
    """Laplacian of the arms' coupling graph: complete, chain (a path) or ring."""
    if n_arms < 1:
        raise ValueError("need at least one arm")
    adj = np.zeros((n_arms, n_arms))
    if graph == "complete":
        adj[:] = 1.0
        np.fill_diagonal(adj, 0.0)
    elif graph in ("chain", "ring"):
        for i in range(n_arms - 1):
            adj[i, i + 1] = adj[i + 1, i] = 1.0
        if graph == "ring" and n_arms > 2:
            adj[0, -1] = adj[-1, 0] = 1.0
    else:
        raise ValueError(f"unknown coupling graph '{graph}' (complete, chain, ring)")
    return np.diag(adj.sum(axis=1)) - adj


class SurfaceValues(NamedTuple):
    e: np.ndarray
    de: np.ndarray
    e_s: np.ndarray
    e_c: np.ndarray
    de_c: np.ndarray
    s: np.ndarray


class CrossCoupledSlidingSurface:
    """s = de_c + lambda e_c with e_c = (I + alpha T) e, T = L x I_n."""

    def __init__(self, n_arms: int, n_joints: int, alpha: np.ndarray, lam: np.ndarray,
                 graph: str = "complete") -> None:
        nv = n_arms * n_joints
        self.sync_matrix = np.kron(coupling_laplacian(n_arms, graph), np.eye(n_joints))
        self.coupling_matrix = np.eye(nv) + np.diag(np.broadcast_to(alpha, nv)) @ self.sync_matrix
        self.lam = np.broadcast_to(np.asarray(lam, dtype=float), (nv,)).copy()

    def evaluate(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray,
                 dq_d: np.ndarray) -> SurfaceValues:
        e = q - q_d
        de = dq - dq_d
        e_c = self.coupling_matrix @ e
        de_c = self.coupling_matrix @ de
        return SurfaceValues(e, de, self.sync_matrix @ e, e_c, de_c, de_c + self.lam * e_c)
