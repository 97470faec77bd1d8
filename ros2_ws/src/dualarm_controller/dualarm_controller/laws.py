"""Control laws behind one interface, selected by name.

- `proposed`: cross-coupled sliding mode + ESO + Nussbaum gain (Tran, Dao & Ahn 2023)
      tau0 = M (ddq_d - lambda de - x3_hat) + C dq + G - K s - eta sign(s)
- `ssmc`: the paper's eq. 27, the same without the ESO term
- `ssmc_tde`: SSMC with time-delay estimation of the lumped dynamics (SsmcTdeLaw)
- `ctc`: computed-torque PD, tau = M (ddq_d - Kd de - Kp e) + C dq + G

Sliding-mode laws apply tau = sat(g tau0) elementwise, where the direction gain g is
N(zeta) of the literal Nussbaum law (`direction_mode: paper`) or 1 / b of the actuator
gain estimate (`robust`, the default; the direction package, one update per period). A law sees
only what a real controller has: measured q and dq, its own commands and the nominal
model.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from functools import partial

import numpy as np
import pinocchio as pin

from dualarm_description.model import MultiArmModel

from . import linalg
from .direction.estimator import DirectionEstimator
from .direction.records import Reading, SentCommand
from .drives import CommandHistory, StatePredictor, drive_spec
from .eso import ExtendedStateObserver
from .gains import Gains
from .nussbaum import NussbaumGain
from .surface import CrossCoupledSlidingSurface


class NominalDynamics:
    """M(q) and C(q, dq) dq + G(q) of the controller's (nominal) model."""

    def __init__(self, arms: MultiArmModel) -> None:
        self.model = arms.model
        self.data = self.model.createData()
        self.tool_frame_ids = list(arms.tool_frame_ids)
        #: Below the diagonal: crba fills the upper triangle, the lower one mirrors it.
        self._lower = np.tri(self.model.nv, k=-1, dtype=bool)

    def evaluate(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = pin.crba(self.model, self.data, q)
        # One masked copy instead of np.triu twice (~10 us per period), same values.
        m = np.where(self._lower, m.T, m)
        return m, pin.nonLinearEffects(self.model, self.data, q, dq)

    def force_reach(self, q: np.ndarray) -> np.ndarray:
        """Per joint, the largest torque (N*m) a 1 N force at its arm's tool can make:
        the norm of the joint's column of the tool's linear Jacobian (world axes)."""
        reach = np.zeros(self.model.nv)
        for frame_id in self.tool_frame_ids:
            jac = pin.computeFrameJacobian(self.model, self.data, q, frame_id,
                                           pin.LOCAL_WORLD_ALIGNED)
            reach += np.linalg.norm(jac[:3], axis=0)
        return reach


class ControlLaw(ABC):
    """One control period: measured state and reference in, saturated torque out."""

    name = "base"
    internal_names: tuple[str, ...] = ()

    def __init__(self, arms: MultiArmModel, gains: Gains, dt_s: float) -> None:
        self.arms = arms
        self.gains = gains
        self.dt_s = float(dt_s)
        self.nv = arms.nv
        self.effort_limit_nm = arms.effort_limit_nm.copy()
        self._effort_floor_nm = -self.effort_limit_nm
        self.dynamics = NominalDynamics(arms)
        self.surface = CrossCoupledSlidingSurface(
            arms.n_arms, arms.n_joints, gains.alpha, gains.lam, arms.description.coupling)
        self.internals: dict[str, np.ndarray] = {}
        self.failure: str | None = None
        #: The drives' delays and velocity source (drives.py): datasheet facts
        #: from the description's `sensors` block, none of the plant's state.
        self.drives = drive_spec(arms.description.sensors, arms.joint_names)
        self.history = CommandHistory(self.drives, self.nv)
        self.predictor = StatePredictor(self.drives, self.dt_s)

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        self.failure = None
        self.history.reset()

    def expected_applied_nm(self) -> np.ndarray:
        """The torque the drives should report for the period that ended at the state
        about to be computed, if every command this law sent acted."""
        return self.history.applied_last_period()

    def resync(self, q: np.ndarray, dq: np.ndarray, applied_nm: np.ndarray | None) -> None:
        """The law was not in control over the last period (states missed, or the drives
        applied `applied_nm`, their safe action, instead of its commands): restart what
        pairs commands with motion from the measured state. Gains and estimates of the
        plant (x3, b) are kept."""
        if applied_nm is not None:
            self.history.fill(applied_nm)

    def landing_state(self, q: np.ndarray, dq: np.ndarray, m: np.ndarray, nle: np.ndarray,
                      unexplained_nm: np.ndarray, drive_gain: np.ndarray,
                      reference: tuple[np.ndarray, np.ndarray, np.ndarray]
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                 tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(q, dq, M, C dq + G, reference) at the moment this period's command lands:
        the measured ones for ideal drives, else predicted through the commands in
        flight (drives.StatePredictor). `unexplained_nm` is what the prediction
        subtracts from the drive torque: C dq + G less the law's disturbance estimate.
        Every law predicts from the measured velocity, the ESO's law too: its x2 leans on
        the model, which a direction fault makes wrong (docs/sensors.md measures both)."""
        if self.drives.ideal:
            return q, dq, m, nle, reference
        q_p, dq_p = self.predictor.predict(q, dq, m, unexplained_nm, drive_gain, self.history)
        m_p, nle_p = self.dynamics.evaluate(q_p, dq_p)
        return q_p, dq_p, m_p, nle_p, self.predictor.lead_reference(*reference)

    @abstractmethod
    def compute(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray,
                ddq_d: np.ndarray) -> np.ndarray:
        """The torque command (N*m), already saturated to the effort limits."""

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """tau clipped to the effort limits (np.clip's values, at a third of its cost)."""
        return np.minimum(np.maximum(tau, self._effort_floor_nm), self.effort_limit_nm)

    @staticmethod
    def finite(tau: np.ndarray) -> np.ndarray:
        """A saturated tau with its non-finite entries zeroed; checked with one dot
        product, since |tau| <= the effort limits makes tau @ tau finite iff every
        entry is."""
        if math.isfinite(float(tau @ tau)):
            return tau
        return np.where(np.isfinite(tau), tau, 0.0)


class SlidingModeLaw(ControlLaw):
    """Shared machinery of `proposed` and `ssmc`; `use_eso` tells them apart."""

    use_eso = True
    internal_names = ("e", "e_s", "e_c", "s", "tau0", "zeta", "nussbaum_gain",
                      "eso_disturbance", "nominal_accel")

    def __init__(self, arms: MultiArmModel, gains: Gains, dt_s: float) -> None:
        super().__init__(arms, gains, dt_s)
        self.eso = ExtendedStateObserver(self.nv, gains.omega0_rad_s, dt_s)
        self.nussbaum = NussbaumGain(self.nv, gains.sigma, dt_s, gains.zeta_limit)
        # `paper`: the literal Nussbaum law; `robust`: the hypothesis-testing estimator.
        self.direction: DirectionEstimator | None = None
        if gains.direction.mode == "robust":
            # A differenced velocity's change averages two consecutive commands, which
            # cancels a probe alternating every period: hold each probe sign for two.
            self.direction = DirectionEstimator(
                arms.n_arms, arms.n_joints, gains.direction, dt_s,
                probe_hold_periods=2 if self.drives.any_difference else 1,
                velocity_change_autocovariance=self.drives.velocity_change_autocovariance(dt_s),
                velocity_difference=np.array(self.drives.velocity_difference))
        #: What the direction estimator's next update needs of this period (robust mode).
        self._sent: SentCommand | None = None

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        super().reset(q, dq)
        self.eso.reset(q, dq)
        self.nussbaum.reset()
        self._sent = None
        if self.direction is not None:
            self.direction.reset()

    def resync(self, q: np.ndarray, dq: np.ndarray, applied_nm: np.ndarray | None) -> None:
        super().resync(q, dq, applied_nm)
        self.eso.resync(q, dq)
        self._sent = None
        if self.direction is not None:
            self.direction.resync()

    def observe(self, q: np.ndarray, dq: np.ndarray, m: np.ndarray, nle: np.ndarray) -> None:
        """The direction estimator's one update of this period (robust mode): the new
        measurement and what the law sent last period. On a change of direction it also
        repairs the ESO's disturbance estimate (else x3 would keep the old direction's
        torque error and take ~3/omega0 to shed it)."""
        if self.direction is None:
            return
        reading = Reading(dq, m, nle, partial(self.dynamics.force_reach, q.copy()))
        estimate = self.direction.update(reading, self._sent,
                                         self.eso.x_hat[2] if self.use_eso else None)
        if estimate.disturbance is not None:
            self.eso.x_hat[2] = estimate.disturbance

    def reaching_gain(self, m: np.ndarray) -> np.ndarray:
        """K; for a short while after a direction change at least M_jj times the
        estimator's reaching rate, so that s decays in ~1/rate instead of ~M_jj/K_j."""
        if self.direction is None or not self.direction.estimate.boosted:
            return self.gains.k  # K > 0 is the maximum with a zero rate, to the bit
        return np.maximum(self.gains.k, self.direction.estimate.reaching_rate_s * m.diagonal())

    def direction_gain(self) -> np.ndarray:
        """The gain multiplying tau0 this period: N(zeta) (paper) or the estimate's."""
        if self.direction is None:
            return self.nussbaum.gain
        return self.direction.estimate.applied_gain

    def excitation(self, s: np.ndarray) -> np.ndarray:
        """Extra torque in tau0 that keeps the direction estimate excited (robust mode
        only; direction/estimator.py): zero in `paper` mode."""
        if self.direction is None:
            return np.zeros(self.nv)
        return self.direction.probe_nm(s)

    def command(self, tau0: np.ndarray, s: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """tau0 with the excitation probe, the direction gain, and the torque they command
        (saturated, finite), which goes into the command history: (tau0, gain, tau)."""
        tau0 = tau0 + self.excitation(s)
        gain = self.direction_gain()
        with np.errstate(over="ignore", invalid="ignore"):
            tau = self.saturate(gain * tau0)
        tau = self.finite(tau)
        self.history.push(tau)
        return tau0, gain, tau

    def modelled_drive(self, tau: np.ndarray) -> np.ndarray:
        """The drive torque the ESO's model assumes: the command itself in `paper` mode
        (paper.md), the command times the estimated direction in `robust` mode."""
        return tau if self.direction is None else self.direction.estimate.drive_gain * tau

    def drive_gain(self) -> np.ndarray:
        """Per joint, the drive torque per N*m commanded that the model assumes."""
        return np.ones(self.nv) if self.direction is None else self.direction.estimate.drive_gain

    def adapt(self, s: np.ndarray, tau0: np.ndarray) -> None:
        """After this period's command joined the history: keep what the direction
        estimator's next update needs (the torque the next change of measured velocity
        answers, and s), or advance N(zeta)."""
        if self.direction is not None:
            self._sent = SentCommand(self.history.paired_with_velocity_change(), s.copy())
            return
        self.nussbaum.update(s, tau0)
        if self.nussbaum.overflowed:
            self.failure = "Nussbaum gain overflow (|zeta| reached its limit)"

    def compute(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray,
                ddq_d: np.ndarray) -> np.ndarray:
        g = self.gains
        m, nle = self.dynamics.evaluate(q, dq)
        self.observe(q, dq, m, nle)
        # What the prediction subtracts (unused for ideal drives, so not computed there).
        unexplained = (nle - m @ self.eso.disturbance if self.use_eso and not self.drives.ideal
                       else nle)
        q_c, dq_c, m_c, nle_c, (q_d, dq_d, ddq_d) = self.landing_state(
            q, dq, m, nle, unexplained, self.drive_gain(), (q_d, dq_d, ddq_d))
        sv = self.surface.evaluate(q_c, dq_c, q_d, dq_d)
        accel = ddq_d - g.lam * sv.de
        if self.use_eso:
            accel = accel - self.eso.disturbance
        tau0 = m_c @ accel + nle_c - self.reaching_gain(m_c) * sv.s - g.eta * np.sign(sv.s)
        tau0, gain, tau = self.command(tau0, sv.s)
        # The ESO is fed the torque the drive was commanded after saturation (paper.md),
        # times the estimated direction in `robust` mode: the command that moves the
        # plant from this measurement to the next (this one, for undelayed drives).
        nominal_accel = linalg.solve(m, self.modelled_drive(self.history.acting_now()) - nle)
        eso_input = (nominal_accel if self.drives.lag_periods == self.drives.actuation_delay_periods
                     else linalg.solve(
                         m, self.modelled_drive(self.history.moving_measurement()) - nle))
        self.internals = {
            "e": sv.e, "e_s": sv.e_s, "e_c": sv.e_c, "s": sv.s, "tau0": tau0,
            "zeta": self.nussbaum.zeta.copy(), "nussbaum_gain": gain,
            "eso_disturbance": self.eso.disturbance.copy() if self.use_eso
            else np.zeros(self.nv),
            "nominal_accel": nominal_accel,
        }
        if self.use_eso:
            self.eso.update(q, dq, eso_input)
        self.adapt(sv.s, tau0)
        return tau


class ProposedLaw(SlidingModeLaw):
    name = "proposed"
    use_eso = True


class SsmcLaw(SlidingModeLaw):
    name = "ssmc"
    use_eso = False


class SsmcTdeLaw(SlidingModeLaw):
    """SSMC with time-delay estimation (TDE), the baseline of the same group's follow-up.

    The plant is read as M_bar ddq + H = tau, H lumping everything the nominal inertia
    does not explain (C dq + G, friction, tool force, mass error). TDE takes H from the
    last period, where the measured motion answers the torque applied then:

        H_hat[k] = tau_drive[k-1] - M_bar(q[k-1]) (dq[k] - dq[k-1]) / dt
        tau0[k]  = M_bar(q[k]) (ddq_d - lambda de - k s) + H_hat[k] - eta sat(s / phi)

    Signs are the project's (surface.py, paper.md): e = q - q_d, e_c = (I + alpha T) e,
    s = de_c + lambda e_c, so -k s and -eta sat(s/phi) both push s to 0; k is in 1/s
    (inside M_bar, unlike the torque gain K of `ssmc`). ddq[k-1] is the backward
    difference of the measured dq over the period that tau[k-1] was held (zero-order
    hold), the pairing that makes H_hat exact for a constant H. M_bar is the nominal
    model's M(q), not a constant diagonal: it keeps |I - M_true^-1 M_bar| (the TDE
    stability margin) at the mass error's size. tau_drive is the drive torque the
    direction handling predicts for the saturated command (the command itself in
    `paper` mode), so a corrected direction estimate corrects H_hat at once. The first
    period, with no history, uses the model's own C dq + G. Direction handling
    (robust estimate or Nussbaum gain) is the other sliding-mode laws'. Only measured
    q, dq, the law's own commands and the nominal model are used.

    `eso_disturbance` reports the estimate in the ESO's units (unexplained
    acceleration), M_bar^-1 (C dq + G - H_hat), so that the analysis compares it with
    the true disturbance like the ESO's x3.
    """

    name = "ssmc_tde"
    use_eso = False

    def __init__(self, arms: MultiArmModel, gains: Gains, dt_s: float) -> None:
        super().__init__(arms, gains, dt_s)
        self.tde = gains.tde
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.h_hat = np.zeros(self.nv)

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        super().reset(q, dq)
        self._last = None
        self.h_hat = np.zeros(self.nv)

    def resync(self, q: np.ndarray, dq: np.ndarray, applied_nm: np.ndarray | None) -> None:
        super().resync(q, dq, applied_nm)
        self._last = None  # the last period's pairing is not what the plant felt

    def estimate(self, dq: np.ndarray, nle: np.ndarray) -> np.ndarray:
        """H_hat from the previous period (after `observe`, so with the current
        direction estimate); the model's C dq + G before there is one."""
        if self._last is None:
            return nle.copy()
        dq_prev, m_prev, tau_prev = self._last
        return self.modelled_drive(tau_prev) - m_prev @ ((dq - dq_prev) / self.dt_s)

    def compute(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray,
                ddq_d: np.ndarray) -> np.ndarray:
        t = self.tde
        m, nle = self.dynamics.evaluate(q, dq)
        self.observe(q, dq, m, nle)
        self.h_hat = self.estimate(dq, nle)
        q_c, dq_c, m_c, _, (q_d, dq_d, ddq_d) = self.landing_state(
            q, dq, m, nle, self.h_hat, self.drive_gain(), (q_d, dq_d, ddq_d))
        sv = self.surface.evaluate(q_c, dq_c, q_d, dq_d)
        k = (t.k_s if self.direction is None or not self.direction.estimate.boosted
             else np.maximum(t.k_s, self.direction.estimate.reaching_rate_s))
        tau0 = (m_c @ (ddq_d - self.gains.lam * sv.de - k * sv.s) + self.h_hat
                - t.eta_nm * np.minimum(np.maximum(sv.s / t.phi_rad_s, -1.0), 1.0))
        tau0, gain, tau = self.command(tau0, sv.s)
        self.internals = {
            "e": sv.e, "e_s": sv.e_s, "e_c": sv.e_c, "s": sv.s, "tau0": tau0,
            "zeta": self.nussbaum.zeta.copy(), "nussbaum_gain": gain,
            "eso_disturbance": linalg.solve(m, nle - self.h_hat),
            "nominal_accel": linalg.solve(
                m, self.modelled_drive(self.history.acting_now()) - nle),
        }
        self.adapt(sv.s, tau0)
        # The torque the next change of measured velocity answers (this command, for
        # undelayed drives with the plant's velocity).
        self._last = (dq.copy(), m, self.history.paired_with_velocity_change().copy())
        return tau


class ComputedTorqueLaw(ControlLaw):
    name = "ctc"
    internal_names = ("e", "e_s", "e_c", "s", "nominal_accel")

    def compute(self, q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray,
                ddq_d: np.ndarray) -> np.ndarray:
        g = self.gains
        m, nle = self.dynamics.evaluate(q, dq)
        q_c, dq_c, m_c, nle_c, (q_d, dq_d, ddq_d) = self.landing_state(
            q, dq, m, nle, nle, np.ones(self.nv), (q_d, dq_d, ddq_d))
        sv = self.surface.evaluate(q_c, dq_c, q_d, dq_d)
        tau = self.saturate(m_c @ (ddq_d - g.ctc_kd * sv.de - g.ctc_kp * sv.e) + nle_c)
        self.history.push(tau)
        self.internals = {"e": sv.e, "e_s": sv.e_s, "e_c": sv.e_c, "s": sv.s,
                          "nominal_accel": linalg.solve(m, self.history.acting_now() - nle)}
        return tau


LAWS: dict[str, type[ControlLaw]] = {
    cls.name: cls for cls in (ProposedLaw, SsmcLaw, SsmcTdeLaw, ComputedTorqueLaw)
}


def make_law(name: str, arms: MultiArmModel, gains: Gains, dt_s: float) -> ControlLaw:
    """Instantiate a law by name. Callers check a user's name first (spec.check_laws, the
    controller node's `law`): an unknown one here is a ValueError, listing the known."""
    try:
        cls = LAWS[name]
    except KeyError:
        raise ValueError(f"unknown control law '{name}' (known: {', '.join(LAWS)})") from None
    return cls(arms, gains, dt_s)
