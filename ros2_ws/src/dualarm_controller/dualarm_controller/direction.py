"""Control-direction estimation by hypothesis testing: a bank of one-step predictors.

The literal Nussbaum law integrates zeta' = sigma s tau0; at 100 Hz zeta overshoots
N's first negative lobe and N grows without bound (shared/spec/paper.md). This module
replaces that integrator, in the `robust` direction mode, by a finite set of
candidate models: per arm, every sign vector D in {+1, -1}^n of its joints. Each
candidate h predicts the next measured velocity from the commanded torque,

    dq[k+1] = dq[k] + dt (M^-1 (D_h tau[k] - C dq - G) + d_h[k]),

with its own disturbance estimate d_h (first-order filter on its innovation, so
every candidate is treated alike: a force onset or a mass error hits all of them
the same way). The mismatch torque M nu_h is averaged into a monitor mu_h with
exponential forgetting, and the arm switches to the best candidate only when the
current one is worse by a factor (scale-independent hysteresis) plus a floor.

Information used: q, dq, the controller's own saturated command and the nominal
model. Never Pi, the true masses or the true disturbance.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

DIRECTION_MODES = ("robust", "paper")


@dataclass(frozen=True)
class DirectionConfig:
    """Parameters of the direction estimator (config/controller.yaml explains each)."""

    mode: str = "robust"
    disturbance_bandwidth_rad_s: float = 30.0
    monitor_time_constant_s: float = 0.05
    switch_ratio: float = 2.0
    switch_floor_nm: float = 0.5
    min_dwell_s: float = 0.1


def sign_hypotheses(n: int) -> np.ndarray:
    """All 2^n sign vectors, (2^n, n), the all-positive (healthy) one first."""
    return np.array(list(itertools.product((1.0, -1.0), repeat=n)))


class DirectionEstimator:
    """Per-arm multi-model direction estimate; `gain` is the sign vector to apply."""

    def __init__(self, n_arms: int, n_joints: int, config: DirectionConfig, dt_s: float) -> None:
        if config.switch_ratio <= 1.0:
            raise ValueError("switch_ratio must be > 1 (it is the hysteresis)")
        self.n_arms = int(n_arms)
        self.n = int(n_joints)
        self.config = config
        self.dt_s = float(dt_s)
        self.hyps = sign_hypotheses(self.n)
        self.gamma = 1.0 - np.exp(-config.disturbance_bandwidth_rad_s * self.dt_s)
        self.rho = np.exp(-self.dt_s / config.monitor_time_constant_s)
        self.floor = config.switch_floor_nm**2
        self.dwell_steps = int(round(config.min_dwell_s / self.dt_s))
        self.reset()

    def reset(self) -> None:
        nh = len(self.hyps)
        self.current = np.zeros(self.n_arms, dtype=int)
        self.d_hat = np.zeros((self.n_arms, nh, self.n))
        self.mu = np.zeros((self.n_arms, nh))
        self.since_switch = np.full(self.n_arms, self.dwell_steps)
        self.switches = np.zeros(self.n_arms, dtype=int)
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._tau: np.ndarray | None = None
        self.last_correction = np.zeros(self.n_arms * self.n)

    @property
    def gain(self) -> np.ndarray:
        """The estimated direction sign per joint, stacked arm1-then-arm2."""
        return self.hyps[self.current].reshape(-1)

    def drive(self, tau: np.ndarray) -> np.ndarray:
        """The drive torque the current estimate predicts for the command `tau`."""
        return self.gain * tau

    def observe(self, dq: np.ndarray, m: np.ndarray, nle: np.ndarray) -> np.ndarray:
        """Take the newly measured velocity; returns, per joint, the change of the
        disturbance estimate implied by any switch (zero when nothing switched)."""
        correction = np.zeros(self.n_arms * self.n)
        if self._prev is not None and self._tau is not None:
            dq0, m0, nle0 = self._prev
            accel = (dq - dq0) / self.dt_s
            for a in range(self.n_arms):
                sl = slice(a * self.n, (a + 1) * self.n)
                correction[sl] = self._update_arm(a, accel[sl], m0[sl, sl], nle0[sl],
                                                  self._tau[sl])
        self._prev = (dq.copy(), m.copy(), nle.copy())
        self.last_correction = correction
        return correction

    def record(self, tau: np.ndarray) -> None:
        """The saturated command sent to the drives this period."""
        self._tau = np.array(tau, dtype=float)

    def _update_arm(self, a: int, accel: np.ndarray, m: np.ndarray, nle: np.ndarray,
                    tau: np.ndarray) -> np.ndarray:
        # Predicted accelerations of every candidate: (nh, n).
        drives = self.hyps * tau
        model = np.linalg.solve(m, (drives - nle).T).T
        nu = accel - model - self.d_hat[a]
        self.d_hat[a] += self.gamma * nu
        mismatch = nu @ m  # M nu (M symmetric): torque the candidate fails to explain
        self.mu[a] = self.rho * self.mu[a] + (1.0 - self.rho) * np.sum(mismatch**2, axis=1)
        self.since_switch[a] += 1
        cur = self.current[a]
        best = int(np.argmin(self.mu[a]))
        if (best != cur and self.since_switch[a] >= self.dwell_steps
                and self.mu[a, cur] > self.config.switch_ratio * self.mu[a, best] + self.floor):
            self.current[a] = best
            self.since_switch[a] = 0
            self.switches[a] += 1
            return self.d_hat[a, best] - self.d_hat[a, cur]
        return np.zeros(self.n)
