"""DirectionEstimator: the per-joint actuator-gain estimate b, one update per period
(the package docstring says how; docs/direction-faults.md why)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .config import DirectionConfig
from .evidence import Events, MagnitudeTracker, fit_event
from .noise import SensorNoise
from .records import DirectionEstimate, ProbeState, Reading, SentCommand, applied_gain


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
