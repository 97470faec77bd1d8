"""SSMC-TDE baseline: its time-delay estimate converges on a constant disturbance, its
gains are read from the controller file, and it runs the paper study to the end."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from dualarm_controller.gains import TDE_FIELDS, load_controller_config
from dualarm_controller.laws import LAWS, NominalDynamics, make_law
from dualarm_msgs_util.config import ConfigError
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.runner import run_laws
from dualarm_study.spec import load_spec

from ..conftest import CONFIG

RATE_HZ = 100.0
#: The test plant integrates each control period in this many explicit sub-steps.
SUBSTEPS = 10
#: A constant torque the law does not know, per joint (N*m): a tool weight, a bias.
OFFSET_NM = np.array([2.0, -5.0, 3.0, -1.5, 4.0, -2.5])


def _gains(nominal_arms, **kw):
    return load_controller_config(CONFIG / "controller.yaml", nominal_arms.n_arms,
                                  nominal_arms.n_joints, **kw).gains


def _run_offset_plant(nominal_arms, periods: int, direction_mode: str = "robust"):
    """The nominal model itself plus OFFSET_NM as the plant, holding q_d = q(0): per
    period the law's TDE estimate H_hat and the true H = C dq + G - offset."""
    dt = 1.0 / RATE_HZ
    gains = _gains(nominal_arms, direction_mode=direction_mode)
    law = make_law("ssmc_tde", nominal_arms, gains, dt)
    truth = NominalDynamics(nominal_arms)
    q = np.array([np.pi / 2, 0.3, -0.4] * 2)
    dq = np.zeros(6)
    q_d, zero = q.copy(), np.zeros(6)
    law.reset(q, dq)
    errors, estimate_err, accel_err = [], [], []
    for _ in range(periods):
        tau = law.compute(q, dq, q_d, zero, zero)
        m, nle = truth.evaluate(q, dq)
        estimate_err.append(np.abs(law.h_hat - (nle - OFFSET_NM)).max())
        accel_err.append(np.abs(law.internals["eso_disturbance"]
                                - np.linalg.solve(m, OFFSET_NM)).max())
        for _ in range(SUBSTEPS):
            m, nle = truth.evaluate(q, dq)
            ddq = np.linalg.solve(m, tau + OFFSET_NM - nle)
            dq = dq + ddq * dt / SUBSTEPS
            q = q + dq * dt / SUBSTEPS
        errors.append(np.abs(q - q_d).max())
    return np.array(errors), np.array(estimate_err), np.array(accel_err)


@pytest.mark.parametrize("mode", ["robust", "paper"])
def test_tde_estimate_converges_on_a_constant_disturbance(nominal_arms, mode):
    errors, est, accel = _run_offset_plant(nominal_arms, 200, mode)
    # First period: no history, H_hat is the model's C dq + G, off by the whole offset.
    assert est[0] == pytest.approx(np.abs(OFFSET_NM).max(), rel=1e-9)
    # From then on it has the offset: within 2 % of it after 0.1 s, and it stays there.
    assert est[10:].max() < 0.02 * np.abs(OFFSET_NM).max()
    # In the ESO's units the reported estimate is M^-1 offset.
    assert accel[10:].max() < 0.02 * np.abs(np.linalg.solve(
        NominalDynamics(nominal_arms).evaluate(np.array([np.pi / 2, 0.3, -0.4] * 2),
                                               np.zeros(6))[0], OFFSET_NM)).max()
    # With the disturbance cancelled the joints return to q_d and stay.
    assert errors.max() < np.deg2rad(0.5)
    assert errors[-50:].max() < np.deg2rad(0.02)


def test_ssmc_without_tde_keeps_an_offset_error(nominal_arms):
    """The same plant under `ssmc` (no estimate): the error the offset leaves is what
    the TDE removes, so the test above measures the estimate, not the surface gains."""
    dt = 1.0 / RATE_HZ
    law = make_law("ssmc", nominal_arms, _gains(nominal_arms), dt)
    truth = NominalDynamics(nominal_arms)
    q = np.array([np.pi / 2, 0.3, -0.4] * 2)
    dq, q_d, zero = np.zeros(6), q.copy(), np.zeros(6)
    law.reset(q, dq)
    for _ in range(200):
        tau = law.compute(q, dq, q_d, zero, zero)
        for _ in range(SUBSTEPS):
            m, nle = truth.evaluate(q, dq)
            dq = dq + np.linalg.solve(m, tau + OFFSET_NM - nle) * dt / SUBSTEPS
            q = q + dq * dt / SUBSTEPS
    assert np.abs(q - q_d).max() > np.deg2rad(0.5)


def test_tde_gains_from_the_controller_file(nominal_arms, tmp_path):
    assert "ssmc_tde" in LAWS
    gains = _gains(nominal_arms).tde
    assert gains.k_s.shape == (6,) and np.all(gains.k_s > 0)
    data = yaml.safe_load((CONFIG / "controller.yaml").read_text())
    tuned = data["controller"]["ros__parameters"]["gains"]["tuned"]
    tuned["ssmc_tde"]["k"] = [4.0, 5.0, 6.0]
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    read = load_controller_config(path, 2, 3).gains.tde
    assert read.k_s.tolist() == [4.0, 5.0, 6.0] * 2


@pytest.mark.parametrize("missing", [None, *TDE_FIELDS])
def test_tde_gains_are_required_in_each_gain_set(tmp_path, missing):
    """A gain set without its `ssmc_tde` section, or a section without one of its gains,
    is an error naming the field: the gains of a study have no default in code."""
    data = yaml.safe_load((CONFIG / "controller.yaml").read_text())
    tuned = data["controller"]["ros__parameters"]["gains"]["tuned"]
    if missing is None:
        del tuned["ssmc_tde"]
    else:
        del tuned["ssmc_tde"][missing]
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_controller_config(path, 2, 3)
    field = "gains.tuned.ssmc_tde" + (f".{missing}" if missing else "")
    assert info.value.field == field and "missing" in info.value.message
    assert str(path) in str(info.value)


@pytest.mark.parametrize("section, field", [
    ({"k": [-1.0]}, "gains.tuned.ssmc_tde.k[0]"),
    ({"phi": [0.0]}, "gains.tuned.ssmc_tde.phi[0]"),
    ({"eta": [-0.1]}, "gains.tuned.ssmc_tde.eta[0]"),
    ({"k": [1.0, 2.0]}, "gains.tuned.ssmc_tde.k"),
    ({"lambda": [1.0]}, "gains.tuned.ssmc_tde.lambda"),
])
def test_bad_tde_gains_name_the_field(tmp_path, section, field):
    data = yaml.safe_load((CONFIG / "controller.yaml").read_text())
    data["controller"]["ros__parameters"]["gains"]["tuned"]["ssmc_tde"].update(section)
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_controller_config(path, 2, 3)
    assert info.value.field == field and str(path) in str(info.value)


def test_paper_study_with_ssmc_tde_runs_to_the_end(tmp_path):
    metrics = run_laws(load_spec(), ["ssmc_tde"], HeadlessRunner(), tmp_path, figures=False)
    run = metrics["ssmc_tde"]
    assert run["divergence_reason"] is None
    assert metrics["meta"]["controllers"] == ["ssmc_tde"]
    assert "ssmc_tde" in (tmp_path / "report.md").read_text()
