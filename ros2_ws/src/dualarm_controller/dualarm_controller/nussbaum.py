"""Nussbaum-type gain N(zeta) = exp(zeta^2) cos(pi zeta / 2) and its adaptation.

The controller applies tau = N(zeta) tau0 per joint with zeta' = sigma s tau0. N
swings through both signs with growing amplitude, so some zeta always gives the
right control direction without knowing it. exp(zeta^2) overflows float64 for
|zeta| > 26.6: the gain is held at a limit and the overflow flagged instead.
"""

from __future__ import annotations

import numpy as np


def nussbaum(zeta: np.ndarray) -> np.ndarray:
    """N(zeta) = exp(zeta^2) cos(pi zeta / 2); even in zeta, N(0) = 1."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.exp(zeta * zeta) * np.cos(0.5 * np.pi * zeta)


class NussbaumGain:
    """Per-joint zeta integrated by forward Euler at the control rate."""

    def __init__(self, nv: int, sigma: np.ndarray, dt_s: float, zeta_limit: float = 26.0) -> None:
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (nv,)).copy()
        self.dt_s = float(dt_s)
        self.zeta_limit = float(zeta_limit)
        self.zeta = np.zeros(nv)
        self.overflowed = False

    def reset(self) -> None:
        self.zeta[:] = 0.0
        self.overflowed = False

    @property
    def gain(self) -> np.ndarray:
        return nussbaum(self.zeta)

    def update(self, s: np.ndarray, tau0: np.ndarray) -> None:
        """zeta += dt sigma s tau0, clipped at the limit (which sets `overflowed`)."""
        with np.errstate(over="ignore", invalid="ignore"):
            zeta = self.zeta + self.dt_s * self.sigma * s * tau0
        bad = ~np.isfinite(zeta) | (np.abs(zeta) > self.zeta_limit)
        if np.any(bad):
            self.overflowed = True
            zeta = np.where(np.isfinite(zeta), zeta, self.zeta)
            zeta = np.clip(zeta, -self.zeta_limit, self.zeta_limit)
        self.zeta = zeta
