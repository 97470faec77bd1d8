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
(zero-order hold): the defaults are stable at 100 Hz for the arms of
config/dualarm.yaml with link masses from x0.5 to x2 (effective joint inertia down
to 0.1 kg*m^2; Kd * T / m must stay well below 2). A reversed actuator (a
direction fault) turns any position feedback into positive feedback: no policy that
does not know the fault can hold such a joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .model import MultiArmModel

SAFE_ACTIONS = ("hold", "brake", "zero")
DEFAULT_SAFE_ACTION = "hold"
#: Hold stiffness: 1.7 N*m of arm2's mass error (x1.2) leaves 0.25 deg, 14 N*m 2 deg.
HOLD_KP_NM_RAD = 400.0
#: Hold damping: Kd * T / m = 1.0 at 100 Hz on the lightest joint (0.1 kg*m^2); the
#: closed loop's spectral radius is <= 0.96 there (<= 0.996 for config/dualarm_ur5.yaml).
HOLD_KD_NM_S_RAD = 10.0
#: Quick-stop deceleration of the set-point: from 1 rad/s the arm stops in 0.05 s,
#: 1.4 deg further; from the URDF's 10 rad/s limit, in 0.5 s (about 6 N*m per joint).
HOLD_DECEL_RAD_S2 = 20.0
#: Brake policy: tau = -D dq (what the simulator did before `hold` existed).
BRAKE_DAMPING_NM_S_RAD = 5.0


@dataclass(frozen=True)
class SafeSettings:
    """The policy and its gains, named like the node's parameters; ValueError names a bad one."""

    safe_action: str = DEFAULT_SAFE_ACTION
    safe_damping_nm_s_rad: float = BRAKE_DAMPING_NM_S_RAD
    hold_kp_nm_rad: float = HOLD_KP_NM_RAD
    hold_kd_nm_s_rad: float = HOLD_KD_NM_S_RAD
    hold_decel_rad_s2: float = HOLD_DECEL_RAD_S2

    def __post_init__(self) -> None:
        if self.safe_action not in SAFE_ACTIONS:
            raise ValueError(f"safe_action must be one of {', '.join(SAFE_ACTIONS)}, "
                             f"got {self.safe_action!r}")
        for name in ("safe_damping_nm_s_rad", "hold_kp_nm_rad", "hold_kd_nm_s_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not (math.isfinite(self.hold_decel_rad_s2) and self.hold_decel_rad_s2 > 0.0):
            raise ValueError(f"hold_decel_rad_s2 must be finite and > 0, got "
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
