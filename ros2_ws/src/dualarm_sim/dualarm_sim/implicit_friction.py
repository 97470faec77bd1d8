"""The implicit friction sub-step of the plant (plant.py): the velocity that minimises a
convex energy, so that friction of any stiffness stays finite and a stuck joint does not
creep.

v+ = argmin 1/2 |u - v_free|_M^2 + h Phi(u), Phi the convex friction potential of
tau_f = F_v q' + F_c tanh(q' / eps) (tau_f = grad Phi). The minimiser cannot gain
kinetic energy (1/2 |v+|_M^2 <= 1/2 |v_free|_M^2 for any coefficients); Newton's
method starts from the better of the viscous solution and a stick-slip guess, and
searches exactly over the kinks where a joint's velocity crosses zero.
"""

from __future__ import annotations

import math

import numpy as np

#: Newton iterations of the implicit friction solve before it settles for its iterate
#: (kinetic energy is still capped); a few suffice, even at eps = 1e-12 rad/s.
FRICTION_NEWTON_MAX_ITER = 50
#: The friction solve has converged when its Newton step is below this (rad/s) ...
FRICTION_STEP_TOL_RAD_S = 1e-12
#: ... or below this fraction of the free velocity.
FRICTION_STEP_RTOL = 1e-12
#: A Newton step whose predicted decrease is below this fraction of the objective is taken
#: whole and ends the solve: F's rounding could not confirm it in a line search.
FRICTION_DECREASE_RTOL = 1e-13


def friction_velocity(m: np.ndarray, v_free: np.ndarray, h: float, fv: np.ndarray,
                      fc: np.ndarray, inv_eps: np.ndarray) -> np.ndarray:
    """The velocity after a sub-step of implicit friction: the minimiser of the convex
    F(u) = 1/2 (u - v_free)' M (u - v_free) + h Phi(u), by Newton's method with an exact
    search over the points where a joint's velocity crosses zero (Coulomb's kink).
    fv, fc and inv_eps are the joints' viscous and Coulomb coefficients and 1 / eps."""
    eps = 1.0 / inv_eps
    base = m + np.diag(h * fv)
    momentum_free = m @ v_free
    u = np.linalg.solve(base, momentum_free)  # exact when there is no Coulomb friction
    if np.any(fc):
        def objective(x: np.ndarray) -> float:
            d = x - v_free
            a = np.abs(x)
            coulomb = a + eps * (np.log1p(np.exp(-2.0 * a * inv_eps)) - math.log(2.0))
            return float(0.5 * d @ m @ d + h * np.sum(0.5 * fv * x * x + fc * coulomb))

        tol = FRICTION_STEP_TOL_RAD_S + FRICTION_STEP_RTOL * float(np.max(np.abs(v_free)))
        value = objective(u)
        scale = float(v_free @ momentum_free)
        guess = stick_slip_guess(momentum_free, base, v_free, h, fc)
        guess_value = objective(guess)
        if guess_value < value:
            u, value = guess, guess_value
        for _ in range(FRICTION_NEWTON_MAX_ITER):
            x = u * inv_eps
            e = np.exp(-2.0 * np.abs(x))
            grad = m @ (u - v_free) + h * (fv * u + fc * np.tanh(x))
            sech2 = 4.0 * e / (1.0 + e) ** 2
            step = -np.linalg.solve(base + np.diag(h * fc * inv_eps * sech2), grad)
            if float(np.max(np.abs(step))) <= tol:
                break
            if -float(grad @ step) <= FRICTION_DECREASE_RTOL * (abs(value) + scale):
                u = u + step  # F's rounding hides so small a decrease: take the step
                break
            crossings = -u / np.where(step != 0.0, step, np.inf)
            ts = sorted(t for t in crossings if 0.0 < t < 1.0) + [1.0]
            best_t, best = 0.0, value
            for t in ts:  # F is convex along the line: stop at the first rise
                f = objective(u + t * step)
                if f >= best:
                    break
                best_t, best = t, f
            if best_t == 0.0:  # no candidate decreases F: halve towards u
                t = ts[0]
                while t > 1e-12:
                    t *= 0.5
                    f = objective(u + t * step)
                    if f < value:
                        best_t, best = t, f
                        break
                if best_t == 0.0:
                    break
            u, value = u + best_t * step, best
    # An inexact minimiser could in principle gain energy: cap it (defence in depth).
    before, after = float(v_free @ m @ v_free), float(u @ m @ u)
    if after > before:
        u = u * math.sqrt(before / after)
    return u

def stick_slip_guess(momentum: np.ndarray, base: np.ndarray, v_free: np.ndarray, h: float,
                     fc: np.ndarray) -> np.ndarray:
    """The eps -> 0 answer for a guessed contact state, Newton's starting point: a joint
    sticks (u = 0) if the friction impulse h F_c could stop it alone, the others slip
    with the full Coulomb torque against their motion."""
    slip = np.abs(momentum) > h * fc
    u = np.zeros_like(v_free)
    if slip.any():
        idx = np.flatnonzero(slip)
        rhs = momentum[idx] - h * fc[idx] * np.sign(v_free[idx])
        u[idx] = np.linalg.solve(base[np.ix_(idx, idx)], rhs)
    return u
