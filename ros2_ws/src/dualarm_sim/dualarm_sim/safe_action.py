"""What the simulated drives do without a valid command: the safe action.

Policies (parameter `safe_action`):

- ``hold`` (default): a quick stop, then hold. When the safe action engages, each
  joint's position set-point decelerates from the joint's velocity at that moment to
  rest at `hold_decel_rad_s2` (a ramp, as a drive's quick-stop does); the arm is then held
  where the ramp ends. The drive tracks the set-point with a PD plus gravity
  compensation from the *nominal* model (the description the controller uses, not
  the plant's true masses: a real drive's holding controller knows only the nominal
  robot), tau = G_nom(q) + Kp (q_ref - q) + Kd (dq_ref - dq). The PD takes up the
  plant's mass error and tool forces: a residual torque d leaves d / Kp of error.
  An arm at rest is held where it is.
- ``brake``: dynamic braking tau = -D dq; gravity pulls the arm down.
- ``zero``: no torque at all.

The caller saturates to the effort limits. The gains act once per control period
(zero-order hold), so they are stable only for a fast enough rate:
`hold_spectral_radius` gives the sampled loop's spectral radius on the lightest joint
mode (`smallest_joint_inertia_kgm2`) and `check_hold_stability` refuses a radius of
`hold_radius_limit(rate_hz)` (0.99 at 100 Hz) or more. The defaults give 0.53 at 100 Hz
on the arms of config/dualarm.yaml (0.56 on config/dualarm_ur5.yaml; lightest mode
0.11 kg*m^2, mostly rotor inertia, so link masses x0.5 to x2 hardly move it); at 20 Hz
and below (radius 6.9 at 20 Hz, 25 at 10 Hz) they are unstable.
A reversed actuator (a direction fault) turns any position feedback into positive
feedback: no policy that does not know the fault can hold such a joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from dualarm_description.model import MultiArmModel
from dualarm_msgs_util.errors import ConfigError

SAFE_ACTIONS = ("hold", "brake", "zero")
DEFAULT_SAFE_ACTION = "hold"
#: Hold stiffness: 1.7 N*m of arm2's mass error (x1.2) leaves 0.25 deg, 14 N*m 2 deg.
HOLD_KP_NM_RAD = 400.0
#: Hold damping: Kd * T / m = 0.90 at 100 Hz on the lightest joint mode (0.111 kg*m^2);
#: the sampled loop's spectral radius is 0.53 there. (Heavy modes, up to 5.6 kg*m^2 on
#: config/dualarm_ur5.yaml, settle slowly, radius up to 0.993, but are far from unstable.)
HOLD_KD_NM_S_RAD = 10.0
#: Quick-stop deceleration of the set-point: from 1 rad/s the arm stops in 0.05 s,
#: 1.4 deg further; from the URDF's 10 rad/s limit, in 0.5 s (about 6 N*m per joint).
HOLD_DECEL_RAD_S2 = 20.0
#: Brake policy: tau = -D dq (what the simulator did before `hold` existed).
BRAKE_DAMPING_NM_S_RAD = 5.0
#: The hold must make the lightest joint mode's error decay at least this fast (1/s):
#: radius < exp(-HOLD_MIN_DECAY_PER_S * T), 0.99 per period at 100 Hz. Closer to 1 the
#: loop is either near the edge of instability (an inertia a little below the bound, or
#: the coupling and friction the scalar model leaves out, could tip it) or too soft to
#: hold anything (Kp -> 0 gives radius 1). A rate in time, not a fixed radius: at 10 kHz
#: the defaults shrink the error by only 0.45 % per period, yet 45 times faster than this.
HOLD_MIN_DECAY_PER_S = 1.0
#: Random poses (besides the start pose) at which the lightest joint mode is looked for.
INERTIA_SAMPLE_POSES = 8
#: Their seed: the bound, hence the start-up verdict, is deterministic.
INERTIA_SAMPLE_SEED = 17


@dataclass(frozen=True)
class SafeSettings:
    """The policy and its gains, named like the node's parameters (they come from them);
    ConfigError names a bad one."""

    safe_action: str = DEFAULT_SAFE_ACTION
    safe_damping_nm_s_rad: float = BRAKE_DAMPING_NM_S_RAD
    hold_kp_nm_rad: float = HOLD_KP_NM_RAD
    hold_kd_nm_s_rad: float = HOLD_KD_NM_S_RAD
    hold_decel_rad_s2: float = HOLD_DECEL_RAD_S2

    def __post_init__(self) -> None:
        if self.safe_action not in SAFE_ACTIONS:
            raise ConfigError("", "safe_action", f"must be one of {', '.join(SAFE_ACTIONS)}, "
                                                 f"got {self.safe_action!r}")
        for name in ("safe_damping_nm_s_rad", "hold_kp_nm_rad", "hold_kd_nm_s_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError("", name, f"must be finite and >= 0, got {value}")
        if not (math.isfinite(self.hold_decel_rad_s2) and self.hold_decel_rad_s2 > 0.0):
            raise ConfigError("", "hold_decel_rad_s2", f"must be finite and > 0, got "
                                                       f"{self.hold_decel_rad_s2}")

    def describe(self) -> str:
        """The policy in words, for the log line that says it engaged."""
        if self.safe_action == "hold":
            return (f"hold: stop at {self.hold_decel_rad_s2:g} rad/s^2, then PD "
                    f"{self.hold_kp_nm_rad:g} N*m/rad, {self.hold_kd_nm_s_rad:g} N*m*s/rad "
                    f"plus nominal gravity")
        if self.safe_action == "brake":
            return f"brake: damping {self.safe_damping_nm_s_rad:g} N*m*s/rad"
        return "zero torque"


def hold_spectral_radius(kp_nm_rad: float, kd_nm_s_rad: float, period_s: float,
                         inertia_kgm2: float) -> float:
    """Spectral radius of the hold PD sampled every `period_s` on one joint mode of
    inertia `inertia_kgm2`: m e'' = u, u = -Kp e_k - Kd de_k held over the period.

    With gravity compensated, the linearised arm M(q) e'' = u with scalar gains splits
    exactly into such modes, one per eigenvalue of M (Coriolis terms are second order).
    Between samples a mode is a double integrator under constant torque, so the exact
    zero-order-hold discretisation is closed form (no matrix exponential): with
    a = Kp T^2 / m and b = Kd T / m,
        e_k+1 = (1 - a/2) e_k + T (1 - b/2) de_k,   de_k+1 = -(a/T) e_k + (1 - b) de_k.
    Its trace is 2 - a/2 - b and its determinant 1 - b + a/2; Jury's test gives: stable
    if and only if Kp > 0, Kp T < 2 Kd and Kd T < 2 m. The first two do not depend on m
    and the last holds for every m above a bound, so the lightest mode decides stability.
    """
    for name, value in (("kp_nm_rad", kp_nm_rad), ("kd_nm_s_rad", kd_nm_s_rad)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{name} must be finite and >= 0, got {value}")
    for name, value in (("period_s", period_s), ("inertia_kgm2", inertia_kgm2)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be finite and > 0, got {value}")
    t, m = float(period_s), float(inertia_kgm2)
    a = kp_nm_rad * t * t / m
    b = kd_nm_s_rad * t / m
    transition = np.array([[1.0 - 0.5 * a, t * (1.0 - 0.5 * b)],
                           [-a / t, 1.0 - b]])
    return float(np.max(np.abs(np.linalg.eigvals(transition))))


def smallest_joint_inertia_kgm2(arms: MultiArmModel, q0_rad: np.ndarray) -> float:
    """Lower bound of the lightest joint mode: the smallest eigenvalue of the mass matrix
    M(q) (rotor inertia included) over the start pose and INERTIA_SAMPLE_POSES seeded
    random poses within the joint ranges.

    Eigenvalues, not M's diagonal: the modes of `hold_spectral_radius` are M's
    eigenvectors, and the smallest eigenvalue is at most every diagonal entry, so a
    per-joint bound would overstate the lightest mode's inertia, the unsafe direction.
    Pass the plant's model (its true masses): it is the plant the hold must stabilise. A
    later mass-scale fault cannot take the bound below the smallest rotor inertia (M is
    the link part, positive semi-definite, plus the rotor diagonal).
    """
    model, data = arms.model, arms.model.createData()
    rng = np.random.default_rng(INERTIA_SAMPLE_SEED)
    lower = np.maximum(arms.position_lower_rad, -np.pi)
    upper = np.minimum(arms.position_upper_rad, np.pi)
    poses = [np.asarray(q0_rad, dtype=float)] + [rng.uniform(lower, upper)
                                                 for _ in range(INERTIA_SAMPLE_POSES)]
    smallest = math.inf
    for q in poses:
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T  # crba fills the upper triangle only
        smallest = min(smallest, float(np.linalg.eigvalsh(m)[0]))
    return smallest


def hold_radius_limit(rate_hz: float) -> float:
    """The spectral radius a hold must stay below at this control rate (Hz)."""
    return math.exp(-HOLD_MIN_DECAY_PER_S / rate_hz)


def check_hold_stability(settings: SafeSettings, rate_hz: float,
                         inertia_kgm2: float) -> float:
    """The hold's spectral radius on the lightest mode; ConfigError (one line naming the
    gains, the rate and the radius: the parameters are the culprits) when a `hold` policy
    reaches `hold_radius_limit`, or a `brake` is unstable. Other policies pass: their
    hold gains are not in force."""
    radius = hold_spectral_radius(settings.hold_kp_nm_rad, settings.hold_kd_nm_s_rad,
                                  1.0 / rate_hz, inertia_kgm2)
    limit = hold_radius_limit(rate_hz)
    # The brake, tau = -D dq held over a period, scales a mode's velocity by 1 - D T / m
    # each period: it must stay within (-1, 1), so D T < 2 m.
    brake = abs(1.0 - settings.safe_damping_nm_s_rad / (rate_hz * inertia_kgm2))
    if settings.safe_action == "brake" and not brake < 1.0:
        raise ConfigError("", "", (
            f"safe_action brake with safe_damping_nm_s_rad = "
            f"{settings.safe_damping_nm_s_rad:g} at rate_hz = {rate_hz:g} is unstable on the "
            f"lightest joint mode ({inertia_kgm2:.3g} kg*m^2): it needs "
            f"safe_damping_nm_s_rad / rate_hz < {2 * inertia_kgm2:.3g}"))
    if settings.safe_action == "hold" and not radius < limit:
        raise ConfigError("", "", (
            f"safe_action hold with hold_kp_nm_rad = {settings.hold_kp_nm_rad:g} and "
            f"hold_kd_nm_s_rad = {settings.hold_kd_nm_s_rad:g} at rate_hz = {rate_hz:g} has "
            f"spectral radius {radius:.4g} (must be < {limit:.4g}) on the lightest "
            f"joint mode ({inertia_kgm2:.3g} kg*m^2; the error must decay faster than "
            f"{HOLD_MIN_DECAY_PER_S:g}/s, and stability needs hold_kp_nm_rad / rate_hz < "
            f"2 * hold_kd_nm_s_rad and hold_kd_nm_s_rad / rate_hz < {2 * inertia_kgm2:.3g}): "
            "change the gains or raise rate_hz"))
    return radius


class SafeAction:
    """The safe torque, period by period, from the moment it engages until released."""

    def __init__(self, nominal: MultiArmModel, settings: SafeSettings | None = None) -> None:
        self.settings = settings or SafeSettings()
        self._model = nominal.model
        self._data = self._model.createData()
        self._q0: np.ndarray | None = None    # position when the safe action engaged
        self._v0: np.ndarray | None = None    # velocity then
        self._t0_s = 0.0

    @property
    def engaged(self) -> bool:
        return self._q0 is not None

    def release(self) -> None:
        """A valid command is back: the next engagement starts a new stop."""
        self._q0 = self._v0 = None

    def engage(self, q_rad: np.ndarray, dq_rad_s: np.ndarray, t_s: float) -> None:
        """Start the quick stop from this state (done by `torque_nm` when not engaged)."""
        self._q0 = np.array(q_rad, dtype=float)
        self._v0 = np.array(dq_rad_s, dtype=float)
        self._t0_s = float(t_s)

    @property
    def engaged_at_s(self) -> float | None:
        """Sim time of the first period under the safe action (None while released)."""
        return self._t0_s if self.engaged else None

    @property
    def stop_position_rad(self) -> np.ndarray | None:
        """Where the hold set-point comes to rest (None before engagement)."""
        if self._q0 is None:
            return None
        v0 = self._v0
        return self._q0 + v0 * np.abs(v0) / (2.0 * self.settings.hold_decel_rad_s2)

    def stop_time_s(self) -> float:
        """Sim time at which every joint's set-point is at rest (engagement time if not)."""
        if self._v0 is None:
            return self._t0_s
        return self._t0_s + float(np.max(np.abs(self._v0))) / self.settings.hold_decel_rad_s2

    def reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The hold set-point (q_ref, dq_ref) at sim time t_s: the ramp to rest, then rest."""
        if self._q0 is None:
            raise RuntimeError("the safe action is not engaged")
        a = self.settings.hold_decel_rad_s2
        v0 = self._v0
        speed = np.abs(v0)
        tau = np.minimum(max(t_s - self._t0_s, 0.0), speed / a)  # each joint's ramp time
        direction = np.sign(v0)
        q_ref = self._q0 + v0 * tau - direction * 0.5 * a * tau**2
        dq_ref = direction * (speed - a * tau)
        return q_ref, dq_ref

    def gravity_nm(self, q_rad: np.ndarray) -> np.ndarray:
        """G(q) of the nominal model."""
        return pin.computeGeneralizedGravity(self._model, self._data, q_rad).copy()

    def torque_nm(self, q_rad: np.ndarray, dq_rad_s: np.ndarray, t_s: float) -> np.ndarray:
        """The safe torque for the period starting at t_s (before saturation)."""
        if not self.engaged:
            self.engage(q_rad, dq_rad_s, t_s)
        s = self.settings
        if s.safe_action == "zero":
            return np.zeros_like(dq_rad_s)
        if s.safe_action == "brake":
            return -s.safe_damping_nm_s_rad * dq_rad_s
        q_ref, dq_ref = self.reference(t_s)
        return (self.gravity_nm(q_rad) + s.hold_kp_nm_rad * (q_ref - q_rad)
                + s.hold_kd_nm_s_rad * (dq_ref - dq_rad_s))
