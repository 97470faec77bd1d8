"""Re-entry after a pause: how the controller takes the arms up again.

When states were missed or commands did not act (controller.py explains how that is
found), the arm is wherever the drives' safe action left it while the reference moved
on. Tracking the reference at once would be a saturated lunge; `ReentryBlend` instead
offsets the reference so that it starts at the measured state and merges into the
study's reference with bounded acceleration. Pure: no middleware.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: The rest-to-rest quintic's peak acceleration is this many times distance / T^2
#: (10 / sqrt(3)); an initial velocity v needs T of about this many times v / a_max.
QUINTIC_PEAK_ACCEL = 10.0 / math.sqrt(3.0)
QUINTIC_VELOCITY_FACTOR = 4.0
#: The blend's duration is lengthened at most this many times until its peak
#: acceleration, sampled at BLEND_SAMPLES points, is within BLEND_PEAK_SLACK of the bound.
BLEND_FIT_ROUNDS = 6
BLEND_SAMPLES = 64
BLEND_PEAK_SLACK = 0.02


@dataclass(frozen=True)
class ReentryConfig:
    """How the controller takes the arms up again after missed states or lost commands
    (the `reentry` block of the controller parameters)."""

    #: A forward step of the stamps up to this (s) is taken at once (with a resync when
    #: it is more than a period); a larger one, or any step back, once confirmed.
    max_jump_s: float = 1.0
    #: Peak acceleration of the re-entry blend (rad/s^2), and its shortest duration (s).
    blend_accel_rad_s2: float = 20.0
    min_blend_s: float = 0.2
    #: The reported effort may differ from the command expected to have acted by this
    #: much (N*m, plus the same fraction of its size) and still count as that command: a
    #: simulator reports it exactly; a drive with a noisy torque reading needs its noise.
    applied_tolerance_nm: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("max_jump_s", "blend_accel_rad_s2", "min_blend_s",
                     "applied_tolerance_nm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"reentry.{name} must be finite and > 0, got {value}")


class ReentryBlend:
    """An offset of the reference that starts at the measured state and fades to zero.

    d(t) = q(t0) - q_d(t0) + ..., a quintic in t - t0 with d, d' and d'' matching the
    measured state (the arm taken as not accelerating) at t0 and all three zero at
    t0 + T: the law tracks q_d + d, which joins the study's reference with continuous
    position, velocity and acceleration. T is the shortest time that keeps the blend's
    acceleration near `blend_accel_rad_s2` (never below `min_blend_s`).
    """

    def __init__(self, config: ReentryConfig) -> None:
        self.config = config
        self._t0_s: float | None = None
        self._duration_s = 0.0
        self._coef = np.zeros((6, 0))

    @property
    def active(self) -> bool:
        return self._t0_s is not None

    def start(self, t0_s: float, q: np.ndarray, dq: np.ndarray,
              reference: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        q_d, dq_d, ddq_d = reference
        d0, v0, a0 = q - q_d, dq - dq_d, -ddq_d
        cfg = self.config
        accel = cfg.blend_accel_rad_s2
        duration = max(cfg.min_blend_s,
                       math.sqrt(QUINTIC_PEAK_ACCEL * float(np.max(np.abs(d0))) / accel),
                       QUINTIC_VELOCITY_FACTOR * float(np.max(np.abs(v0))) / accel)
        # The start's acceleration (-ddq_d) cannot be shortened away: the bound is the
        # larger of the two. Lengthen T until the sampled peak keeps to it.
        bound = max(accel, float(np.max(np.abs(a0))))
        for _ in range(BLEND_FIT_ROUNDS):
            coef = _quintic(duration, d0, v0, a0)
            peak = float(np.max(np.abs(_second_derivative(coef, duration))))
            if peak <= bound * (1.0 + BLEND_PEAK_SLACK):
                break
            duration *= math.sqrt(peak / bound)
        self._coef = coef
        self._t0_s, self._duration_s = float(t0_s), duration

    @property
    def duration_s(self) -> float:
        return self._duration_s

    def apply(self, t_s: float, reference: tuple[np.ndarray, np.ndarray, np.ndarray]
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference the law tracks at t_s: the study's plus the blend's offset."""
        if self._t0_s is None:
            return reference
        tau = t_s - self._t0_s
        if tau >= self._duration_s:
            self._t0_s = None
            return reference
        tau = max(tau, 0.0)
        powers = tau ** np.arange(6)
        c = self._coef
        offset = powers @ c
        rate = np.arange(1, 6) * powers[:5] @ c[1:]
        accel = (np.arange(2, 6) * np.arange(1, 5)) * powers[:4] @ c[2:]
        q_d, dq_d, ddq_d = reference
        return q_d + offset, dq_d + rate, ddq_d + accel

    def stop(self) -> None:
        self._t0_s = None


def _quintic(duration_s: float, d0: np.ndarray, v0: np.ndarray, a0: np.ndarray) -> np.ndarray:
    """Coefficients (6 x n) of sum_k c_k tau^k with value, slope and curvature d0, v0, a0
    at tau = 0 and all three zero at tau = duration_s."""
    t = duration_s
    basis = np.array([
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
        [1.0, t, t**2, t**3, t**4, t**5],
        [0.0, 1.0, 2 * t, 3 * t**2, 4 * t**3, 5 * t**4],
        [0.0, 0.0, 2.0, 6 * t, 12 * t**2, 20 * t**3],
    ])
    zeros = np.zeros_like(d0)
    return np.linalg.solve(basis, np.vstack([d0, v0, a0, zeros, zeros, zeros]))


def _second_derivative(coef: np.ndarray, duration_s: float) -> np.ndarray:
    """The quintic's second derivative at BLEND_SAMPLES points over [0, duration_s]."""
    tau = np.linspace(0.0, duration_s, BLEND_SAMPLES)[:, None]
    k = np.arange(2, 6)
    return (k * (k - 1) * tau ** (k - 2)) @ coef[2:]
