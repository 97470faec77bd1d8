"""The simulated multi-arm plant: fixed-step RK4, or implicit friction when friction is stiff.

    M(q) q'' + C(q, q') q' + G(q) + tau_f(q') = Pi * sat(tau) + J(q)^T w_ext

tau_f = F_v q' + F_c tanh(q' / eps) per joint; J is the tool frame's 6D Jacobian
in LOCAL_WORLD_ALIGNED (so w_ext = (force, torque) is expressed in world axes at
the tool origin); sat clips to the URDF effort limits; Pi is the per-joint
control-direction gain. Only the simulator sees Pi, the true masses and w_ext.

Integration, per sub-step h (DEFAULT_SUBSTEP_S, 2.5 ms):

- RK4 (4th order, the energy checks rely on it) when there is no friction, or when
  friction is mild: its stiffness h * max(F_v + F_c / eps) / min(rotor inertia) is at
  most RK4_FRICTION_STIFFNESS_MAX, well inside RK4's real stability bound (2.78), where
  RK4 damps like the true flow. The paper's friction (slope 30 N*m*s/rad on 0.1 kg*m^2
  of rotor inertia) gives 0.3.
- Otherwise semi-implicit Euler with friction taken implicitly (like a physics engine's
  implicit damping; implicit_friction.py solves it): v+ = argmin 1/2 |u - v_free|_M^2 +
  h Phi(u), Phi the convex friction potential (tau_f = grad Phi), then q+ = q + h v+.
  The minimiser cannot gain kinetic energy (1/2 |v+|_M^2 <= 1/2 |v_free|_M^2 for any
  coefficients), so any F_v, F_c and eps the validator accepts stay finite, and a stuck
  joint does not creep.

Joint limits (description.joint_limits): a URDF position limit is an inelastic stop
(position clamped, the velocity into the stop removed by a joint impulse, which can only
take kinetic energy away); a URDF velocity limit is clamped the same way. Hits are counted
per joint. A step that would still leave a non-finite state is refused: the plant keeps
its last finite state and `step` returns the reason (a plant fault, not a law's failure).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from dualarm_description.model import MultiArmModel

from .implicit_friction import friction_velocity
from .scenario import FaultState

LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: RK4 integrates friction only while h * (friction slope) / (smallest rotor inertia) is at
#: most this (RK4 is stable up to 2.78 on a real decay; 1 keeps its decay monotone and
#: accurate); stiffer friction goes to the implicit path.
RK4_FRICTION_STIFFNESS_MAX = 1.0
LIMIT_KINDS = ("position", "velocity")
#: The physics sub-step every path uses unless told otherwise (plant, headless study,
#: simulator node, launch file): the largest that keeps the paper study within 0.001 deg
#: of an RK4 reference at 0.1 ms (bench/bench_substeps.py).
DEFAULT_SUBSTEP_S = 2.5e-3
#: A step refines its sub-steps so that no joint turns more than this (rad) in one: the
#: Coriolis terms' stiffness grows with the speed, and a free joint spun to 1,000 rad/s
#: would leave RK4's stability at 2.5 ms. At the default sub-step the refinement starts at
#: 20 rad/s, twice the URDF speed limit, so a plant that clamps speeds never refines.
MAX_SUBSTEP_ROTATION_RAD = 0.05
#: ... with at most this many sub-steps per step (beyond that a plant fault is reported).
MAX_SUBSTEPS_PER_STEP = 1000


class MultiArmPlant:
    """State, faults and integration of the arms; pure Python over Pinocchio."""

    def __init__(self, arms: MultiArmModel, substep_s: float = DEFAULT_SUBSTEP_S) -> None:
        if not substep_s > 0.0:
            raise ValueError(f"substep_s must be > 0, got {substep_s}")
        self.arms = arms
        self.model = arms.model
        self.data = self.model.createData()
        self.substep_s = float(substep_s)
        nv = self.model.nv
        self.q_rad = pin.neutral(self.model)
        self.dq_rad_s = np.zeros(nv)
        self.t_s = 0.0
        self.effort_limit_nm = arms.effort_limit_nm.copy()
        self.direction_gain = np.ones(nv)
        self.viscous = np.zeros(nv)
        self.coulomb = np.zeros(nv)
        self.inv_eps = np.full(nv, 100.0)
        self.wrench_world = np.zeros((arms.n_arms, 6))
        self._friction_coefficients = np.zeros(2 * nv)  # (F_v, F_c), for the RK4 loop
        self._mass_scale = np.array([a.plant_mass_scale for a in arms.description.arms])
        self._wrenches: list[tuple[int, np.ndarray]] = []
        self._has_friction = False
        self._friction_rate = 0.0
        armature = np.array(self.model.armature, dtype=float)
        #: A lower bound of M(q)'s eigenvalues for every q: M = M_links + diag(rotor inertia).
        self._min_inertia = float(armature.min()) if armature.size else 0.0
        self._setup_limits(arms)
        self._work = _Rk4Work(nv)
        self._below_diagonal = np.tri(nv, k=-1, dtype=bool)
        self.fault: str | None = None

    def _setup_limits(self, arms: MultiArmModel) -> None:
        description = arms.description
        nv = self.model.nv
        inf = np.full(nv, np.inf)
        stops = description.position_limits == "stop"
        clamp = description.velocity_limits == "clamp"
        self.position_lower_rad = arms.position_lower_rad.copy() if stops else -inf
        self.position_upper_rad = arms.position_upper_rad.copy() if stops else inf.copy()
        self.velocity_limit_rad_s = arms.velocity_limit_rad_s.copy() if clamp else inf.copy()
        finite = np.isfinite(self.position_lower_rad) & np.isfinite(self.position_upper_rad)
        lower = np.where(finite, self.position_lower_rad, 0.0)
        upper = np.where(finite, self.position_upper_rad, 0.0)
        self._centre = 0.5 * (lower + upper)
        self._half_range = np.where(finite, 0.5 * (upper - lower), np.inf)
        one_sided = ~finite & (np.isfinite(self.position_lower_rad)
                               | np.isfinite(self.position_upper_rad))
        self._one_sided = bool(one_sided.any())
        self._limited = bool(np.isfinite(self.position_lower_rad).any()
                             or np.isfinite(self.position_upper_rad).any()
                             or np.isfinite(self.velocity_limit_rad_s).any())
        self.limit_hits = {k: np.zeros(nv, dtype=int) for k in LIMIT_KINDS}
        self._at_limit = {k: np.zeros(nv, dtype=bool) for k in LIMIT_KINDS}
        self.new_limit_hits: list[tuple[int, str]] = []
        self._touching = False  # some joint was at a limit in the last sub-step
        self._limit_centre = np.concatenate((self._centre, np.zeros(nv)))
        self._limit_bound = np.concatenate((self._half_range, self.velocity_limit_rad_s))

    # -- state and faults -------------------------------------------------------------------
    def reset(self, q_rad: np.ndarray, dq_rad_s: np.ndarray | None = None,
              t_s: float = 0.0) -> None:
        self.q_rad = np.array(q_rad, dtype=float)
        self.dq_rad_s = np.zeros(self.model.nv) if dq_rad_s is None else np.array(dq_rad_s, float)
        self.t_s = float(t_s)
        self.fault = None
        for k in LIMIT_KINDS:
            self.limit_hits[k][:] = 0
        self._clear_at_limit()

    def apply_faults(self, faults: FaultState) -> None:
        """Take a scenario fault state (NaN mass scale keeps the description's value)."""
        self.direction_gain = faults.direction_gain.astype(float).copy()
        self.viscous = faults.viscous_nm_s_rad.astype(float).copy()
        self.coulomb = faults.coulomb_nm.astype(float).copy()
        self.inv_eps = 1.0 / faults.epsilon_rad_s
        self.wrench_world = faults.wrench_world.astype(float).copy()
        self._wrenches = [(fid, w.copy()) for fid, w in
                          zip(self.arms.tool_frame_ids, self.wrench_world, strict=True)
                          if np.any(w)]
        self._has_friction = bool(np.any(self.viscous) or np.any(self.coulomb))
        self._friction_coefficients = np.concatenate((self.viscous, self.coulomb))
        slope = float(np.max(self.viscous + self.coulomb * self.inv_eps))
        self._friction_rate = (slope / self._min_inertia if self._min_inertia > 0.0
                               else (math.inf if slope > 0.0 else 0.0))
        scale = np.where(np.isnan(faults.mass_scale),
                         [a.plant_mass_scale for a in self.arms.description.arms],
                         faults.mass_scale)
        if not np.array_equal(scale, self._mass_scale):
            self.arms.set_mass_scales(scale)
            self._mass_scale = scale

    # -- dynamics ---------------------------------------------------------------------------
    def saturate(self, torque_nm: np.ndarray) -> np.ndarray:
        lim = self.effort_limit_nm
        return np.minimum(np.maximum(torque_nm, -lim), lim)

    def friction_nm(self, dq_rad_s: np.ndarray) -> np.ndarray:
        return self.viscous * dq_rad_s + self.coulomb * np.tanh(dq_rad_s * self.inv_eps)

    def external_torque_nm(self, q_rad: np.ndarray) -> np.ndarray:
        """J(q)^T w for each arm's tool wrench (world axes, applied at the tool origin)."""
        tau = np.zeros(self.model.nv)
        for frame_id, wrench in self._wrenches:
            jac = pin.computeFrameJacobian(self.model, self.data, q_rad, frame_id,
                                           LOCAL_WORLD_ALIGNED)
            tau += wrench @ jac
        return tau

    def acceleration(self, q: np.ndarray, dq: np.ndarray, drive_nm: np.ndarray) -> np.ndarray:
        """q'' for the actuator torque `drive_nm` = Pi * sat(tau), with friction and wrenches."""
        if self._has_friction:
            drive_nm = drive_nm - self.friction_nm(dq)
        if self._wrenches:
            drive_nm = drive_nm + self.external_torque_nm(q)
        return pin.aba(self.model, self.data, q, dq, drive_nm)

    def implicit_friction(self, h: float) -> bool:
        """True when a sub-step of h seconds integrates friction implicitly (see module doc)."""
        return self._has_friction and h * self._friction_rate > RK4_FRICTION_STIFFNESS_MAX

    def substeps(self, duration_s: float) -> int:
        """Sub-steps for a step of `duration_s`: of about `substep_s`, finer while a joint is
        fast (MAX_SUBSTEP_ROTATION_RAD)."""
        n = max(1, int(round(duration_s / self.substep_s)))
        # max of a list: a fifth of numpy's reduction on a few numbers, the same value
        speed = max(map(abs, self.dq_rad_s.tolist()), default=0.0)
        turn = duration_s * speed
        if turn > n * MAX_SUBSTEP_ROTATION_RAD:
            n = min(MAX_SUBSTEPS_PER_STEP, max(n, math.ceil(turn / MAX_SUBSTEP_ROTATION_RAD)))
        return n

    def step(self, torque_cmd_nm: np.ndarray, duration_s: float) -> str | None:
        """Advance by `duration_s` holding the commanded torque (zero-order hold).

        Returns None, or the reason of a plant fault: the step could not be integrated to a
        finite state, so the plant kept its state (time still advances).
        """
        n = self.substeps(duration_s)
        h = duration_s / n
        drive = self.drive_torque_nm(np.asarray(torque_cmd_nm, dtype=float))
        self.new_limit_hits = []
        q0, v0 = self.q_rad, self.dq_rad_s
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                if self.implicit_friction(h):
                    q, v = self._implicit_steps(q0, v0, drive, h, n)
                else:
                    q, v = self._rk4_steps(q0, v0, drive, h, n)
            # Non-finite iff an entry is non-finite or beyond 1e154 (no joint state either).
            finite = math.isfinite(float(q @ q + v @ v))
            reason = None if finite else "the state became non-finite"
        except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
            reason = f"{type(exc).__name__}: {exc}"
        self.t_s += duration_s
        if reason is not None:
            self.fault = (f"plant step at t = {self.t_s - duration_s:.3f} s failed ({reason}); "
                          "the last finite state is kept")
            return self.fault
        self.fault = None
        self.q_rad, self.dq_rad_s = q, v
        return None

    def _rk4_steps(self, q: np.ndarray, v: np.ndarray, drive: np.ndarray, h: float,
                   n: int) -> tuple[np.ndarray, np.ndarray]:
        """n RK4 sub-steps on the stacked state x = (q, v), so that every stage combination
        is one numpy call for both halves. numpy's per-call cost, not ABA, dominates a
        sub-step here, so the loop inlines `acceleration` and works in place on
        preallocated arrays (_Rk4Work): the same elementwise operations in the same order
        as `x + half * k1` and friends, so the same bits, with fewer calls and no
        allocations. Outputs go positionally: numpy parses an `out=` keyword every call."""
        model, data, aba, jacobian = self.model, self.data, pin.aba, pin.computeFrameJacobian
        inv_eps = self.inv_eps
        friction = self._has_friction
        wrenches = self._wrenches
        multiply, add, subtract, tanh = np.multiply, np.add, np.subtract, np.tanh
        absolute, greater = np.abs, np.greater
        limited = self._limited
        centre, bound = self._limit_centre, self._limit_bound
        nv = q.size
        w = self._work
        w.set_substep(h)
        tau_nm, products, viscous_nm, coulomb_nm = w.tau_nm, w.products, w.viscous_nm, w.coulomb_nm
        coefficients = self._friction_coefficients
        x, total, scaled, gap, outside = w.x[0], w.total, w.scaled, w.gap, w.outside
        k1, k2, k3, k4 = w.slopes
        two, sixth, plan, first = w.two, w.sixth, w.plan, w.stages_qva[0]

        def derivative(qi: np.ndarray, vi: np.ndarray, ai: np.ndarray,
                       slope: np.ndarray) -> None:
            """A stage's acceleration into ai, from its state (qi, vi); slope is (vi, ai)."""
            tau = drive
            if friction:  # drive - fv * v - fc * tanh(v * inv_eps), left to right
                multiply(vi, inv_eps, ai)  # ai is scratch until ABA fills it
                tanh(ai, ai)
                multiply(coefficients, slope, products)  # (fv * v, fc * tanh(v * inv_eps))
                subtract(drive, viscous_nm, tau_nm)
                subtract(tau_nm, coulomb_nm, tau_nm)
                tau = tau_nm
            for frame_id, wrench in wrenches:
                add(tau, wrench @ jacobian(model, data, qi, frame_id, LOCAL_WORLD_ALIGNED),
                    tau_nm)
                tau = tau_nm
            ai[:] = aba(model, data, qi, vi, tau)

        x[:nv] = q
        x[nv:] = v
        for _ in range(n):
            derivative(*first)
            for coefficient, slope, x_next, stage in plan:  # x_next = x + c_i * k_i
                multiply(coefficient, slope, scaled)
                add(x, scaled, x_next)
                derivative(*stage)
            # x + sixth * (k1 + 2.0 * (k2 + k3) + k4), in place
            add(k2, k3, total)
            multiply(two, total, total)
            add(k1, total, total)
            add(total, k4, total)
            multiply(sixth, total, total)
            add(x, total, x)
            if limited:
                # |x - centre| > bound is the position test on q and the speed test on v
                # at once.
                subtract(x, centre, gap)
                absolute(gap, gap)
                greater(gap, bound, outside)
                if _any(outside) or self._one_sided:
                    q_new, v_new = self._enforce_limits(x[:nv], x[nv:])
                    x[:nv] = q_new
                    x[nv:] = v_new
                    continue
            if self._touching:
                self._clear_at_limit()
        return x[:nv].copy(), x[nv:].copy()

    def _implicit_steps(self, q: np.ndarray, v: np.ndarray, drive: np.ndarray, h: float,
                        n: int) -> tuple[np.ndarray, np.ndarray]:
        """n semi-implicit Euler sub-steps with implicit friction (see module doc)."""
        model, data = self.model, self.data
        for _ in range(n):
            tau = drive + self.external_torque_nm(q) if self._wrenches else drive
            v_free = v + h * pin.aba(model, data, q, v, tau)
            m = self._symmetric(pin.crba(model, data, q))
            v = friction_velocity(m, v_free, h, self.viscous, self.coulomb, self.inv_eps)
            q = q + h * v
            if self._limited:
                q, v = self._enforce_limits(q, v)
        return q, v

    def _symmetric(self, upper: np.ndarray) -> np.ndarray:
        """The symmetric matrix whose upper triangle crba / computeMinverse filled: one masked
        copy instead of np.triu twice; `+ 0.0` turns a -0.0 into +0.0 as the sum of the two
        triangles did, so the values are the same bits."""
        return np.add(np.where(self._below_diagonal, upper.T, upper), 0.0)

    # -- joint limits -----------------------------------------------------------------------
    def _enforce_limits(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inelastic stops and velocity clamps after a sub-step; counts new hits."""
        lower, upper = self.position_lower_rad, self.position_upper_rad
        vmax = self.velocity_limit_rad_s
        below, above = q < lower, q > upper
        stopped = below | above
        any_stopped = _any(stopped)
        if any_stopped:
            q = np.minimum(np.maximum(q, lower), upper)
        into = (below & (v < 0.0)) | (above & (v > 0.0))
        fast = ~into & (np.abs(v) > vmax)
        if _any(into) or _any(fast):
            v, fast = self._joint_impulse(q, v, into, fast, stopped)
        self._count("position", stopped)
        self._count("velocity", fast)
        self._touching = any_stopped or _any(fast)
        return q, v

    def _joint_impulse(self, q: np.ndarray, v: np.ndarray, into: np.ndarray, fast: np.ndarray,
                       stopped: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint-torque impulses that stop the joints moving `into` a stop and bring the
        `fast` ones to their speed limit: v+ = v + M^-1 B lam with v+ at its target on those
        joints. Stopping a joint this way removes 1/2 v' (B' M^-1 B)^-1 v of kinetic energy
        (an inelastic impact). Through M an impulse can push another stopped joint into its
        stop or another joint past its speed: it joins the set, which is solved again.
        Returns the new velocity and the joints held at their speed limit."""
        vmax = self.velocity_limit_rad_s
        minv = self._symmetric(pin.computeMinverse(self.model, self.data, q))
        at_lower, at_upper = q <= self.position_lower_rad, q >= self.position_upper_rad
        v_new = v
        for _ in range(self.model.nv):
            active = into | fast
            target = np.where(fast, np.sign(v_new) * vmax, 0.0)
            idx = np.flatnonzero(active)
            lam = np.linalg.solve(minv[idx][:, idx], target[idx] - v[idx])
            v_new = v + minv[:, idx] @ lam
            v_new[idx] = target[idx]
            pushed = stopped & ~active & ((at_lower & (v_new < 0.0)) | (at_upper & (v_new > 0.0)))
            over = ~active & (np.abs(v_new) > vmax)
            if not (_any(pushed) or _any(over)):
                break
            into, fast = into | pushed, fast | over
        return v_new, fast

    def _count(self, kind: str, now: np.ndarray) -> None:
        """A hit is a joint that reaches its limit (it was not at it the sub-step before)."""
        new = now & ~self._at_limit[kind]
        if _any(new):
            self.limit_hits[kind] += new
            self.new_limit_hits += [(int(i), kind) for i in np.flatnonzero(new)]
        self._at_limit[kind] = now

    def _clear_at_limit(self) -> None:
        for k in LIMIT_KINDS:
            self._at_limit[k][:] = False
        self._touching = False

    # -- outputs ----------------------------------------------------------------------------
    def drive_torque_nm(self, torque_cmd_nm: np.ndarray) -> np.ndarray:
        """What the actuators really apply: Pi * sat(tau) (simulator truth)."""
        return self.direction_gain * self.saturate(torque_cmd_nm)

    def limit_hit_counts(self) -> dict[str, dict[str, int]]:
        """Hits per kind (position stop, velocity clamp) and joint name since the reset."""
        names = self.arms.joint_names
        return {k: {n: int(c) for n, c in zip(names, self.limit_hits[k], strict=True)}
                for k in LIMIT_KINDS}

    def energy_j(self) -> float:
        """Kinetic plus potential energy (rotor inertia included in the kinetic part)."""
        m = self._symmetric(pin.crba(self.model, self.data, self.q_rad))
        kinetic = 0.5 * self.dq_rad_s @ m @ self.dq_rad_s
        return float(kinetic + pin.computePotentialEnergy(self.model, self.data, self.q_rad))


def _any(mask: np.ndarray) -> bool:
    """mask.any() for a few booleans, at a seventh of its cost (no reduction machinery)."""
    return True in mask.tolist()


class _Rk4Work:
    """The RK4 loop's preallocated arrays (MultiArmPlant._rk4_steps).

    Stage i lives in one row (q_i, v_i, a_i): its state x_i = (q_i, v_i) is the row's
    first two thirds and its derivative k_i = (v_i, a_i) the last two, so k_i needs no
    copy of v_i. The step's coefficients are arrays, not floats: an array-array ufunc
    call skips the scalar conversion, and the products are the same bits.
    """

    def __init__(self, nv: int) -> None:
        self.nv = nv
        self.stages = np.zeros((4, 3 * nv))
        self.x = [row[:2 * nv] for row in self.stages]
        self.slopes = [row[nv:] for row in self.stages]
        #: Per stage (q_i, v_i, a_i, k_i), views of its row.
        self.stages_qva = [(row[:nv], row[nv:2 * nv], row[2 * nv:], row[nv:])
                           for row in self.stages]
        self.tau_nm = np.zeros(nv)
        #: (F_v v, F_c tanh(v / eps)) of a stage, one product of (F_v, F_c) with k_i.
        self.products = np.zeros(2 * nv)
        self.viscous_nm, self.coulomb_nm = self.products[:nv], self.products[nv:]
        self.total = np.zeros(2 * nv)
        self.scaled = np.zeros(2 * nv)
        self.gap = np.zeros(2 * nv)
        self.outside = np.zeros(2 * nv, dtype=bool)
        self.two = np.full(2 * nv, 2.0)
        self.h = math.nan
        #: Per stage after the first, x_{i+1} = x + c_i k_i: (c_i, k_i, x_{i+1}, its views).
        self.plan: tuple[tuple, ...] = ()
        self.sixth = self.two

    def set_substep(self, h: float) -> None:
        """The coefficients of a sub-step of h seconds: h/2, h/2, h for the stages, h/6."""
        if h == self.h:
            return
        size = 2 * self.nv
        half = np.full(size, 0.5 * h)
        self.plan = tuple((c, self.slopes[i], self.x[i + 1], self.stages_qva[i + 1])
                          for i, c in enumerate((half, half, np.full(size, h))))
        self.sixth = np.full(size, h / 6.0)
        self.h = h
