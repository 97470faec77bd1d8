"""ESO convergence on known disturbances; Nussbaum gain behaviour on a one-joint toy."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_controller.eso import ExtendedStateObserver, eso_matrices, expm
from dualarm_controller.nussbaum import NussbaumGain, nussbaum


def test_expm_matches_the_closed_form_of_a_rotation():
    theta = 2.3
    a = np.array([[0.0, -theta], [theta, 0.0]])
    expected = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    np.testing.assert_allclose(expm(a), expected, atol=1e-12)


def test_eso_discretisation_is_stable_at_the_paper_rate():
    ad, _ = eso_matrices(100.0, 0.01)  # omega0 dt = 1, where forward Euler fails
    # A triple pole at -omega0 maps to exp(-omega0 dt) (eigvals of a triple root: ~1e-4).
    assert np.max(np.abs(np.linalg.eigvals(ad))) == pytest.approx(np.exp(-1.0), rel=1e-3)


def _simulate_double_integrator(disturbance, omega0=30.0, dt=0.01, seconds=3.0, substeps=20):
    """A unit-mass joint q'' = u + d(t) with known input u; returns (t, x3_hat, d)."""
    eso = ExtendedStateObserver(1, omega0, dt)
    q, dq = np.zeros(1), np.zeros(1)
    eso.reset(q, dq)
    ts, est, true = [], [], []
    for k in range(int(seconds / dt)):
        t = k * dt
        u = np.array([np.sin(1.3 * t)])  # the model-explained part, known to the ESO
        ts.append(t)
        est.append(eso.disturbance[0])
        true.append(disturbance(t))
        eso.update(q, dq, u)
        h = dt / substeps
        for i in range(substeps):
            ti = t + i * h
            ddq = u + disturbance(ti)
            q = q + h * dq + 0.5 * h * h * ddq
            dq = dq + h * ddq
    return np.array(ts), np.array(est), np.array(true)


def test_eso_is_exact_on_a_ramp_and_unbiased_by_speed():
    """q = v t with u = 0: x2 -> v and x3 -> 0 (holding q instead would bias x3 by ~-0.22 v)."""
    eso = ExtendedStateObserver(1, 30.0, 0.01)
    eso.reset(np.zeros(1))
    for k in range(500):
        eso.update(np.array([3.0 * k * 0.01]), np.array([3.0]), np.zeros(1))
    np.testing.assert_allclose(eso.x_hat[:, 0], [15.0, 3.0, 0.0], atol=1e-8)


def test_eso_converges_to_a_constant_disturbance():
    t, est, true = _simulate_double_integrator(lambda _t: 2.5)
    settled = t > 1.0
    assert np.max(np.abs(est[settled] - true[settled])) < 0.01 * 2.5


def test_eso_tracks_a_sinusoidal_disturbance_like_the_continuous_observer():
    """d = A sin(w t): x3 must follow the continuous ESO's response w0^3 / (s + w0)^3."""
    amp, w, w0 = 1.5, np.pi, 30.0
    t, est, _ = _simulate_double_integrator(lambda tt: amp * np.sin(w * tt), omega0=w0,
                                            seconds=6.0)
    h = w0**3 / (1j * w + w0) ** 3
    expected = amp * abs(h) * np.sin(w * t + np.angle(h))
    settled = t > 2.0
    err = np.max(np.abs(est[settled] - expected[settled]))
    assert err < 0.01 * amp, f"ESO deviates {err:.4f} from the continuous observer"


def test_nussbaum_function_properties():
    z = np.linspace(-3.0, 3.0, 61)
    np.testing.assert_allclose(nussbaum(z), nussbaum(-z))
    assert nussbaum(np.zeros(1))[0] == 1.0
    assert nussbaum(np.array([2.0]))[0] < 0.0  # cos(pi) = -1: the reversed lobe
    assert np.isfinite(nussbaum(np.array([26.0]))[0])


def test_nussbaum_gain_flags_overflow_instead_of_inf():
    gain = NussbaumGain(1, sigma=1.0, dt_s=0.01, zeta_limit=26.0)
    gain.update(np.array([1e6]), np.array([1e6]))
    assert gain.overflowed
    assert np.all(np.isfinite(gain.gain))


def test_nussbaum_gain_turns_negative_after_a_reversed_actuator():
    """One joint, first-order toy x' = b u with b = -1 unknown; u = N(zeta) (-k x)."""
    dt, k, sigma = 1e-3, 2.0, 1.0
    gain = NussbaumGain(1, sigma=sigma, dt_s=dt)
    x, b = np.array([0.5]), -1.0
    history = []
    for _ in range(20000):
        u0 = -k * x  # nominal law assuming b = +1
        u = gain.gain * u0
        gain.update(x, u0)  # zeta' = sigma s u0 with s = x
        x = x + dt * b * u
        history.append((float(gain.zeta[0]), float(gain.gain[0])))
    zetas = np.array([h[0] for h in history])
    assert np.ptp(zetas) > 0.5, "zeta must move after the reversal"
    assert history[-1][1] < 0.0, "N(zeta) must settle with the sign of the true direction"
    assert abs(x[0]) < 1e-2
    assert not gain.overflowed
