"""The estimator's evidence: slow tracking of |b| between events, the events a step
opens, and the fit that tells a disturbance step from a change of gain."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import linalg
from .config import DirectionConfig


class MagnitudeTracker:
    """Slow tracking of |b| between events: per joint, a weighted recursive least
    squares with forgetting of the change of the unexplained torque on the change of
    the command (so a constant or slowly varying disturbance carries no weight)."""

    def __init__(self, nv: int, forgetting: float) -> None:
        self.nv = int(nv)
        self.forgetting = float(forgetting)
        self.reset()

    def reset(self) -> None:
        #: Sum of weight x dtau^2 in memory (N*m^2): how much the command moved.
        self.excitation_nm2 = np.zeros(self.nv)
        #: Sum of weight x dtau x (change of unexplained torque) in memory (N*m^2).
        self.correlation_nm2 = np.zeros(self.nv)

    def add(self, unexplained_change_nm: np.ndarray, command_change_nm: np.ndarray,
            weight: np.ndarray) -> None:
        weighted = weight * command_change_nm
        self.excitation_nm2 = self.forgetting * self.excitation_nm2 + weighted * command_change_nm
        self.correlation_nm2 = (self.forgetting * self.correlation_nm2
                                + weighted * unexplained_change_nm)

    def slope(self, ridge_nm2: np.ndarray) -> np.ndarray:
        """The fitted change of b, with a ridge towards "no change"."""
        return self.correlation_nm2 / (self.excitation_nm2 + ridge_nm2)

    def rebase(self, joints: np.ndarray, gain_change: np.ndarray) -> None:
        """b moved by `gain_change` on `joints`: the memory now fits the new b."""
        self.correlation_nm2 = np.where(
            joints, self.correlation_nm2 - gain_change * self.excitation_nm2, self.correlation_nm2)

    def restart(self, joint: int) -> None:
        """Empty `joint`'s memory: a decision set its b."""
        self.excitation_nm2[joint] = self.correlation_nm2[joint] = 0.0


class Events:
    """Per joint, the event a step of its unexplained torque opened: the samples since
    (command tau, and e = the unexplained torque less its level before the step) and,
    per sample, every joint's measured torque change since the step (a neighbour's part
    leaks into e through the inertia coupling). A joint has at most one open event."""

    def __init__(self, nv: int, room: int) -> None:
        self.nv = int(nv)
        self.room = int(room)
        self.reset()

    def reset(self) -> None:
        nv, room = self.nv, self.room
        #: Samples taken by each joint's open event (0: none open).
        self.samples = np.zeros(nv, dtype=int)
        self.command_nm = np.zeros((nv, room))
        self.excess_nm = np.zeros((nv, room))
        self.torque_change_nm = np.zeros((nv, room, nv))
        #: The unexplained torque, and every joint's measured torque, before the step.
        self.level_nm = np.zeros(nv)
        self.torque_before_nm = np.zeros((nv, nv))

    def open(self, joints: np.ndarray, level_nm: np.ndarray, torque_nm: np.ndarray) -> None:
        self.level_nm = np.where(joints, level_nm, self.level_nm)
        self.torque_before_nm[joints] = torque_nm

    def add(self, joint: int, command_nm: float, unexplained_nm: float,
            torque_nm: np.ndarray) -> int:
        """One more sample of `joint`'s event; returns how many it now holds."""
        n = self.samples[joint]
        self.command_nm[joint, n] = command_nm
        self.excess_nm[joint, n] = unexplained_nm - self.level_nm[joint]
        self.torque_change_nm[joint, n] = torque_nm - self.torque_before_nm[joint]
        self.samples[joint] = n + 1
        return n + 1

    def close(self, joint: int) -> None:
        self.samples[joint] = 0

    def latest(self, joint: int) -> tuple[float, float]:
        """(tau, e) of the open event's latest sample."""
        n = self.samples[joint]
        return self.command_nm[joint, n - 1], self.excess_nm[joint, n - 1]


@dataclass(frozen=True)
class EventFit:
    """The best "gain change" fit of an event against "a disturbance step"."""

    gain_change: float     # beta: e = beta tau (+ D)
    misfit: float          # its weighted residual, in units of the noise
    standard_error: float  # of beta
    step_misfit: float     # the weighted residual of e = D


def fit_event(command_nm: np.ndarray, excess_nm: np.ndarray, neighbours_nm: np.ndarray,
              config: DirectionConfig, sensor_covariance: np.ndarray | None,
              free_first: bool) -> EventFit | None:
    """Generalised least squares of the event's e under "step" (e = D), "gain change"
    (e = beta tau) and, from 3 samples, both (e = beta tau + D); None when the event
    holds no torque at all (nothing to compare).

    Noise: noise_nm^2 per sample, the sensors' noise and the inertia coupling: the
    neighbours' measured torque changes since the step (`neighbours_nm`, U, one column
    per neighbour) leak into e with an unknown gain ~ N(0, coupling_gate^2), the same
    over the event, so the covariance is noise^2 I + coupling_gate^2 U U^T (+ sensors).
    Residuals are in units of the noise: a pure-noise fit leaves about one per sample.
    `free_first`: the velocity is differenced, so a step reaches the first sample at
    about half its size under either hypothesis; every model then gives that sample a
    free value of its own (an indicator column) and the test weighs the samples after
    (None too when they hold no torque)."""
    x, e = command_nm, excess_nm
    n = len(x)
    skip = int(free_first)
    # The samples compared must hold torque: with a free first sample, torque in it
    # alone (the law coasting since) leaves "gain change" undetermined.
    if (free_first and n < 3) or float(x[skip:] @ x[skip:]) <= 0.0:
        return None
    u = neighbours_nm
    cov = config.noise_nm**2 * np.eye(n) + config.coupling_gate**2 * (u @ u.T)
    if sensor_covariance is not None:
        cov = cov + sensor_covariance
    weight = linalg.inv(cov)
    first = np.zeros(n)
    first[0] = 1.0

    def fit(columns: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """(coefficients, weighted residual, normal matrix: its inverse is the
        coefficients' covariance, taken only where a standard error is read)."""
        if free_first:
            columns = np.column_stack([columns, first])
        weighted = columns.T @ weight
        normal = weighted @ columns
        coef = linalg.solve(normal, weighted @ e)
        res = e - columns @ coef
        return coef, float(res @ weight @ res), normal

    def standard_error(normal: np.ndarray) -> float:
        return float(np.sqrt(linalg.inv(normal)[0, 0]))

    ones = np.ones(n)
    _, step_misfit, _ = fit(ones[:, None])
    coef, misfit, normal = fit(x[:, None])
    beta, error = float(coef[0]), standard_error(normal)
    if n >= 3 + skip and float(np.ptp(x[skip:])) > 0.0:
        coef, with_step, normal = fit(np.column_stack([x, ones]))
        # The free constant must explain more than the noise floor, too.
        if with_step * config.evidence_ratio + n < misfit:
            beta, misfit, error = float(coef[0]), with_step, standard_error(normal)
    return EventFit(beta, misfit, error, step_misfit)
