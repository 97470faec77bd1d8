"""The hold policy's stability check: the closed-form radius of the sampled PD loop, its
known cases, and its verdict against the real Pinocchio plant held by SimulatorCore."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from dualarm_description.model import build_model
from dualarm_msgs_util.errors import ConfigError
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.safe_action import (
    HOLD_KD_NM_S_RAD,
    HOLD_KP_NM_RAD,
    SafeSettings,
    check_hold_stability,
    hold_radius_limit,
    hold_spectral_radius,
    smallest_joint_inertia_kgm2,
)
from dualarm_sim.simulator import SimulatorCore

Q0_RAD = np.deg2rad([90.0, 10.0, -20.0, 90.0, 10.0, -20.0])
PERIOD_S = 0.01


def sampled_radius(kp: float, kd: float, period_s: float, m: float) -> float:
    """The same loop built independently: one period of m e'' = u integrated with many
    small explicit steps (exact enough for a double integrator under constant u)."""
    steps = 20_000
    h = period_s / steps
    columns = []
    for start in ([1.0, 0.0], [0.0, 1.0]):
        e, de = start
        u = -kp * e - kd * de  # held over the whole period
        for _ in range(steps):
            e += h * de + 0.5 * h * h * u / m
            de += h * u / m
        columns.append([e, de])
    return float(np.max(np.abs(np.linalg.eigvals(np.array(columns).T))))


@pytest.mark.parametrize("kp, kd, period_s, m", [
    (400.0, 10.0, 0.01, 0.11), (400.0, 10.0, 0.1, 0.11), (50.0, 2.0, 0.005, 1.3),
    (400.0, 0.0, 0.01, 0.11), (2000.0, 25.0, 0.01, 0.2)])
def test_the_closed_form_matches_a_sub_stepped_period(kp, kd, period_s, m):
    assert hold_spectral_radius(kp, kd, period_s, m) == pytest.approx(
        sampled_radius(kp, kd, period_s, m), rel=1e-6)


def test_the_limit_is_a_decay_rate_in_time():
    assert hold_radius_limit(100.0) == pytest.approx(0.99, abs=1e-4)
    assert hold_radius_limit(10.0) == pytest.approx(math.exp(-0.1))
    assert hold_radius_limit(100.0) ** 100 == pytest.approx(hold_radius_limit(1000.0) ** 1000)


def test_known_cases():
    # No gains: the error's rate is kept for ever (a Jordan block at 1).
    assert hold_spectral_radius(0.0, 0.0, PERIOD_S, 0.1) == pytest.approx(1.0)
    # Damping alone: a position error stays, radius 1, whatever the damping.
    assert hold_spectral_radius(0.0, 5.0, PERIOD_S, 0.1) == pytest.approx(1.0)
    # No damping: the continuous loop would be a marginal oscillator, but the held torque
    # lags, so the sampled one grows: |z|^2 = det = 1 + Kp T^2 / (2 m).
    assert hold_spectral_radius(400.0, 0.0, PERIOD_S, 0.1) == pytest.approx(
        math.sqrt(1.0 + 400.0 * PERIOD_S**2 / 0.2))
    # Critical damping of the sampled loop (deadbeat): a = 1, b = 1.5 give z^2 = 0.
    m = 0.1
    kp, kd = m / PERIOD_S**2, 1.5 * m / PERIOD_S
    assert hold_spectral_radius(kp, kd, PERIOD_S, m) < 1e-6
    # Jury's edges: Kd T = 2 m and Kp T = 2 Kd are on the unit circle.
    assert hold_spectral_radius(100.0, 2.0 * m / PERIOD_S, PERIOD_S, m) == pytest.approx(1.0)
    assert hold_spectral_radius(2.0 * 10.0 / PERIOD_S, 10.0, PERIOD_S, 1.0) == pytest.approx(
        1.0)


@pytest.mark.parametrize("kwargs, culprit", [
    ({"kp_nm_rad": -1.0}, "kp_nm_rad"), ({"kd_nm_s_rad": math.nan}, "kd_nm_s_rad"),
    ({"period_s": 0.0}, "period_s"), ({"inertia_kgm2": -0.1}, "inertia_kgm2")])
def test_bad_input_names_the_culprit(kwargs, culprit):
    """Its callers pass checked values: a bad one breaks its contract, a ValueError."""
    args = {"kp_nm_rad": 400.0, "kd_nm_s_rad": 10.0, "period_s": 0.01, "inertia_kgm2": 0.1}
    with pytest.raises(ValueError, match=culprit):
        hold_spectral_radius(**{**args, **kwargs})


def test_the_defaults_hold_at_100_hz_and_not_at_10_hz(plant_arms):
    m = smallest_joint_inertia_kgm2(plant_arms, Q0_RAD)
    assert 0.1 <= m < 0.13  # the rotor inertia (0.1) plus what the lightest mode carries
    assert check_hold_stability(SafeSettings(), 100.0, m) < 0.6
    assert hold_spectral_radius(HOLD_KP_NM_RAD, HOLD_KD_NM_S_RAD, 0.1, m) > 1.0
    with pytest.raises(ConfigError) as refused:  # the gains and the rate are a user's
        check_hold_stability(SafeSettings(), 10.0, m)
    line = str(refused.value)
    assert "\n" not in line
    for name in ("hold_kp_nm_rad = 400", "hold_kd_nm_s_rad = 10", "rate_hz = 10",
                 "spectral radius 2", "must be < 0.9048"):
        assert name in line, line
    # A fast rate shrinks the error little per period but quickly per second: accepted.
    assert 0.99 < check_hold_stability(SafeSettings(), 10_000.0, m) < hold_radius_limit(
        10_000.0)
    # Gains too soft to hold: a position error decays slower than 1/s.
    with pytest.raises(ConfigError, match="hold_kp_nm_rad = 0.01"):
        check_hold_stability(SafeSettings(hold_kp_nm_rad=0.01), 100.0, m)
    # Only a hold uses the gains: brake and zero are never refused for them ...
    assert check_hold_stability(SafeSettings(safe_action="zero"), 10.0, m) > 1.0
    assert check_hold_stability(SafeSettings(safe_action="brake", safe_damping_nm_s_rad=1.0),
                                10.0, m) > 1.0
    # ... but a brake needs D T < 2 m: the default 5 N*m*s/rad is unstable at 10 Hz.
    with pytest.raises(ConfigError, match="brake .* unstable"):
        check_hold_stability(SafeSettings(safe_action="brake"), 10.0, m)


def test_the_eigenvalue_bound_is_below_every_diagonal_entry(plant_arms):
    """Why eigenvalues: the lightest mode is lighter than the lightest joint's diagonal."""
    data = plant_arms.model.createData()
    mass = pin.crba(plant_arms.model, data, Q0_RAD)
    mass = np.triu(mass) + np.triu(mass, 1).T
    bound = smallest_joint_inertia_kgm2(plant_arms, Q0_RAD)
    assert bound <= float(np.linalg.eigvalsh(mass)[0]) + 1e-12
    assert bound < float(np.min(np.diag(mass)))


def hold_speeds_rad_s(description, settings: SafeSettings, period_ns: int,
                      periods: int = 400) -> tuple[float, float]:
    """Hold the real plant at Q0 for `periods` (the plant's mass error is the
    disturbance): the largest joint speed over the first 20 periods and the last 20."""
    core = SimulatorCore(MultiArmPlant(build_model(description, plant=True)), period_ns,
                         5.0, Q0_RAD, safe=settings, nominal=build_model(description))
    speeds = []
    for _ in range(periods):
        core.step(use_command=False)
        speeds.append(float(np.max(np.abs(core.plant.dq_rad_s))))
    return max(speeds[:20]), max(speeds[-20:])


@pytest.mark.parametrize("edge, factor", [
    ("kd", 0.95), ("kd", 1.05), ("kp", 0.9), ("kp", 1.1)])
def test_the_verdict_agrees_with_the_real_plant(description, plant_arms, edge, factor):
    """Just inside either of Jury's edges the plant settles; just outside it shakes."""
    m = smallest_joint_inertia_kgm2(plant_arms, Q0_RAD)
    if edge == "kd":  # Kd T = 2 m
        settings = SafeSettings(hold_kd_nm_s_rad=factor * 2.0 * m / PERIOD_S)
    else:  # Kp T = 2 Kd
        settings = SafeSettings(hold_kp_nm_rad=factor * 2.0 * HOLD_KD_NM_S_RAD / PERIOD_S)
    radius = hold_spectral_radius(settings.hold_kp_nm_rad, settings.hold_kd_nm_s_rad,
                                  PERIOD_S, m)
    first, last = hold_speeds_rad_s(description, settings, int(PERIOD_S * 1e9))
    if factor < 1.0:  # decays (slowly near Kp T = 2 Kd, where every mode nears 1)
        assert radius < 1.0 and last < 0.1 * first, (radius, first, last)
    else:  # grows until the effort limits cap it
        assert radius > 1.0 and last > 0.5, (radius, first, last)


def test_the_defaults_at_10_hz_shake_the_real_plant(description):
    assert hold_speeds_rad_s(description, SafeSettings(), 100_000_000, 40)[1] > 0.5
    assert hold_speeds_rad_s(description, SafeSettings(), 10_000_000)[1] < 1e-6
