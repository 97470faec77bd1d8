"""What one period hands the estimator and gets back: plain immutable records."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .config import DirectionConfig


class Reading(NamedTuple):
    """One period's measurement, with the nominal model evaluated at it."""

    dq_rad_s: np.ndarray
    inertia: np.ndarray   # M(q) (kg m^2)
    bias_nm: np.ndarray   # C(q, dq) dq + G(q)
    #: Per joint, the largest torque (N*m) a 1 N tool force makes at this state (the
    #: norm of the joint's column of the tool's linear Jacobian); called only in a
    #: period that needs it. None: unknown, so no decision rests on a force bound.
    force_reach_m: Callable[[], np.ndarray] | None = None


class SentCommand(NamedTuple):
    """What the law sent in the period before a reading."""

    #: The saturated command the change of the measured velocity since answers.
    command_nm: np.ndarray
    #: The sliding variable that command was computed for (None: no sliding surface,
    #: as in a toy test; the probe and the runaway test then keep what they had).
    s_rad_s: np.ndarray | None = None


class DirectionEstimate(NamedTuple):
    """What one period's update gives the law to apply in that period."""

    #: b: the estimated drive torque per N*m commanded (sign and efficiency).
    drive_gain: np.ndarray
    #: The gain multiplying tau0: 1 / b, held while an undecided event looks reversed.
    applied_gain: np.ndarray
    #: Minimum decay rate of s (1/s) per joint: reaching_rate_s on an arm shortly after
    #: a decision changed its b, else 0 (the law's own gain applies).
    reaching_rate_s: np.ndarray
    #: The ESO's x3 to use from now on (None when no x3 was handed in).
    disturbance: np.ndarray | None = None
    #: Some joint has a reaching rate (else reaching_rate_s is all zero).
    boosted: bool = False


def applied_gain(drive_gain: np.ndarray, cautious: np.ndarray,
                 config: DirectionConfig) -> np.ndarray:
    """1 / b; on a cautious joint at most caution_max_gain in size, and zero (the joint
    coasts) where 1 / b amplifies beyond caution_coast_gain (a weak actuator)."""
    g = 1.0 / drive_gain
    if not np.count_nonzero(cautious):
        return g
    held = np.where(np.abs(g) > config.caution_coast_gain, 0.0,
                    np.clip(g, -config.caution_max_gain, config.caution_max_gain))
    return np.where(cautious, held, g)


class ProbeState(NamedTuple):
    """What the excitation probe and the runaway test remember of s, per joint, and the
    probe's phase."""

    sign: np.ndarray               # of s in the latest period
    magnitude_rad_s: np.ndarray    # |s| in the latest period
    growing: np.ndarray            # |s| grew in the latest period
    same_sign_periods: np.ndarray  # periods s has kept its sign
    probe_sign: float = 1.0
    periods_held: int = 0          # of probe_sign

    @classmethod
    def initial(cls, nv: int) -> ProbeState:
        return cls(np.zeros(nv), np.zeros(nv), np.zeros(nv, dtype=bool), np.zeros(nv, dtype=int))

    def after(self, s_rad_s: np.ndarray, hold_periods: int) -> ProbeState:
        """The state once s_rad_s is the latest s; the probe sign turns every
        `hold_periods` periods."""
        sign = np.sign(s_rad_s)
        magnitude = np.abs(s_rad_s)
        held, probe_sign = self.periods_held + 1, self.probe_sign
        if held >= hold_periods:
            held, probe_sign = 0, -probe_sign
        return ProbeState(sign, magnitude, magnitude > self.magnitude_rad_s,
                          np.where(sign == self.sign, self.same_sign_periods + 1, 0),
                          probe_sign, held)
