"""What the sensors' noise does to the measured torque, and the test levels it sets."""

from __future__ import annotations

import numpy as np

from .config import DirectionConfig


def sensor_event_covariance(autocovariance_nm2: np.ndarray, n: int) -> np.ndarray:
    """Covariance of an event's n samples e_i = eps_i - eps_-1 from the sensors' noise,
    whose autocovariance at lags 0, 1, 2 is `autocovariance_nm2` (nothing beyond lag 2):
    every sample shares the baseline's noise, and neighbours share readings."""
    lags = np.zeros(n + 2)
    lags[:3] = autocovariance_nm2
    i = np.arange(n)
    return (lags[np.abs(i[:, None] - i[None, :])] - lags[i + 1][:, None]
            - lags[i + 1][None, :] + lags[0])


class SensorNoise:
    """What the sensors' noise does to the measured torque r = M dq'/dt + C dq + G, and
    the test levels that follow from it. All per joint, at the last measured inertia;
    with exact readings the model's noise alone counts (ratio 1, flip_z, no sensor term).
    """

    def __init__(self, config: DirectionConfig, nv: int,
                 velocity_change_autocovariance: np.ndarray | None, dt_s: float) -> None:
        self.config = config
        self.nv = int(nv)
        self.dt_s = float(dt_s)
        #: Per joint (rows), the autocovariance at lags 0, 1, 2 of the change of the
        #: measured velocity that the sensors add ((rad/s)^2; drives.DriveSpec); None:
        #: exact readings.
        self.velocity_autocovariance: np.ndarray | None = None
        if velocity_change_autocovariance is not None and np.any(velocity_change_autocovariance):
            self.velocity_autocovariance = np.asarray(velocity_change_autocovariance, dtype=float)
        #: Samples an event may take where the model's noise dominates, and at most.
        self.fewest_event_samples = max(2, int(config.event_samples))
        self.most_event_samples = max(self.fewest_event_samples, int(config.sensor_event_samples))
        self.reset()

    def reset(self) -> None:
        cfg = self.config
        #: The noise of the sample-to-sample change of the measured torque relative to
        #: `noise_nm`: the step test's thresholds, the slow tracking's noise and its
        #: ridge scale by it (`_scale_levels`).
        self.ratio = np.ones(self.nv)
        self._scale_levels()
        #: Per joint (rows), the autocovariance at lags 0, 1, 2 of the measured torque's
        #: sensor noise (N*m^2); None: exact readings.
        self.torque_autocovariance_nm2: np.ndarray | None = None
        #: The standard errors a sign change needs: flip_z where the model's noise
        #: dominates, towards sensor_flip_z as the sensors' (Gaussian) noise does; any
        #: other change of b needs the sensors' part of it (0 for exact readings).
        self.flip_z = np.full(self.nv, cfg.flip_z)
        self.change_z = np.zeros(self.nv)
        #: The samples an event may take: event_samples, towards sensor_event_samples
        #: as sensor noise dominates (each sample says less).
        self.event_samples = np.full(self.nv, self.fewest_event_samples)

    def update(self, inertia: np.ndarray) -> None:
        """The levels at the inertia M the measured torque was formed with."""
        if self.velocity_autocovariance is None:
            return
        cfg = self.config
        # Joints' sensor noises are independent: var(sum_k M_jk n_k) adds M_jk^2.
        acov = (inertia * inertia) @ self.velocity_autocovariance / self.dt_s**2
        self.torque_autocovariance_nm2 = acov
        change_var = 2.0 * (acov[:, 0] - acov[:, 1])
        self.ratio = np.sqrt(1.0 + change_var / cfg.noise_nm**2)
        self._scale_levels()
        share = 1.0 - 1.0 / self.ratio**2  # the sensors' share of the variance
        self.flip_z = cfg.flip_z + (cfg.sensor_flip_z - cfg.flip_z) * share
        self.change_z = cfg.sensor_flip_z * share
        self.event_samples = np.round(
            self.fewest_event_samples
            + (self.most_event_samples - self.fewest_event_samples) * share).astype(int)

    def _scale_levels(self) -> None:
        """The levels that scale by `ratio`, per joint, set once when it changes (for
        exact readings once for all) rather than at every use."""
        cfg = self.config
        #: A step of the unexplained torque (N*m): step_nm x ratio.
        self.step_nm = cfg.step_nm * self.ratio
        #: The slow tracking's noise variance (N*m^2): (noise_nm x ratio)^2.
        self.tracking_var_nm2 = (cfg.noise_nm * self.ratio) ** 2
        #: The slow tracking's ridge (N*m^2): ridge_nm2 x ratio^2.
        self.ridge_nm2 = cfg.ridge_nm2 * self.ratio**2

    def event_covariance(self, joint: int, n: int) -> np.ndarray | None:
        """The sensors' covariance of an event's n samples on `joint` (None: exact)."""
        if self.torque_autocovariance_nm2 is None:
            return None
        return sensor_event_covariance(self.torque_autocovariance_nm2[joint], n)
