"""Nussbaum-type gain N(zeta) = exp(zeta^2) cos(pi zeta / 2) and its adaptation.

The controller applies tau = N(zeta) tau0 per joint with zeta' = sigma s tau0. N
swings through both signs with growing amplitude, so some zeta always gives the
right control direction without knowing it. exp(zeta^2) overflows float64 for
|zeta| > 26.6: the gain is held at a limit and the overflow flagged instead.
"""

from __future__ import annotations

import numpy as np

#: Above this |zeta| the gain is declared overflowed instead of returning inf: exp(26^2)
#: ~ 1e293 is still finite. The one default of the controller parameter
#: `nussbaum_zeta_limit` (a controller file lists it only to change it).
ZETA_LIMIT = 26.0
#: The largest limit accepted: exp(zeta^2) overflows float64 beyond |zeta| = 26.6.
MAX_ZETA_LIMIT = 26.6


def nussbaum(zeta: np.ndarray) -> np.ndarray:
    """N(zeta) = exp(zeta^2) cos(pi zeta / 2); even in zeta, N(0) = 1."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.exp(zeta * zeta) * np.cos(0.5 * np.pi * zeta)


class NussbaumGain:
    """Per-joint zeta integrated by forward Euler at the control rate."""

    def __init__(self, nv: int, sigma: np.ndarray, dt_s: float,
                 zeta_limit: float = ZETA_LIMIT) -> None:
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
