"""Control-direction (and efficiency) estimation from the controller's own signals.

In `robust` direction mode the sliding-mode laws apply tau = sat(tau0 / b), with b the
estimate kept here of each joint's actuator gain (sign and efficiency). Once per
control period `DirectionEstimator.update` takes the new measurement and what the law
sent, measures the torque the plant received, r = M dq'/dt + C dq + G, and tests its
unexplained part: a step opens an event that decides between "a disturbance step" and
"a change of gain"; between events a slow least squares tracks |b|. b stays within
[min_gain, max_gain] in size and moves only on evidence. Only q, dq, the controller's
own commands and the nominal model are used: never Pi, the true masses or the true
disturbance. The theory, each rule's reason and what it bought are in
docs/direction-faults.md (the sensor-noise part in docs/sensors.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import linalg

DIRECTION_MODES = ("robust", "paper")


@dataclass(frozen=True)
class DirectionConfig:
    """Parameters of the robust estimator: the `direction` block of the controller
    parameters. The mode is the controller file's `direction_mode` (required there: it
    chooses the study's law); every other field has its one default here, and a
    controller file lists only the values it changes (docs/direction-faults.md has each
    rule's reason and what it bought).
    """

    #: robust: per-joint estimate b of the actuator gain (sign and efficiency) from the
    #: torque the measured motion implies, tau = sat(tau0 / b); at 100 Hz the literal law
    #: loses the arm after a reversal. paper: the literal Nussbaum law tau = N(zeta) tau0,
    #: zeta' = sigma s tau0.
    mode: str
    #: A sample opens an "event" when the unexplained torque jumps by more than step_nm
    #: (N*m) and by more than step_gate x |dtau|: above the ~0.3 N*m per-sample model
    #: noise and above what a +-50 % mass error explains.
    step_nm: float = 1.0
    step_gate: float = 0.5
    #: Per-sample noise floor (N*m) of the event test: measured p99 of the unexplained
    #: torque change in fault-free runs is 0.05-0.3 N*m.
    noise_nm: float = 0.3
    #: "Gain change" must fit the event this many times better than "disturbance step"
    #: (scale-independent hysteresis), and within event_samples samples.
    evidence_ratio: float = 4.0
    event_samples: float = 5.0
    #: Relative change of b acted on; smaller changes are left to the ESO.
    update_threshold: float = 0.2
    #: |b| is kept in [min_gain, max_gain]: the applied gain 1/b never exceeds 5.
    min_gain: float = 0.2
    max_gain: float = 2.0
    #: After a change of b, s decays at >= reaching_rate_s (1/s) on that arm for
    #: boost_time_s (s): the paper's K gives M_jj/K_j ~ 0.3 s, too slow for 0.6 s
    #: recovery; 20/s was best of 20 and 40 in the sweep (40 rings at 100 Hz).
    reaching_rate_s: float = 20.0
    boost_time_s: float = 0.3
    #: Slow magnitude tracking between events (sign kept): RLS memory (s) and ridge
    #: (N*m^2) towards "no change" so that weak excitation moves nothing.
    rls_time_s: float = 0.1
    ridge_nm2: float = 1.0
    #: Excitation probe: +-probe_nm (N*m) alternating each sample, added to tau0 on a
    #: joint whose s kept its sign for probe_after samples (eta sign(s) does not chatter
    #: there, so a weak actuator would be found only slowly). Moves the joint by ~0.02 deg.
    probe_nm: float = 0.5
    probe_after: float = 3.0
    #: A torque change of another joint of the arm counts as coupling_gate x |dtau_k| of
    #: noise in the event test and lowers that sample's weight in the slow tracking (mass
    #: errors make M_nom M_true^-1 non-diagonal: up to 0.16 between shoulder and elbow at
    #: mass x0.5); 0.12 delays simultaneous reversals.
    coupling_gate: float = 0.08
    #: While an undecided event looks like a reversal, |applied gain| <= caution_max_gain,
    #: and a joint whose gain 1/b exceeds caution_coast_gain (a weak actuator) coasts for
    #: that sample: pushing a restored weak actuator 1/|b| times too hard the wrong way is
    #: worse than no torque (coasting every joint instead costs the paper's p3 0.6 deg
    #: when the force is removed).
    caution_max_gain: float = 1.0
    caution_coast_gain: float = 1.5
    #: The slow tracking may change the sign of b (a small-torque joint no event sees)
    #: only with this much excitation (N*m^2, sum of dtau^2 in memory).
    flip_info_nm2: float = 5.0
    #: A sign change of b must lie flip_z standard errors (from the samples' noise and
    #: coupling variances) beyond 0.
    flip_z: float = 1.0
    #: Sensor noise (the description's `sensors` block: noise levels, encoder counts,
    #: differenced velocity) is Gaussian where the model's error is not: where it
    #: dominates a joint's measured torque, a sign change needs sensor_flip_z standard
    #: errors (and any change of b that much significance), and an event may take up to
    #: sensor_event_samples samples, each saying less (docs/sensors.md).
    sensor_flip_z: float = 3.0
    sensor_event_samples: float = 12.0
    #: The largest tool force (N) that must never read as a reversal. A first event
    #: sample whose unexplained torque exceeds what such a force could make at that joint
    #: (x (1 + mass_gate) for a +-50 % mass error, plus coupling) is decided at once; 0
    #: disables. mass_gate: the mass error's share of a torque change.
    max_wrench_n: float = 30.0
    mass_gate: float = 0.7
    #: A joint whose |s| (rad/s) exceeds this and grows opens an event even without a
    #: step: under sensor noise a reversal need not show as one step above the noise.
    runaway_s_rad_s: float = 1.0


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


class DirectionEstimator:
    """Per-joint actuator-gain estimate b, advanced once per control period by `update`;
    the law applies tau = sat(applied_gain tau0) (docs/direction-faults.md)."""

    def __init__(self, n_arms: int, n_joints: int, config: DirectionConfig, dt_s: float,
                 probe_hold_periods: int = 1,
                 velocity_change_autocovariance: np.ndarray | None = None,
                 velocity_difference: np.ndarray | None = None) -> None:
        if not 0.0 < config.min_gain < 1.0 <= config.max_gain:
            raise ValueError("need 0 < min_gain < 1 <= max_gain")
        self.n_arms = int(n_arms)
        self.n = int(n_joints)
        self.nv = self.n_arms * self.n
        self.config = config
        self.dt_s = float(dt_s)
        self.boost_periods = int(round(config.boost_time_s / self.dt_s))
        #: Periods each probe sign is held (see `probe_nm`).
        self.probe_hold = max(1, int(probe_hold_periods))
        #: Per joint: the velocity is differenced, so a step (of disturbance or gain)
        #: shows at half its size in the event's first sample (see `fit_event`).
        self._differenced = (np.zeros(self.nv, dtype=bool) if velocity_difference is None
                             else np.asarray(velocity_difference, dtype=bool))
        self.noise = SensorNoise(config, self.nv, velocity_change_autocovariance, self.dt_s)
        self.tracker = MagnitudeTracker(self.nv, float(np.exp(-self.dt_s / config.rls_time_s)))
        self.events = Events(self.nv, self.noise.most_event_samples)
        #: Per joint, the index of its arm: arm values to joints by cheap indexing.
        self._arm_of = np.repeat(np.arange(self.n_arms), self.n)
        #: Per joint, the other joints of its arm.
        self._neighbours = [[k for k in range(arm * self.n, (arm + 1) * self.n) if k != j]
                            for j, arm in enumerate(self._arm_of)]
        self._no_rate = np.zeros(self.nv)
        self.reset()

    def reset(self) -> None:
        nv = self.nv
        self.noise.reset()
        self.tracker.reset()
        self.events.reset()
        #: b, the estimated actuator gain (drive torque per N*m commanded).
        self.drive_gain = np.ones(nv)
        #: Periods since an event (or level) decision last set b.
        self.periods_since_decision = np.full(nv, self.boost_periods)
        #: Joints looking reversed in an undecided event: their gain is held.
        self.cautious = np.zeros(nv, dtype=bool)
        self.probe = ProbeState.initial(nv)
        #: The state `probe_nm` computed from `probe` for an s (its bytes): the next
        #: update, handed that s, moves on to it instead of computing it again.
        self._probe_next: tuple[ProbeState, bytes, ProbeState] | None = None
        # What this period changed, for the repair of the ESO's x3.
        self._opened_now = np.zeros(nv, dtype=bool)
        self._decided_now = np.zeros(nv, dtype=bool)
        self._tracked_change = np.zeros(nv)
        #: x3 when the latest event of each arm opened (still clean of the step).
        self._x3_before_step = np.zeros(nv)
        #: Inertia and command of the latest measured interval.
        self._interval: tuple[np.ndarray, np.ndarray] | None = None
        self._last_reading: Reading | None = None
        #: The previous sample: measured torque, command and unexplained torque (under b
        #: as it stood after that sample).
        self._last_sample: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        #: This period's largest tool-force torque per joint (computed when needed).
        self._tool_force_nm: np.ndarray | None = None
        self.estimate = self._estimate(None)

    def resync(self) -> None:
        """The law was not in control over the last interval (a pause, lost commands):
        no sample pairs a command with motion it did not cause. Open events close and
        the probe and runaway test forget s; b, its slow tracking and the time since
        the last decision stay."""
        self.events.reset()
        self.cautious[:] = False
        self.probe = ProbeState.initial(self.nv)
        self._probe_next = None
        self._interval = None
        self._last_reading = None
        self._last_sample = None

    def update(self, reading: Reading, sent: SentCommand | None = None,
               disturbance: np.ndarray | None = None) -> DirectionEstimate:
        """One control period: this period's reading, and what the law sent in the
        previous one (None in the first period). In this order:

        1. the previous period's s joins the probe's memory (the runaway test reads it);
        2. the torque the plant received over the interval between the previous reading
           and this one, r = M (dq[k+1] - dq[k]) / dt + C dq + G at the previous one,
           against the command sent (no sample in the first period);
        3. the sensor-noise levels at that interval's inertia;
        4. the sample: steps open events, the slow tracking, the events' tests, caution,
           the level test (`_take_sample`);
        5. the ESO's x3 `disturbance`, if handed in, repaired for what was decided.

        Returns the estimate for this period (also kept as `estimate`)."""
        self._opened_now[:] = False
        self._decided_now[:] = False
        self._tracked_change[:] = 0.0
        self._tool_force_nm = None
        self.periods_since_decision += 1
        if sent is not None and sent.s_rad_s is not None:
            self.probe = self._probe_after(sent.s_rad_s)
        last = self._last_reading
        if last is not None and sent is not None:
            command_nm = np.array(sent.command_nm, dtype=float)
            torque_nm = (last.inertia @ ((reading.dq_rad_s - last.dq_rad_s) / self.dt_s)
                         + last.bias_nm)
            self.noise.update(last.inertia)
            self._take_sample(torque_nm, command_nm, last.force_reach_m)
            self._interval = (last.inertia, command_nm)
        self._last_reading = Reading(reading.dq_rad_s.copy(), reading.inertia.copy(),
                                     reading.bias_nm.copy(), reading.force_reach_m)
        self.estimate = self._estimate(
            None if disturbance is None else self._repaired_disturbance(disturbance))
        return self.estimate

    def probe_nm(self, s_rad_s: np.ndarray) -> np.ndarray:
        """The excitation probe for this period's s (added to tau0; the state moves on
        only in the next `update`): +-probe_nm alternating on the joints whose s kept
        its sign for `probe_after` periods, where eta sign(s) does not chatter and so
        does not excite the estimate (e.g. a weak actuator whose command only ramps).
        At the Nyquist rate it moves the joint by ~probe_nm dt^2 / M_jj (0.02 deg). Each
        sign is held `probe_hold` periods (2 where velocity is differenced, whose change
        averages two commands and would cancel a Nyquist probe)."""
        state = self._probe_after(s_rad_s)
        return np.where(state.same_sign_periods >= self.config.probe_after,
                        state.probe_sign * self.config.probe_nm, 0.0)

    def _probe_after(self, s_rad_s: np.ndarray) -> ProbeState:
        """`probe` once s_rad_s is the latest s; computed once per period (the law asks
        for the probe of its s, and the next update moves the state on with that s)."""
        key = np.asarray(s_rad_s, dtype=float).tobytes()
        cached = self._probe_next
        if cached is not None and cached[0] is self.probe and cached[1] == key:
            return cached[2]
        state = self.probe.after(s_rad_s, self.probe_hold)
        self._probe_next = (self.probe, key, state)
        return state

    def _estimate(self, disturbance: np.ndarray | None) -> DirectionEstimate:
        rate = self._reaching_rate()
        return DirectionEstimate(self.drive_gain.copy(),
                                 applied_gain(self.drive_gain, self.cautious, self.config),
                                 self._no_rate.copy() if rate is None else rate, disturbance,
                                 boosted=rate is not None)

    def _reaching_rate(self) -> np.ndarray | None:
        """Per joint, reaching_rate_s on an arm shortly after a decision; None: none."""
        recent = self.periods_since_decision < self.boost_periods
        if not np.count_nonzero(recent):
            return None
        arm_recent = np.logical_or.reduce(recent.reshape(self.n_arms, self.n), axis=1)
        return np.where(arm_recent[self._arm_of], self.config.reaching_rate_s, 0.0)

    def _take_sample(self, torque_nm: np.ndarray, command_nm: np.ndarray,
                     reach: Callable[[], np.ndarray] | None) -> None:
        """One measured torque, against the command it answers: the steps of the
        estimate in their order (each may use what the ones before it decided)."""
        step_nm = self.noise.step_nm
        unexplained_nm = torque_nm - self.drive_gain * command_nm
        if self._last_sample is not None:
            last_torque, last_command, last_unexplained = self._last_sample
            change_nm = unexplained_nm - last_unexplained
            command_change_nm = command_nm - last_command
            command_jump_nm = np.abs(command_change_nm)
            idle = self.events.samples == 0
            step = self._steps(idle, change_nm, command_jump_nm, step_nm)
            stepped = np.count_nonzero(step) > 0
            if stepped:
                self.events.open(step, last_unexplained, last_torque)
            self._opened_now = step
            tracked = ((np.where(step, 0.0, change_nm), np.where(step, 0.0, command_change_nm))
                       if stepped else (change_nm, command_change_nm))
            self._track_magnitude(*tracked, self._tracking_weight(command_jump_nm), idle)
            if stepped or np.count_nonzero(idle) < self.nv:
                force_bound = (self._step_force_bound(change_nm, command_change_nm, step_nm,
                                                      reach)
                               if stepped else None)
                self._extend_events(np.flatnonzero(~idle | step), command_nm, unexplained_nm,
                                    torque_nm, force_bound)
            self._update_caution(step_nm)
            self._decide_by_level(unexplained_nm, command_nm, step_nm, reach)
        # The next sample's reference, under b as this one left it.
        self._last_sample = (torque_nm.copy(), command_nm,
                             torque_nm - self.drive_gain * command_nm)

    def _steps(self, idle: np.ndarray, change_nm: np.ndarray, command_jump_nm: np.ndarray,
               step_nm: np.ndarray) -> np.ndarray:
        """Joints without an open event whose unexplained torque jumped (beyond the noise
        and what the command's own change explains through a mass error), or that run
        away (|s| large and growing: under sensor noise a reversal need not show as one
        step above the noise)."""
        cfg = self.config
        jump = np.abs(change_nm)
        step = idle & (jump > step_nm) & (jump > cfg.step_gate * command_jump_nm)
        runaway = self.probe.growing & (self.probe.magnitude_rad_s > cfg.runaway_s_rad_s)
        return step | (idle & runaway)

    def _tracking_weight(self, command_change_nm: np.ndarray) -> np.ndarray:
        """Per joint, the slow tracking's weight of this sample: under a mass error
        M_nom M_true^-1 is not diagonal, so the other joints' torque changes leak into
        r_j; samples where they moved much count less (the event test models the leak
        itself, see `fit_event`)."""
        noise_var_nm2 = self.noise.tracking_var_nm2
        leak = (self._arm_sum(command_change_nm) - command_change_nm) * self.config.coupling_gate
        return noise_var_nm2 / (noise_var_nm2 + leak**2)

    def _track_magnitude(self, change_nm: np.ndarray, command_change_nm: np.ndarray,
                         weight: np.ndarray, idle: np.ndarray) -> None:
        """Slow magnitude tracking, sign kept (steps are left out): b moves on joints
        without an open event (`idle`) when the fitted change exceeds update_threshold |b|."""
        cfg = self.config
        self.tracker.add(change_nm, command_change_nm, weight)
        beta = self.tracker.slope(self.noise.ridge_nm2)
        b = self.drive_gain
        act = (np.abs(beta) > cfg.update_threshold * np.abs(b)) & idle
        if not np.count_nonzero(act):  # the usual period: nothing to change
            return
        # The fit says the sign changed (no event saw it, e.g. a joint with small
        # torques): act on it only with `flip_info_nm2` of excitation in memory and a
        # clear magnitude; never move b through 0 by clipping.
        implied = b + beta
        flip = np.sign(implied) != np.sign(b)
        sure = (self.tracker.excitation_nm2 >= cfg.flip_info_nm2) & (
            np.abs(implied) >= cfg.min_gain)
        act &= ~flip | sure
        if not np.count_nonzero(act):
            return
        new = np.clip(np.abs(implied), cfg.min_gain, cfg.max_gain) * np.where(
            flip, -np.sign(b), np.sign(b))
        self.tracker.rebase(act, new - b)
        # x3 has absorbed the old gain's error only long after an event's change.
        settled = (self.periods_since_decision >= self.boost_periods) | flip
        self._tracked_change = np.where(act & settled, new - b, 0.0)
        self.drive_gain = np.where(act, new, b)

    def _tool_force(self, reach: Callable[[], np.ndarray] | None) -> np.ndarray | None:
        """Per joint, the largest torque a tool force up to max_wrench_n makes at the
        state the measured interval began at (None: not known or not bounded)."""
        if reach is None or self.config.max_wrench_n <= 0.0:
            return None
        if self._tool_force_nm is None:
            self._tool_force_nm = self.config.max_wrench_n * np.asarray(reach(), dtype=float)
        return self._tool_force_nm

    def _step_force_bound(self, change_nm: np.ndarray, command_change_nm: np.ndarray,
                          step_nm: np.ndarray, reach: Callable[[], np.ndarray] | None
                          ) -> np.ndarray | None:
        """What a tool force up to max_wrench_n (its torque seen through a mass error: x
        (1 + mass_gate) on the joint, 2 coupling_gate from the others), the own mass
        error and the neighbours' coupling can add to e in one sample: a larger first
        event sample is no force, and is decided at once."""
        force = self._tool_force(reach)
        if force is None:
            return None
        cfg = self.config
        moved = np.abs(change_nm + self.drive_gain * command_change_nm)
        return ((1.0 + cfg.mass_gate) * force + step_nm
                + cfg.mass_gate * np.abs(command_change_nm)
                + 2.0 * cfg.coupling_gate * (self._arm_sum(moved + force) - moved - force))

    def _extend_events(self, joints: np.ndarray, command_nm: np.ndarray,
                       unexplained_nm: np.ndarray, torque_nm: np.ndarray,
                       force_bound: np.ndarray | None) -> None:
        """Add this sample to each open event and test it."""
        for j in joints:
            n = self.events.add(j, command_nm[j], unexplained_nm[j], torque_nm)
            if (n == 1 and force_bound is not None
                    and abs(self.events.excess_nm[j, 0]) > force_bound[j]):
                self._decide_at_once(j)
            else:
                self._decide(j)

    def _update_caution(self, step_nm: np.ndarray) -> None:
        """While an undecided event's latest sample says "reversed", either answer may
        be wrong: do not amplify (|gain| <= caution_max_gain), and let a joint with an
        amplifying gain (|1/b| > caution_coast_gain) coast. With opposite signs under
        the two hypotheses zero torque minimises the worst-case torque error, and a
        zero-torque sample separates them best (a gain change then leaves e ~ 0, a step
        keeps e = D); a restored weak actuator is no longer driven 1/|b| times too hard
        the wrong way. A healthy joint is not made to coast: at a force step (the
        paper's p3 removal) the lost compensation costs more than a reversal's sample."""
        self.cautious[:] = False
        if not np.count_nonzero(self.events.samples):  # the usual period: no open event
            return
        for j in np.flatnonzero(self.events.samples > 0):
            x, e = self.events.latest(j)
            if abs(e) > step_nm[j] and x != 0.0:
                implied = self.drive_gain[j] + e / x
                self.cautious[j] = (np.sign(implied) != np.sign(self.drive_gain[j])
                                    and abs(implied) >= self.config.min_gain)

    def _decide_by_level(self, unexplained_nm: np.ndarray, command_nm: np.ndarray,
                         step_nm: np.ndarray, reach: Callable[[], np.ndarray] | None) -> None:
        """A joint whose unexplained torque itself (not its change) exceeds everything a
        disturbance within the stated bounds could be - a tool force up to
        max_wrench_n, the mass error's share of the torques, the neighbours' coupling
        and the sensors' noise at sensor_flip_z - is driven with the wrong gain: switch
        it to the gain eps implies. This is what is left when a runaway under sensor
        noise (or a saturated command) shows no step the event test can use."""
        cfg = self.config
        size = np.abs(command_nm)
        own = cfg.mass_gate * size + step_nm
        candidates = np.abs(unexplained_nm) > own
        if not np.count_nonzero(candidates):
            return
        # Only a joint whose unexplained torque implies a gain of the other sign can
        # switch: test that (elementwise, the same arithmetic as the switch below) before
        # the tool's reach costs its Jacobians.
        with np.errstate(divide="ignore", invalid="ignore"):
            implied = self.drive_gain + unexplained_nm / np.where(size > 0.0, command_nm, 1.0)
        candidates &= ((size > 0.0) & (np.sign(implied) != np.sign(self.drive_gain))
                       & (np.abs(implied) >= cfg.min_gain))
        if not np.count_nonzero(candidates):
            return
        force = self._tool_force(reach)
        if force is None:
            return
        bound = ((1.0 + cfg.mass_gate) * force + own
                 + 2.0 * cfg.coupling_gate * (self._arm_sum(size + force) - size - force))
        if self.noise.torque_autocovariance_nm2 is not None:
            bound = bound + cfg.sensor_flip_z * np.sqrt(self.noise.torque_autocovariance_nm2[:, 0])
        for j in np.flatnonzero(candidates & (np.abs(unexplained_nm) > bound) & (size > 0.0)):
            implied = self.drive_gain[j] + unexplained_nm[j] / command_nm[j]
            if np.sign(implied) != np.sign(self.drive_gain[j]) and abs(implied) >= cfg.min_gain:
                self._switch(j, implied)

    def _arm_sum(self, v: np.ndarray) -> np.ndarray:
        """Per joint, the sum of v over the joints of its arm."""
        return np.add.reduce(v.reshape(self.n_arms, self.n), axis=1)[self._arm_of]

    def _decide_at_once(self, j: int) -> None:
        """A first event sample no tool force can explain: if it implies a gain of the
        other sign, switch to it now (else leave it to the usual test)."""
        x, e = self.events.command_nm[j, 0], self.events.excess_nm[j, 0]
        implied = self.drive_gain[j] + e / x if x != 0.0 else 0.0
        if np.sign(implied) == np.sign(self.drive_gain[j]) or abs(implied) < self.config.min_gain:
            return
        self._switch(j, implied)

    def _switch(self, j: int, new: float) -> None:
        """Set b_j by a decision: bounded, the slow tracking restarted, the event closed."""
        cfg = self.config
        self.drive_gain[j] = float(np.copysign(np.clip(abs(new), cfg.min_gain, cfg.max_gain), new))
        self.tracker.restart(j)
        self.periods_since_decision[j] = 0
        self._decided_now[j] = True
        self.events.close(j)

    def _decide(self, j: int) -> None:
        """Compare, over the event's samples, "a step in the disturbance" (e = D) with
        "a change of gain" (e = beta tau, and from 3 samples e = beta tau + D)."""
        cfg = self.config
        events = self.events
        n = events.samples[j]
        if n < 2:
            return
        fit = fit_event(events.command_nm[j, :n], events.excess_nm[j, :n],
                        events.torque_change_nm[j, :n][:, self._neighbours[j]], cfg,
                        self.noise.event_covariance(j, n), bool(self._differenced[j]))
        limit = self.noise.event_samples[j]
        if fit is None:  # no torque at all in the event: nothing to compare
            if n >= limit:
                events.close(j)
            return
        beta, se = fit.gain_change, fit.standard_error
        gained = fit.step_misfit - fit.misfit
        new = self.drive_gain[j] + beta
        # A fit near 0 on the old side (the fit is biased towards 0) may be a reversal
        # as well as a weakening: leave it to further samples or the slow tracking.
        weakened = abs(new) < cfg.min_gain and np.sign(new) == np.sign(self.drive_gain[j])
        # A sign change must be significant: the new gain `flip_z` standard errors
        # past 0 (a slope fitted across nearly equal torques is not evidence), and the
        # fit must beat "a step" by as much (a likelihood-ratio test at that level).
        z = self.noise.flip_z[j]
        unsure_flip = (np.sign(new) != np.sign(self.drive_gain[j])
                       and (abs(new) < z * se or gained < z * z))
        # Under sensor noise any change must be significant at its level, too.
        zc = self.noise.change_z[j]
        unsure_change = abs(beta) < zc * se or gained < zc * zc
        if (fit.step_misfit > cfg.evidence_ratio * fit.misfit + n
                and abs(beta) > cfg.update_threshold * abs(self.drive_gain[j])
                and not weakened and not unsure_flip and not unsure_change):
            self._switch(j, new)
        elif n >= limit:
            events.close(j)  # a disturbance step (or nothing decisive): keep b

    def _repaired_disturbance(self, x3: np.ndarray) -> np.ndarray:
        """x3 to use from now on. When a step is seen the ESO has not yet taken in its
        effect (it was last updated with the state before it): keep that x3, and return
        to it if the step turns out to be a change of b, since x3 has absorbed the old
        gain's torque error in between."""
        if not (np.count_nonzero(self._opened_now) or np.count_nonzero(self._decided_now)
                or np.count_nonzero(self._tracked_change)):
            return x3.copy()  # the usual period: nothing to keep, return to or move
        per_arm = (self.n_arms, self.n)
        opened = np.logical_or.reduce(self._opened_now.reshape(per_arm), axis=1)[self._arm_of]
        self._x3_before_step = np.where(opened, x3, self._x3_before_step)
        arm = np.logical_or.reduce(self._decided_now.reshape(per_arm), axis=1)[self._arm_of]
        x3 = np.where(arm, self._x3_before_step, x3)
        if np.count_nonzero(self._tracked_change) and self._interval is not None:
            # A slow change of b moves the torque error x3 had absorbed, M^-1 (b_new -
            # b_old) tau, into the drive model: the next command stays continuous
            # instead of jumping by b_old / b_new.
            m, tau = self._interval
            x3 = np.where(arm, x3, x3 - np.linalg.solve(m, self._tracked_change * tau))
        return x3
