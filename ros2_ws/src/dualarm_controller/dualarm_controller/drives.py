"""The controller's knowledge of its drives (timing and noise), and the commands in flight.

A real drive reports a position some periods old (measurement delay d), applies a
command some periods late (actuation delay a), and may report a velocity that is the
backward difference of its encoder position (half a period old, and its change spans
two periods of torque). These are datasheet facts of the drive, like the nominal
model's masses: the controller reads them from the description's `sensors` block
(dualarm_description/datasheet.py) - delays, velocity source, encoder resolution and the noise
levels a datasheet states - never its seed or noise realisation, and never the plant's
state. docs/sensors.md explains what each law does with them.

Timing at control period k (L = d + a):

- the state received describes the plant at k - d;
- the command sent now acts from k + a, so the L commands sent at k - L ... k - 1 are
  still "in flight": they move the plant between the measurement and the moment
  the new command lands (the prediction in `StatePredictor` integrates them);
- the measured motion from period k to k + 1 (position, or plant velocity) answers
  the command sent at k - L; a differenced velocity's change answers the mean of the
  commands sent at k - L - 1 and k - L.

Without a `sensors` block every delay is 0 and velocity is the plant's: then nothing
here changes what a law computes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualarm_description.datasheet import SensorConfig
from dualarm_msgs_util.config import ConfigError

from . import linalg


@dataclass(frozen=True)
class DriveSpec:
    """Delays (control periods), velocity source and noise of the drives, as the
    controller knows them. One delay for all joints: the prediction integrates the
    coupled arm dynamics over one horizon."""

    measurement_delay_periods: int = 0
    actuation_delay_periods: int = 0
    #: Per joint: the reported velocity is the backward difference of the position.
    velocity_difference: tuple[bool, ...] = ()
    #: Per joint, the standard deviation of the position reading (rad): the stated
    #: noise and the encoder's rounding (one count / sqrt(12)) together.
    position_noise_rad: tuple[float, ...] = ()
    #: Per joint, the stated noise added to the velocity reading (rad/s).
    velocity_noise_rad_s: tuple[float, ...] = ()

    @property
    def lag_periods(self) -> int:
        """L = d + a: periods from the measured state to the moment a new command acts."""
        return self.measurement_delay_periods + self.actuation_delay_periods

    @property
    def ideal(self) -> bool:
        """No delay and the plant's own velocity: the laws run as without a sensor model."""
        return self.lag_periods == 0 and not any(self.velocity_difference)

    @property
    def any_difference(self) -> bool:
        return any(self.velocity_difference)

    def velocity_change_autocovariance(self, dt_s: float) -> np.ndarray:
        """Per joint (rows), the autocovariance at lags 0, 1 and 2 ((rad/s)^2) of the
        change of the velocity reading from one period of dt_s to the next: the sensor
        noise the direction estimator's measured torque carries (direction/noise.py).

        A differenced velocity is v[k] = (p[k] - p[k-1]) / dt + u[k], with p the position
        reading's error and u the velocity noise, so its change is
        (p[k+1] - 2 p[k] + p[k-1]) / dt + u[k+1] - u[k]: weights 1, -2, 1 on p give
        6, -4, 1 times var(p) / dt^2, and u adds 2, -1, 0 times var(u). A plant velocity
        carries only u."""
        n = len(self.velocity_difference)
        p = (np.array(self.position_noise_rad or (0.0,) * n) / dt_s) ** 2
        p = np.where(self.velocity_difference, p, 0.0)
        u = np.array(self.velocity_noise_rad_s or (0.0,) * n) ** 2
        return np.column_stack([6.0 * p + 2.0 * u, -4.0 * p - u, p])


def drive_spec(sensors: SensorConfig | None, joint_names: list[str]) -> DriveSpec:
    """What a description's `sensors` block states of the drives (None: ideal). Joints
    with different delays are refused, naming the first that differs: the controller's
    prediction needs one horizon."""
    n = len(joint_names)
    if sensors is None:
        return DriveSpec(velocity_difference=(False,) * n, position_noise_rad=(0.0,) * n,
                         velocity_noise_rad_s=(0.0,) * n)
    specs = sensors.for_joints(list(joint_names))
    for name, spec in zip(joint_names, specs, strict=True):
        for field in ("measurement_delay_periods", "actuation_delay_periods"):
            if getattr(spec, field) != getattr(specs[0], field):
                raise ConfigError(
                    sensors.source, f"{sensors.field_prefix}.{name}.{field}",
                    f"{getattr(spec, field)} differs from {joint_names[0]}'s "
                    f"{getattr(specs[0], field)}: the controller compensates one delay "
                    "for all joints")
    def position_sigma(counts: int, noise_rad: float) -> float:
        rounding = 2.0 * np.pi / counts / np.sqrt(12.0) if counts else 0.0
        return float(np.hypot(noise_rad, rounding))

    return DriveSpec(
        specs[0].measurement_delay_periods, specs[0].actuation_delay_periods,
        tuple(s.velocity == "difference" for s in specs),
        tuple(position_sigma(s.encoder_counts_per_rev, s.position_noise_rad) for s in specs),
        tuple(float(s.velocity_noise_rad_s) for s in specs))


class CommandHistory:
    """The commands sent, newest first (zeros before the first: a drive that has
    received nothing applies nothing)."""

    def __init__(self, drives: DriveSpec, nv: int) -> None:
        self.drives = drives
        self.nv = int(nv)
        self._sent = np.zeros((drives.lag_periods + 2, self.nv))
        self._mean_pair = np.array(drives.velocity_difference, dtype=bool)
        self._any_mean_pair = bool(np.any(self._mean_pair))

    def reset(self) -> None:
        self._sent[:] = 0.0

    def fill(self, torque_nm: np.ndarray) -> None:
        """Every command remembered becomes `torque_nm`: after a pause, what the drives
        report they applied is the best account of what is in flight."""
        self._sent[:] = torque_nm

    def applied_last_period(self) -> np.ndarray:
        """Before this period's push: the command that acted over the period that ended
        now (in sim time, not at the delayed measurement), what a drive reports with the
        new state."""
        return self._sent[self.drives.actuation_delay_periods].copy()

    def push(self, torque_nm: np.ndarray) -> None:
        self._sent[1:] = self._sent[:-1]  # in place: numpy copies overlapping rows safely
        self._sent[0] = torque_nm

    def in_flight(self) -> np.ndarray:
        """Before this period's push: the L commands that act between the measured state
        and the new command, oldest first (L x nv)."""
        lag = self.drives.lag_periods
        return self._sent[lag - 1::-1].copy() if lag else self._sent[:0].copy()

    def before_flight(self) -> np.ndarray:
        """Before this period's push: the command that acted over the period ending at
        the measured state (what a differenced velocity lags behind)."""
        return self._sent[self.drives.lag_periods].copy()

    def moving_measurement(self) -> np.ndarray:
        """After this period's push: the command that moves the plant from this
        measurement to the next (the ESO's input)."""
        return self._sent[self.drives.lag_periods].copy()

    def paired_with_velocity_change(self) -> np.ndarray:
        """After this period's push: the torque the change of the measured velocity
        from this period to the next answers; a differenced velocity's change answers
        the mean of two consecutive commands."""
        lag = self.drives.lag_periods
        if not self._any_mean_pair:  # the usual case: one command, no blend to compute
            return self._sent[lag].copy()
        return np.where(self._mean_pair, 0.5 * (self._sent[lag] + self._sent[lag + 1]),
                        self._sent[lag])

    def acting_now(self) -> np.ndarray:
        """After this period's push: the command the drive applies this period."""
        return self._sent[self.drives.actuation_delay_periods].copy()


class StatePredictor:
    """The state at the moment a new command lands, from the delayed measurement and
    the commands in flight, through the nominal model:

        ddq_i = M^-1 (b tau_i - h),   h = C dq + G minus what the law's estimator
        explains (the ESO's M x3, SSMC-TDE's H_hat, nothing for SSMC),

    held over each period (constant acceleration, M and h at the measured state). A
    differenced velocity (the average over the period before the measurement) is first
    advanced by half a period of the command that acted then."""

    def __init__(self, drives: DriveSpec, dt_s: float) -> None:
        self.drives = drives
        self.dt_s = float(dt_s)
        self._half = np.array(drives.velocity_difference, dtype=bool)

    def predict(self, q_rad: np.ndarray, dq_rad_s: np.ndarray, m: np.ndarray,
                unexplained_nm: np.ndarray, drive_gain: np.ndarray,
                history: CommandHistory) -> tuple[np.ndarray, np.ndarray]:
        dt = self.dt_s
        flight = history.in_flight()
        torques = np.vstack([history.before_flight(), flight]) * drive_gain
        accel = linalg.solve(m, (torques - unexplained_nm).T).T
        q = np.array(q_rad, dtype=float)
        dq = np.where(self._half, dq_rad_s + 0.5 * dt * accel[0], dq_rad_s)
        for a in accel[1:]:
            q = q + dq * dt + 0.5 * a * dt * dt
            dq = dq + a * dt
        return q, dq

    def lead_reference(self, q_d: np.ndarray, dq_d: np.ndarray, ddq_d: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference at the moment the new command lands (a periods after the
        stamp), extrapolated from its value, rate and acceleration at the stamp."""
        lead = self.drives.actuation_delay_periods * self.dt_s
        if lead == 0.0:
            return q_d, dq_d, ddq_d
        return q_d + dq_d * lead + 0.5 * ddq_d * lead * lead, dq_d + ddq_d * lead, ddq_d
