"""Third-order extended state observer, one per joint, discretised exactly.

    x1' = x2 + 3 w0 (q - x1)
    x2' = x3 + 3 w0^2 (q - x1) + u,      u = M^-1 (tau_in - C q' - G)
    x3' = w0^3 (q - x1)

x3 estimates the acceleration the nominal model does not explain. Between samples
u is held (zero-order hold) and q moves along the measured velocity,
q(t_k + tau) = q_k + dq_k tau; the update x[k+1] = Ad x[k] + Bd [q_k; dq_k; u_k] is
then exact. Holding q itself instead biases x3 by about -0.22 dq (rad/s^2 per
rad/s) at w0 = 30 rad/s, 100 Hz; forward Euler at w0 dt = 1 is unstable outright.
"""

from __future__ import annotations

import numpy as np


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices)."""
    norm = np.linalg.norm(a, ord=np.inf)
    squarings = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0.5 else 0
    scaled = a / (2.0**squarings)
    result = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 20):
        term = term @ scaled / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def eso_matrices(omega0_rad_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad 3x3, Bd 3x3): Bd's columns act on q_k, dq_k and u_k over one sample."""
    w = float(omega0_rad_s)
    a = np.array([[-3 * w, 1.0, 0.0], [-3 * w**2, 0.0, 1.0], [-(w**3), 0.0, 0.0]])
    b_q = np.array([3 * w, 3 * w**2, w**3])
    b_u = np.array([0.0, 1.0, 0.0])
    # Augmented state (x, q, dq, u) with q' = dq and dq, u constant over the sample.
    aug = np.zeros((6, 6))
    aug[:3, :3] = a
    aug[:3, 3] = b_q
    aug[:3, 5] = b_u
    aug[3, 4] = 1.0
    phi = expm(aug * dt_s)
    return phi[:3, :3], phi[:3, 3:]


class ExtendedStateObserver:
    """x_hat (3 x nv): rows are position, velocity and lumped-disturbance estimates."""

    def __init__(self, nv: int, omega0_rad_s: float, dt_s: float) -> None:
        if not (omega0_rad_s > 0 and dt_s > 0):
            raise ValueError("omega0 and dt must be > 0")
        self.ad, self.bd = eso_matrices(omega0_rad_s, dt_s)
        # Bd's columns as (3, 1) arrays, sliced once rather than every sample.
        self._bd_q, self._bd_dq, self._bd_u = (self.bd[:, i:i + 1].copy() for i in range(3))
        self.x_hat = np.zeros((3, nv))

    def reset(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        self.x_hat = np.zeros_like(self.x_hat)
        self.x_hat[0] = q
        if dq is not None:
            self.x_hat[1] = dq

    def resync(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Position and velocity estimates restart from the measurement, x3 is kept: the
        observer missed periods (or was fed commands that did not act), so its x1 and
        x2 no longer describe the arm, while the disturbance it estimated still does."""
        self.x_hat[0] = q
        self.x_hat[1] = dq

    @property
    def disturbance(self) -> np.ndarray:
        """x3: estimated unexplained acceleration per joint (rad/s^2)."""
        return self.x_hat[2]

    def update(self, q: np.ndarray, dq: np.ndarray, u: np.ndarray) -> None:
        """Advance one sample from measured q (rad), dq (rad/s) and model input u (rad/s^2)."""
        self.x_hat = (self.ad @ self.x_hat + self._bd_q * q + self._bd_dq * dq
                      + self._bd_u * u)
