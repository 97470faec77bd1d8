"""The controller's knowledge of its drives (dualarm_controller.drives) and the laws under
delayed, quantised, differenced and noisy sensors (issue 14: "laws that hold")."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dualarm_controller.direction.noise import sensor_event_covariance
from dualarm_controller.drives import CommandHistory, DriveSpec, StatePredictor, drive_spec
from dualarm_description.datasheet import JointSensorSpec, SensorConfig
from dualarm_description.model import build_model
from dualarm_msgs_util.config import ConfigError
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.scenario import healthy_faults
from dualarm_sim.sensors import SensorModel
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.runner import law_metrics
from dualarm_study.spec import load_spec

from ..conftest import CONFIG
from ..sim.sensor_descriptions import sensor_description

JOINTS = ["arm1_joint1", "arm1_joint2", "arm1_joint3",
          "arm2_joint1", "arm2_joint2", "arm2_joint3"]
DT_S = 0.01
#: The issue's sensor model: 17-bit encoders, differenced velocity, one period each way.
ISSUE_MODEL = {"encoder_counts_per_rev": 131072, "velocity": "difference",
               "measurement_delay_periods": 1, "actuation_delay_periods": 1}


def _sensors(**default) -> SensorConfig:
    return SensorConfig(seed=3, default=JointSensorSpec(**default))


def test_no_sensors_block_is_ideal():
    spec = drive_spec(None, JOINTS)
    assert spec.ideal and spec.lag_periods == 0 and not spec.any_difference


def test_drive_spec_takes_delays_velocity_source_and_noise_from_the_block():
    spec = drive_spec(_sensors(**ISSUE_MODEL, position_noise_rad=1e-3,
                               velocity_noise_rad_s=0.05), JOINTS)
    assert (spec.measurement_delay_periods, spec.actuation_delay_periods) == (1, 1)
    assert spec.lag_periods == 2 and spec.velocity_difference == (True,) * 6
    count_rad = 2.0 * np.pi / 131072
    assert spec.position_noise_rad[0] == pytest.approx(np.hypot(1e-3, count_rad / np.sqrt(12)))
    assert spec.velocity_noise_rad_s == (0.05,) * 6


def test_joints_with_different_delays_are_refused_naming_the_joint():
    sensors = SensorConfig(default=JointSensorSpec(actuation_delay_periods=1),
                           joints={"arm2_joint3": JointSensorSpec(actuation_delay_periods=2)},
                           source="desc.yaml")
    with pytest.raises(ConfigError, match="arm2_joint3.actuation_delay_periods"):
        drive_spec(sensors, JOINTS)


def test_command_history_pairs_each_motion_with_the_torque_that_caused_it():
    """Commands 1, 2, 3, ... per period; with d = 1, a = 1 (L = 2) at period k the plant
    moves from this measurement to the next under the command of k - 2, a differenced
    velocity's change answers the mean of k - 3 and k - 2, the drive applies k - 1."""
    spec = DriveSpec(1, 1, (True, False), (0.0, 0.0), (0.0, 0.0))
    history = CommandHistory(spec, 2)
    for k in range(1, 6):
        if k == 5:  # before period 5's push: in flight are the commands of 3 and 4
            np.testing.assert_array_equal(history.in_flight()[:, 0], [3.0, 4.0])
            assert history.before_flight()[0] == 2.0
        history.push(np.full(2, float(k)))
    np.testing.assert_array_equal(history.moving_measurement(), [3.0, 3.0])
    np.testing.assert_array_equal(history.paired_with_velocity_change(), [2.5, 3.0])
    np.testing.assert_array_equal(history.acting_now(), [4.0, 4.0])


def test_nothing_is_in_flight_for_ideal_drives():
    history = CommandHistory(drive_spec(None, JOINTS), 6)
    history.push(np.arange(6.0))
    np.testing.assert_array_equal(history.moving_measurement(), np.arange(6.0))
    np.testing.assert_array_equal(history.paired_with_velocity_change(), np.arange(6.0))
    assert history.in_flight().shape == (0, 6)


@pytest.mark.parametrize("velocity", ["plant", "difference"])
def test_prediction_through_the_delays_lands_on_the_true_state(velocity, description):
    """A frictionless plant equal to the nominal model, driven by random torques through a
    one-period delay each way: the state predicted from the delayed reading and the
    commands in flight is the true state when the next command lands (to the error of
    holding M and C dq + G over two periods)."""
    arms = build_model(description)
    plant = MultiArmPlant(arms)
    plant.reset(np.deg2rad([90.0, 10.0, 20.0, 90.0, -10.0, 30.0]))
    plant.apply_faults(healthy_faults(arms.nv, arms.n_arms))  # no friction, no force
    spec = drive_spec(_sensors(measurement_delay_periods=1, actuation_delay_periods=1,
                               velocity=velocity), JOINTS)
    sensor = SensorModel(_sensors(measurement_delay_periods=1, actuation_delay_periods=1,
                                  velocity=velocity), JOINTS, DT_S)
    history = CommandHistory(spec, 6)
    predictor = StatePredictor(spec, DT_S)
    data = arms.model.createData()
    rng = np.random.default_rng(1)
    truth, predicted = [], []
    for k in range(60):
        q_m, dq_m = sensor.measure(plant.q_rad, plant.dq_rad_s)
        m = pin.crba(arms.model, data, q_m)
        m = np.triu(m) + np.triu(m, 1).T
        nle = pin.nonLinearEffects(arms.model, data, q_m, dq_m)
        if k >= 5:
            predicted.append(predictor.predict(q_m, dq_m, m, nle, np.ones(6), history)[0])
        tau = pin.rnea(arms.model, data, plant.q_rad, np.zeros(6), np.zeros(6)) \
            + rng.normal(0.0, 2.0, 6)
        history.push(tau)
        plant.step(sensor.actuate(tau), DT_S)
        truth.append(plant.q_rad.copy())
    # The command of period k lands at k + a = k + 1: the state then is truth[k].
    error = np.abs(np.array(predicted) - np.array(truth[5:]))
    assert error.max() < np.deg2rad(0.01)
    # Without the prediction the law would act on a state two periods old.
    lag = np.abs(np.array(truth[3:-2]) - np.array(truth[5:])).max()
    assert lag > 20 * error.max()


def test_the_sensor_covariance_of_an_event_matches_monte_carlo():
    """The direction estimator's event samples e_i = eps_i - eps_-1 under a differenced,
    noisy position: its covariance model equals the sample covariance of that very
    process (200 000 draws)."""
    sigma_q, sigma_v, n = 1e-3, 0.05, 6
    spec = DriveSpec(0, 0, (True,), (sigma_q,), (sigma_v,))
    acov = spec.velocity_change_autocovariance(DT_S)[0] / DT_S**2  # (rad/s^2)^2, M = 1
    model = sensor_event_covariance(acov, n)
    rng = np.random.default_rng(5)
    draws = 200_000
    p = rng.normal(0.0, sigma_q, (draws, n + 3))
    u = rng.normal(0.0, sigma_v, (draws, n + 3))
    v = np.diff(p, axis=1) / DT_S + u[:, 1:]             # differenced velocity readings
    accel = np.diff(v, axis=1) / DT_S                    # the measured torque per unit M
    e = accel[:, 1:] - accel[:, :1]                      # relative to the event's baseline
    sample = np.cov(e[:, :n], rowvar=False)
    np.testing.assert_allclose(model, sample, rtol=0.03, atol=0.03 * model[0, 0])


@pytest.fixture(scope="module")
def issue_model_logs(tmp_path_factory):
    """The paper study, headless, under the issue's sensor model and under heavy noise."""
    folder = tmp_path_factory.mktemp("drives")
    runs = {}
    for name, default in (("issue", ISSUE_MODEL),
                          ("noisy", {**ISSUE_MODEL, "position_noise_rad": 1e-3,
                                     "velocity_noise_rad_s": 0.05})):
        description = sensor_description(folder, {"seed": 7, "default": default})
        spec = load_spec(CONFIG / "study_paper.yaml", description, CONFIG / "controller.yaml")
        for law in ("proposed", "ssmc", "ssmc_tde"):
            log = HeadlessRunner().run(spec, law)
            runs[name, law] = (log, law_metrics(log, spec))
    return runs


@pytest.mark.parametrize("law", ["proposed", "ssmc", "ssmc_tde"])
def test_every_law_keeps_the_arms_under_the_issue_sensor_model(issue_model_logs, law):
    """17-bit encoders, differenced velocity, one period of delay each way: before the
    delays were known to the laws every one of them lost the arm within 0.5 s."""
    log, metrics = issue_model_logs["issue", law]
    assert log.diverged_at_s is None, log.divergence_reason
    p1, p2 = metrics["phases"][:2]
    assert p1["direction_switches"] == 0 and p2["direction_switches"] == 0


def test_the_proposed_law_recovers_within_the_goals_under_the_issue_sensor_model(
        issue_model_logs):
    _, metrics = issue_model_logs["issue", "proposed"]
    _, ssmc = issue_model_logs["issue", "ssmc"]
    for phase, baseline in zip(metrics["phases"], ssmc["phases"], strict=True):
        assert np.max(phase["rms_error_deg"]) <= np.max(baseline["rms_error_deg"]), phase["name"]
        if phase["direction_change"] and phase["recovery_s"] is not None:
            assert phase["recovery_s"] <= 0.6, phase["name"]
    reversal = [p for p in metrics["phases"] if p["direction_change"]]
    assert all(p["recovery_s"] is not None for p in reversal)


@pytest.mark.parametrize("law", ["proposed", "ssmc", "ssmc_tde"])
def test_no_law_loses_the_arm_under_heavy_sensor_noise(issue_model_logs, law):
    """sigma_q 1e-3 rad, sigma_dq 0.05 rad/s on top of the issue's model."""
    log, metrics = issue_model_logs["noisy", law]
    assert log.diverged_at_s is None, log.divergence_reason
    assert metrics["phases"][0]["direction_switches"] == 0
