"""Control-direction (and efficiency) estimation from the controller's own signals.

The literal Nussbaum law integrates zeta' = sigma s tau0; at 100 Hz zeta overshoots
N's first negative lobe and N grows without bound (shared/spec/paper.md). In the
`robust` direction mode this module replaces that integrator by an estimate b_j of
each joint's actuator gain (Pi_j, sign and efficiency, times any mass error the joint
sees), and the law applies tau = sat(tau0 / b).

Per joint, in torque units (so the arm's inertia coupling drops out), the torque the
plant actually received over one period is measured as

    r[k] = M(q[k]) (dq[k+1] - dq[k]) / dt + C dq + G      ~  b tau[k] + w[k]

with w the unknown disturbance (friction, external force, mass error). A jump of
the unexplained torque eps = r - b tau opens an *event* on that joint (the ESO's x3,
not yet affected, is kept). Over the event's next samples "a disturbance step"
(e = D) is compared with "a change of gain" (e = beta tau, from 3 samples also
e = beta tau + D): a force onset fits the first (the plant keeps obeying the torque
changes that follow), a reversal the second. b changes only when the second fits
`evidence_ratio` times better plus a noise floor; then x3 returns to the kept value
and the arm's reaching gain is raised for a while. Between events a slow recursive
least squares on the differences dr, dtau tracks |b| (its sign only on ample
excitation, see below), so a constant or slowly varying w carries no weight,
whatever its size.

When s of a joint keeps its sign (no chattering, e.g. a weak actuator whose command
only ramps) a small alternating probe keeps the tracking excited; a change of b by
the tracking moves the torque error x3 had absorbed into the drive model (bumpless);
the tracking flips the sign only with ample excitation. Under mass errors the
other joints' torque changes leak into r_j (inertia coupling): the event test fits
them as a correlated noise term of bounded size, the tracking gives such samples
less weight, and a sign change of b must be significant under that noise. While an
undecided event looks like a reversal the applied gain is capped, and a weak
actuator's joint coasts. A first event sample larger than any tool force up to
`max_wrench_n` could make at that joint (the nominal tool Jacobian gives the reach)
is decided at once.

b only ever takes values in [-max_gain, -min_gain] u [min_gain, max_gain] and
changes only on evidence of a relative change above `update_threshold`: nothing
integrates without bound. Information used: q, dq, the controller's own saturated
command and the nominal model - never Pi, the true masses or the true disturbance.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

DIRECTION_MODES = ("robust", "paper")


@dataclass(frozen=True)
class DirectionConfig:
    """Parameters of the robust estimator (config/controller.yaml explains each)."""

    mode: str = "robust"
    step_nm: float = 1.0
    step_gate: float = 0.5
    noise_nm: float = 0.3
    evidence_ratio: float = 4.0
    event_samples: float = 5.0
    update_threshold: float = 0.2
    min_gain: float = 0.2
    max_gain: float = 2.0
    reaching_rate_s: float = 20.0
    boost_time_s: float = 0.3
    rls_time_s: float = 0.1
    ridge_nm2: float = 1.0
    probe_nm: float = 0.5
    probe_after: float = 3.0
    coupling_gate: float = 0.08
    caution_max_gain: float = 1.0
    caution_coast_gain: float = 1.5
    flip_info_nm2: float = 5.0
    flip_z: float = 1.0
    sensor_flip_z: float = 3.0
    sensor_event_samples: float = 12.0
    max_wrench_n: float = 30.0
    mass_gate: float = 0.7
    runaway_s_rad_s: float = 1.0


class DirectionEstimator:
    """Per-joint actuator-gain estimate b; `gain` = 1 / b is what the law applies."""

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
        self.boost_steps = int(round(config.boost_time_s / self.dt_s))
        self.max_event = max(2, int(config.event_samples))
        #: Room for the longest event: sensor noise lengthens them (`event_limit`).
        self._event_room = max(self.max_event, int(config.sensor_event_samples))
        self.forget = float(np.exp(-self.dt_s / config.rls_time_s))
        #: Periods each probe sign is held (see `excitation`).
        self.probe_hold = max(1, int(probe_hold_periods))
        #: Per joint (rows), the autocovariance at lags 0, 1, 2 of the change of the
        #: measured velocity that the sensors add ((rad/s)^2; drives.DriveSpec); None:
        #: exact readings.
        self._dv_acov: np.ndarray | None = None
        #: Per joint: the velocity is differenced, so a step (of disturbance or gain)
        #: shows at half its size in the event's first sample (see `_fit`).
        self._transition = (np.zeros(self.nv, dtype=bool) if velocity_difference is None
                            else np.asarray(velocity_difference, dtype=bool))
        if velocity_change_autocovariance is not None and np.any(velocity_change_autocovariance):
            self._dv_acov = np.asarray(velocity_change_autocovariance, dtype=float)
        #: Per joint, the index of its arm: arm values to joints by cheap indexing.
        self._arm_of = np.repeat(np.arange(self.n_arms), self.n)
        self._no_rate = np.zeros(self.nv)
        self.reset()

    def reset(self) -> None:
        nv = self.nv
        self.b = np.ones(nv)
        self.since_change = np.full(nv, self.boost_steps)
        self.switches = np.zeros(nv, dtype=int)
        self.changed = np.zeros(nv, dtype=bool)
        self.opened = np.zeros(nv, dtype=bool)
        self.caution = np.zeros(nv, dtype=bool)
        # Open events: per joint the samples (tau, level innovation e) since a step.
        self.event_len = np.zeros(nv, dtype=int)
        self.event_tau = np.zeros((nv, self._event_room))
        self.event_e = np.zeros((nv, self._event_room))
        # Per event sample, every joint's measured torque change since the event's
        # baseline: the neighbours' part leaks into e through the inertia coupling.
        self.event_u = np.zeros((nv, self._event_room, nv))
        self.event_r0 = np.zeros((nv, nv))
        self._r_prev: np.ndarray | None = None
        self.baseline = np.zeros(nv)
        self.sxx = np.zeros(nv)
        self.sxz = np.zeros(nv)
        self._x3_at_event = np.zeros(nv)
        self.tracked = np.zeros(nv)  # change of b by the slow tracking this period
        self._m_tau: tuple[np.ndarray, np.ndarray] | None = None
        self._s_sign = np.zeros(nv)
        self._abs_s = np.zeros(nv)
        self._s_rising = np.zeros(nv, dtype=bool)
        self._same_sign = np.zeros(nv, dtype=int)
        self._parity = 1.0
        self._probe_count = 0
        #: Per joint, the noise of the sample-to-sample change of the measured torque
        #: relative to `noise_nm` (1 for exact readings): the step test's thresholds,
        #: the slow tracking's noise and its ridge scale by it.
        self.noise_ratio = np.ones(nv)
        #: Per joint (rows), the autocovariance at lags 0, 1, 2 of the measured torque's
        #: sensor noise (N*m^2), at the last measured inertia; None: exact readings.
        self._sensor_acov_nm2: np.ndarray | None = None
        #: Per joint, the standard errors a sign change needs: flip_z where the model's
        #: noise dominates, towards sensor_flip_z as the sensors' (Gaussian) noise does;
        #: any other change of b needs the sensors' part of it (0 for exact readings).
        self.flip_z = np.full(nv, self.config.flip_z)
        self.change_z = np.zeros(nv)
        #: Per joint, the samples an event may take: event_samples, towards
        #: sensor_event_samples as sensor noise dominates (each sample says less).
        self.event_limit = np.full(nv, self.max_event)
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._reach: Callable[[], np.ndarray] | None = None
        self._tau: np.ndarray | None = None
        self._eps_prev: np.ndarray | None = None
        self._tau_prev: np.ndarray | None = None

    @property
    def gain(self) -> np.ndarray:
        """The gain multiplying tau0: the inverse of the estimated actuator gain. While
        a joint is in caution (see `_update`) |gain| <= caution_max_gain, and a joint
        whose gain amplifies beyond caution_coast_gain (a weak actuator) coasts."""
        g = 1.0 / self.b
        if not np.count_nonzero(self.caution):
            return g
        cfg = self.config
        held = np.where(np.abs(g) > cfg.caution_coast_gain, 0.0,
                        np.clip(g, -cfg.caution_max_gain, cfg.caution_max_gain))
        return np.where(self.caution, held, g)

    @property
    def reaching_rate(self) -> np.ndarray:
        """Minimum s-decay rate (1/s) per joint: `reaching_rate_s` on every joint of an
        arm shortly after its b changed, else 0 (the law's own K applies)."""
        recent = self.since_change < self.boost_steps
        if not np.count_nonzero(recent):
            return self._no_rate.copy()
        arm_recent = np.logical_or.reduce(recent.reshape(self.n_arms, self.n), axis=1)
        return np.where(arm_recent[self._arm_of], self.config.reaching_rate_s, 0.0)

    def excitation(self, s: np.ndarray) -> np.ndarray:
        """A +-probe_nm torque alternating every sample (added to tau0) on the joints
        whose s kept its sign for `probe_after` samples. Normally eta sign(s) chatters
        and excites the estimate of b; while a joint lags steadily (e.g. a weak actuator
        whose command only ramps) it does not, and b would be found only slowly. At the
        Nyquist rate the probe moves the joint by ~probe_nm dt^2 / M_jj (0.02 deg). Each
        sign is held `probe_hold` samples (2 where velocity is differenced, whose change
        averages two commands and would cancel a Nyquist probe)."""
        sign = np.sign(s)
        abs_s = np.abs(s)
        self._s_rising = abs_s > self._abs_s
        self._abs_s = abs_s
        self._same_sign = np.where(sign == self._s_sign, self._same_sign + 1, 0)
        self._s_sign = sign
        self._probe_count += 1
        if self._probe_count >= self.probe_hold:
            self._probe_count = 0
            self._parity = -self._parity
        on = self._same_sign >= self.config.probe_after
        return np.where(on, self._parity * self.config.probe_nm, 0.0)

    def drive(self, tau: np.ndarray) -> np.ndarray:
        """The drive torque the estimate predicts for the command `tau`."""
        return self.b * tau

    def record(self, tau: np.ndarray) -> None:
        """The saturated command sent to the drives this period."""
        self._tau = np.array(tau, dtype=float)

    def observe(self, dq: np.ndarray, m: np.ndarray, nle: np.ndarray,
                reach_m: Callable[[], np.ndarray] | None = None) -> None:
        """Take the newly measured velocity (and M, C dq + G at it) and update b.
        `reach_m` gives, per joint at this state, the torque (N*m) a 1 N tool force can
        make at most (norm of the joint's column of the tool's linear Jacobian); it is
        called only in a period where an event opens."""
        self.changed[:] = False
        self.opened[:] = False
        self.tracked[:] = 0.0
        self.since_change += 1
        if self._prev is not None and self._tau is not None:
            dq0, m0, nle0 = self._prev
            r = m0 @ ((dq - dq0) / self.dt_s) + nle0  # torque the plant really got
            if self._dv_acov is not None:
                # Joints' sensor noises are independent: var(sum_k M_jk n_k) adds M_jk^2.
                acov = (m0 * m0) @ self._dv_acov / self.dt_s**2
                self._sensor_acov_nm2 = acov
                change_var = 2.0 * (acov[:, 0] - acov[:, 1])
                self.noise_ratio = np.sqrt(1.0 + change_var / self.config.noise_nm**2)
                share = 1.0 - 1.0 / self.noise_ratio**2  # the sensors' share of the variance
                self.flip_z = (self.config.flip_z
                               + (self.config.sensor_flip_z - self.config.flip_z) * share)
                self.change_z = self.config.sensor_flip_z * share
                self.event_limit = np.round(
                    self.max_event + (self._event_room - self.max_event) * share).astype(int)
            self._update(r, self._tau, self._reach)
            self._m_tau = (m0, self._tau)
        self._prev = (dq.copy(), m.copy(), nle.copy())
        self._reach = reach_m

    def _update(self, r: np.ndarray, tau: np.ndarray,
                reach: Callable[[], np.ndarray] | None) -> None:
        cfg = self.config
        noise_nm = cfg.noise_nm * self.noise_ratio
        step_nm = cfg.step_nm * self.noise_ratio
        eps = r - self.b * tau  # unexplained torque under the current estimate
        if self._eps_prev is not None and self._tau_prev is not None:
            z = eps - self._eps_prev
            dtau = tau - self._tau_prev
            abs_z, abs_dtau = np.abs(z), np.abs(dtau)
            idle = self.event_len == 0
            step = idle & (abs_z > step_nm) & (abs_z > cfg.step_gate * abs_dtau)
            # A joint running away (|s| large and growing) opens an event too: a
            # reversal under sensor noise need not show as one step above the noise.
            step |= idle & self._s_rising & (self._abs_s > cfg.runaway_s_rad_s)
            # Most periods no event is open and none opens: skip the event bookkeeping
            # (its every line would leave the state as it is).
            quiet = not (np.count_nonzero(step) or np.count_nonzero(self.event_len))
            if not quiet:
                self.baseline = np.where(step, self._eps_prev, self.baseline)
                self.event_r0[step] = self._r_prev
            self.opened = step
            # Under a mass error M_nom M_true^-1 is not diagonal: a torque change of
            # another joint of the arm leaks into r_j. The slow tracking discounts such
            # samples (the event test models the leak itself, see _fit).
            leak = (self._arm_sum(abs_dtau) - abs_dtau) * cfg.coupling_gate
            var = noise_nm**2 + leak**2
            if quiet:
                self._track(z, dtau, noise_nm**2 / var)
            else:
                self._track(np.where(step, 0.0, z), np.where(step, 0.0, dtau),
                            noise_nm**2 / var)
            if quiet:
                self.caution[:] = False
                self._decide_by_level(eps, tau, reach)
                self._end_update(r, tau)
                return
            active = ~idle | step
            if reach is not None and cfg.max_wrench_n > 0.0 and np.any(step):
                # What a tool force up to max_wrench_n (its torque seen through a mass
                # error: x (1 + mass_gate) on the joint, 2 coupling_gate from the
                # others), the own mass error and the neighbours' coupling can add to
                # e in one sample: a larger step is no force, decide it now.
                moved = np.abs(z + self.b * dtau)
                force = cfg.max_wrench_n * np.asarray(reach(), dtype=float)
                force_bound = ((1.0 + cfg.mass_gate) * force + step_nm
                               + cfg.mass_gate * np.abs(dtau)
                               + 2.0 * cfg.coupling_gate * (self._arm_sum(moved + force)
                                                            - moved - force))
            else:
                force_bound = np.full(self.nv, np.inf)
            for j in np.flatnonzero(active):
                n = self.event_len[j]
                self.event_tau[j, n] = tau[j]
                self.event_e[j, n] = eps[j] - self.baseline[j]
                self.event_u[j, n] = r - self.event_r0[j]
                self.event_len[j] = n + 1
                if n == 0 and abs(self.event_e[j, 0]) > force_bound[j]:
                    self._decide_at_once(j)
                else:
                    self._decide(j)
            # While an undecided event's latest sample says "reversed", either answer
            # may be wrong: do not amplify (|gain| <= caution_max_gain), and let a
            # joint with an amplifying gain (|1/b| > caution_coast_gain) coast. With
            # opposite signs under the two hypotheses zero torque minimises the
            # worst-case torque error, and a zero-torque sample separates them best
            # (a gain change then leaves e ~ 0, a step keeps e = D); a restored weak
            # actuator is no longer driven 1/|b| times too hard the wrong way. A
            # healthy joint is not made to coast: at a force step (the paper's p3
            # removal) the lost compensation costs more than a reversal's one sample.
            self.caution[:] = False
            for j in np.flatnonzero(self.event_len > 0):
                n = self.event_len[j]
                x, e = self.event_tau[j, n - 1], self.event_e[j, n - 1]
                if abs(e) > step_nm[j] and x != 0.0:
                    implied = self.b[j] + e / x
                    self.caution[j] = (np.sign(implied) != np.sign(self.b[j])
                                       and abs(implied) >= cfg.min_gain)
            self._decide_by_level(eps, tau, reach)
        self._end_update(r, tau)

    def _decide_by_level(self, eps: np.ndarray, tau: np.ndarray,
                         reach: Callable[[], np.ndarray] | None) -> None:
        """A joint whose unexplained torque itself (not its change) exceeds everything a
        disturbance within the stated bounds could be - a tool force up to
        max_wrench_n, the mass error's share of the torques, the neighbours' coupling
        and the sensors' noise at sensor_flip_z - is driven with the wrong gain: switch
        it to the gain eps implies. This is what is left when a runaway under sensor
        noise (or a saturated command) shows no step the event test can use."""
        cfg = self.config
        abs_tau = np.abs(tau)
        own = cfg.mass_gate * abs_tau + cfg.step_nm * self.noise_ratio
        candidates = np.abs(eps) > own
        if not np.count_nonzero(candidates) or reach is None or cfg.max_wrench_n <= 0.0:
            return
        force = cfg.max_wrench_n * np.asarray(reach(), dtype=float)
        bound = ((1.0 + cfg.mass_gate) * force + own
                 + 2.0 * cfg.coupling_gate * (self._arm_sum(abs_tau + force) - abs_tau - force))
        if self._sensor_acov_nm2 is not None:
            bound = bound + cfg.sensor_flip_z * np.sqrt(self._sensor_acov_nm2[:, 0])
        for j in np.flatnonzero(candidates & (np.abs(eps) > bound) & (abs_tau > 0.0)):
            implied = self.b[j] + eps[j] / tau[j]
            if np.sign(implied) != np.sign(self.b[j]) and abs(implied) >= cfg.min_gain:
                self._switch(j, implied)

    def _end_update(self, r: np.ndarray, tau: np.ndarray) -> None:
        """Keep this sample's unexplained torque (under the possibly updated b), command and
        measured torque for the next."""
        self._eps_prev = r - self.b * tau
        self._tau_prev = tau
        self._r_prev = r.copy()

    def _track(self, z: np.ndarray, dtau: np.ndarray, weight: np.ndarray) -> None:
        """Slow magnitude tracking, sign kept: weighted recursive least squares of z
        on dtau with forgetting and a ridge towards "no change" (steps are left out;
        `weight` discounts samples where a neighbour's torque change leaks in)."""
        cfg = self.config
        weighted = weight * dtau
        self.sxx = self.forget * self.sxx + weighted * dtau
        self.sxz = self.forget * self.sxz + weighted * z
        beta = self.sxz / (self.sxx + cfg.ridge_nm2 * self.noise_ratio**2)
        act = (np.abs(beta) > cfg.update_threshold * np.abs(self.b)) & (self.event_len == 0)
        if not np.count_nonzero(act):  # the usual period: nothing to change
            return
        # The fit says the sign changed (no event saw it, e.g. a joint with small
        # torques): act on it only with `flip_info_nm2` of excitation in memory and a
        # clear magnitude; never move b through 0 by clipping.
        implied = self.b + beta
        flip = np.sign(implied) != np.sign(self.b)
        sure = (self.sxx >= cfg.flip_info_nm2) & (np.abs(implied) >= cfg.min_gain)
        act &= ~flip | sure
        if not np.count_nonzero(act):
            return
        new = np.clip(np.abs(implied), cfg.min_gain, cfg.max_gain) * np.where(
            flip, -np.sign(self.b), np.sign(self.b))
        self.sxz = np.where(act, self.sxz - (new - self.b) * self.sxx, self.sxz)
        self.switches += act & flip
        # x3 has absorbed the old gain's error only long after an event's change.
        settled = (self.since_change >= self.boost_steps) | flip
        self.tracked = np.where(act & settled, new - self.b, 0.0)
        self.b = np.where(act, new, self.b)

    def _arm_sum(self, v: np.ndarray) -> np.ndarray:
        """Per joint, the sum of v over the joints of its arm."""
        return np.add.reduce(v.reshape(self.n_arms, self.n), axis=1)[self._arm_of]

    def _decide_at_once(self, j: int) -> None:
        """A first event sample no tool force can explain: if it implies a gain of the
        other sign, switch to it now (else leave it to the usual test)."""
        cfg = self.config
        x, e = self.event_tau[j, 0], self.event_e[j, 0]
        implied = self.b[j] + e / x if x != 0.0 else 0.0
        if np.sign(implied) == np.sign(self.b[j]) or abs(implied) < cfg.min_gain:
            return
        self._switch(j, implied)

    def _switch(self, j: int, new: float) -> None:
        cfg = self.config
        new = float(np.copysign(np.clip(abs(new), cfg.min_gain, cfg.max_gain), new))
        self.switches[j] += int(np.sign(new) != np.sign(self.b[j]))
        self.b[j] = new
        self.sxx[j] = self.sxz[j] = 0.0
        self.since_change[j] = 0
        self.changed[j] = True
        self.event_len[j] = 0

    def _decide(self, j: int) -> None:
        """Compare, over the event's samples, "a step in the disturbance" (e = D) with
        "a change of gain" (e = beta tau, and from 3 samples e = beta tau + D)."""
        cfg = self.config
        n = self.event_len[j]
        x, e = self.event_tau[j, :n], self.event_e[j, :n]
        if n < 2:
            return
        fit = self._fit(j, x, e)
        if fit is None:  # no torque at all in the event: nothing to compare
            if n >= self.event_limit[j]:
                self.event_len[j] = 0
            return
        best_beta, best_ssr, best_se, ssr0 = fit
        new = self.b[j] + best_beta
        # A fit near 0 on the old side (the fit is biased towards 0) may be a reversal
        # as well as a weakening: leave it to further samples or the slow tracking.
        weakened = abs(new) < cfg.min_gain and np.sign(new) == np.sign(self.b[j])
        # A sign change must be significant: the new gain `flip_z` standard errors
        # past 0 (a slope fitted across nearly equal torques is not evidence), and the
        # fit must beat "a step" by as much (a likelihood-ratio test at that level).
        z = self.flip_z[j]
        unsure_flip = (np.sign(new) != np.sign(self.b[j])
                       and (abs(new) < z * best_se or ssr0 - best_ssr < z * z))
        # Under sensor noise any change must be significant at its level, too.
        zc = self.change_z[j]
        unsure_change = abs(best_beta) < zc * best_se or ssr0 - best_ssr < zc * zc
        if (ssr0 > cfg.evidence_ratio * best_ssr + n
                and abs(best_beta) > cfg.update_threshold * abs(self.b[j])
                and not weakened and not unsure_flip and not unsure_change):
            # The fit is biased towards 0 by the inertia error the arm's own
            # acceleration adds: keep its sign, bound its size.
            self._switch(j, new)
        elif n >= self.event_limit[j]:
            self.event_len[j] = 0  # a disturbance step (or nothing decisive): keep b

    def _fit(self, j: int, x: np.ndarray, e: np.ndarray
             ) -> tuple[float, float, float, float] | None:
        """Generalised least squares of the event's e under "step" (e = D), "gain
        change" (e = beta tau) and, from 3 samples, both (e = beta tau + D).

        Noise: noise_nm^2 per sample, the sensors' noise (`_sensor_covariance`) and the
        inertia coupling. Under mass errors
        M_nom M_true^-1 is not diagonal, so the change of every other joint's measured
        torque since the event's baseline (U, one column per neighbour) leaks into e
        with an unknown gain ~ N(0, coupling_gate^2), the same over the event: the
        covariance is noise^2 I + coupling_gate^2 U U^T. Returns (beta, its weighted
        residual, its standard error, the step's weighted residual); residuals are in
        units of the noise, so a pure-noise fit leaves about one per sample.

        Where the velocity is differenced, a step reaches the first sample at about half
        its size, under either hypothesis: every model then gives that sample a free
        value of its own (an indicator column), so the test weighs the samples after it."""
        cfg = self.config
        n = len(x)
        transition = bool(self._transition[j])
        if float(x @ x) <= 0.0 or (transition and n < 3):
            return None
        arm = j // self.n
        neighbours = [k for k in range(arm * self.n, (arm + 1) * self.n) if k != j]
        u = self.event_u[j, :n][:, neighbours]
        cov = cfg.noise_nm**2 * np.eye(n) + cfg.coupling_gate**2 * (u @ u.T)
        if self._sensor_acov_nm2 is not None:
            cov = cov + self._sensor_covariance(self._sensor_acov_nm2[j], n)
        weight = np.linalg.inv(cov)

        first = np.zeros(n)
        first[0] = 1.0

        def fit(columns: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
            if transition:
                columns = np.column_stack([columns, first])
            normal = columns.T @ weight @ columns
            coef = np.linalg.solve(normal, columns.T @ weight @ e)
            res = e - columns @ coef
            return coef, float(res @ weight @ res), np.linalg.inv(normal)

        ones = np.ones(n)
        _, ssr0, _ = fit(ones[:, None])
        coef, best_ssr, cov = fit(x[:, None])
        best_beta, best_se = float(coef[0]), float(np.sqrt(cov[0, 0]))
        if n >= 3 + transition and float(np.ptp(x[transition:])) > 0.0:
            coef, ssr2, cov = fit(np.column_stack([x, ones]))
            # The free constant must explain more than the noise floor, too.
            if ssr2 * cfg.evidence_ratio + n < best_ssr:
                best_beta, best_ssr, best_se = float(coef[0]), ssr2, float(np.sqrt(cov[0, 0]))
        return best_beta, best_ssr, best_se, ssr0

    @staticmethod
    def _sensor_covariance(acov_nm2: np.ndarray, n: int) -> np.ndarray:
        """Covariance of an event's n samples e_i = eps_i - eps_-1 from the sensors' noise,
        whose autocovariance at lags 0, 1, 2 is acov_nm2 (nothing beyond lag 2): every
        sample shares the baseline's noise, and neighbours share readings."""
        lags = np.zeros(n + 2)
        lags[:3] = acov_nm2
        i = np.arange(n)
        return (lags[np.abs(i[:, None] - i[None, :])] - lags[i + 1][:, None]
                - lags[i + 1][None, :] + lags[0])

    def repair_disturbance(self, x3: np.ndarray) -> np.ndarray:
        """x3 to use from now on. When a step is seen the ESO has not yet taken in its
        effect (it was last updated with the state before it): keep that x3, and return
        to it if the step turns out to be a change of b, since x3 has absorbed the old
        gain's torque error in between."""
        if not (np.count_nonzero(self.opened) or np.count_nonzero(self.changed)
                or np.count_nonzero(self.tracked)):
            return x3  # the usual period: nothing to keep, return to or move
        per_arm = (self.n_arms, self.n)
        opened = np.logical_or.reduce(self.opened.reshape(per_arm), axis=1)[self._arm_of]
        self._x3_at_event = np.where(opened, x3, self._x3_at_event)
        arm = np.logical_or.reduce(self.changed.reshape(per_arm), axis=1)[self._arm_of]
        x3 = np.where(arm, self._x3_at_event, x3)
        if np.count_nonzero(self.tracked) and self._m_tau is not None:
            # A slow change of b moves the torque error x3 had absorbed, M^-1 (b_new -
            # b_old) tau, into the drive model: the next command stays continuous
            # instead of jumping by b_old / b_new.
            m, tau = self._m_tau
            x3 = np.where(arm, x3, x3 - np.linalg.solve(m, self.tracked * tau))
        return x3
