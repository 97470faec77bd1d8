"""The sensor model (dualarm_sim.sensors): quantisation, velocity by differences, noise,
both delays, the `sensors` block of the description, and the headless loop with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from dualarm_controller.laws import ComputedTorqueLaw
from dualarm_description.datasheet import JointSensorSpec, SensorConfig
from dualarm_description.model import build_model, load_description
from dualarm_msgs_util.config import ConfigError
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.sensors import IdealSensor, SensorModel, make_sensor
from dualarm_sim.simulator import SimulatorCore
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.runner import law_metrics
from dualarm_study.spec import load_spec

from ..conftest import CONFIG
from ..graph.scenarios import no_reversal_scenario, short_scenario
from .sensor_descriptions import ISSUE_BLOCK, NOISY, sensor_description

JOINTS = ["arm1_joint1", "arm1_joint2", "arm1_joint3",
          "arm2_joint1", "arm2_joint2", "arm2_joint3"]
DT_S = 0.01


def _model(**spec) -> SensorModel:
    return SensorModel(SensorConfig(seed=3, default=JointSensorSpec(**spec)), JOINTS, DT_S)


def test_quantisation_and_difference_velocity_are_exact_on_a_known_signal():
    counts = 4096
    res = 2.0 * np.pi / counts
    sensor = _model(encoder_counts_per_rev=counts, velocity="difference")
    rng = np.random.default_rng(0)
    n_prev = None
    for k in range(200):
        n = np.array([k - 50, 3 * k, -2 * k, 7, k * k % 97, -k])  # whole counts
        within = rng.uniform(-0.49, 0.49, 6) * res  # less than half a count off
        q, dq = sensor.measure(n * res + within, np.full(6, 123.0))
        np.testing.assert_array_equal(q, n * res)
        expected = np.zeros(6) if n_prev is None else (n * res - n_prev * res) / DT_S
        np.testing.assert_array_equal(dq, expected)
        n_prev = n


def test_plant_velocity_and_no_quantisation_pass_the_truth():
    sensor = _model(velocity="plant")
    q, dq = np.linspace(-1, 1, 6), np.linspace(2, 3, 6)
    out_q, out_dq = sensor.measure(q, dq)
    np.testing.assert_array_equal(out_q, q)
    np.testing.assert_array_equal(out_dq, dq)


def test_measurement_delay_per_joint_is_exact():
    delays = [0, 1, 2, 5, 0, 3]
    config = SensorConfig(joints={j: JointSensorSpec(measurement_delay_periods=d)
                                  for j, d in zip(JOINTS, delays, strict=True)})
    sensor = SensorModel(config, JOINTS, DT_S)
    signal = [np.full(6, float(k)) + np.arange(6) * 0.1 for k in range(20)]
    for k, q in enumerate(signal):
        out_q, out_dq = sensor.measure(q, -q)
        for j, d in enumerate(delays):
            source = signal[max(k - d, 0)]  # before the line fills: the first reading
            assert out_q[j] == source[j] and out_dq[j] == -source[j]


def test_actuation_delay_per_joint_is_exact_and_starts_at_zero():
    delays = [1, 1, 0, 2, 1, 4]
    config = SensorConfig(joints={j: JointSensorSpec(actuation_delay_periods=d)
                                  for j, d in zip(JOINTS, delays, strict=True)})
    sensor = SensorModel(config, JOINTS, DT_S)
    commands = [np.full(6, k + 1.0) * (1 + np.arange(6)) for k in range(15)]
    for k, command in enumerate(commands):
        applied = sensor.actuate(command)
        for j, d in enumerate(delays):
            assert applied[j] == (commands[k - d][j] if k >= d else 0.0)
    sensor.reset()
    assert np.all(sensor.actuate(commands[0])[np.array(delays) > 0] == 0.0)


def test_noise_statistics_hold_for_the_seed():
    sigma_q, sigma_dq, samples = 1e-3, 0.05, 10_000
    q0, dq0 = np.linspace(0.1, 0.6, 6), np.linspace(-0.2, 0.3, 6)

    def draw(seed: int) -> tuple[np.ndarray, np.ndarray]:
        config = SensorConfig(seed=seed, default=JointSensorSpec(
            position_noise_rad=sigma_q, velocity_noise_rad_s=sigma_dq))
        sensor = SensorModel(config, JOINTS, DT_S)
        rows = [sensor.measure(q0, dq0) for _ in range(samples)]
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])

    q, dq = draw(7)
    for values, truth, sigma in ((q, q0, sigma_q), (dq, dq0, sigma_dq)):
        err = values - truth
        # Mean within 4 standard errors, std within 4 % (its standard error is 0.7 %).
        assert np.all(np.abs(err.mean(axis=0)) < 4 * sigma / np.sqrt(samples))
        assert np.all(np.abs(err.std(axis=0) / sigma - 1.0) < 0.04)
        # Joints and the two channels are independent.
        assert np.abs(np.corrcoef(err.T)[np.triu_indices(6, 1)]).max() < 0.05
    assert np.abs(np.corrcoef((q - q0)[:, 0], (dq - dq0)[:, 0])[0, 1]) < 0.05
    q_again, dq_again = draw(7)
    np.testing.assert_array_equal(q, q_again)
    np.testing.assert_array_equal(dq, dq_again)
    assert not np.array_equal(q, draw(8)[0])


def test_reset_replays_the_same_numbers():
    sensor = _model(position_noise_rad=1e-3, encoder_counts_per_rev=131072,
                    velocity="difference", measurement_delay_periods=1)
    first = [sensor.measure(np.full(6, 0.01 * k), np.zeros(6)) for k in range(50)]
    sensor.reset()
    again = [sensor.measure(np.full(6, 0.01 * k), np.zeros(6)) for k in range(50)]
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


def test_the_issue_schema_parses_with_per_joint_override(tmp_path):
    path = sensor_description(tmp_path, yaml.safe_load(ISSUE_BLOCK))
    desc = load_description(path)
    specs = desc.sensors.for_joints(build_model(desc).joint_names)
    assert desc.sensors.seed == 7
    expected = JointSensorSpec(131072, 0.0, "difference", 0.0, 1, 1)
    assert specs[0] == specs[2] == specs[3] == expected
    assert specs[1] == JointSensorSpec(131072, 1.0e-4, "difference", 0.0, 1, 1)
    assert isinstance(make_sensor(desc.sensors, JOINTS, DT_S), SensorModel)
    assert load_description(CONFIG / "dualarm.yaml").sensors is None
    assert isinstance(make_sensor(None, JOINTS, DT_S), IdealSensor)


@pytest.mark.parametrize("block, field, words", [
    ({"default": {"velocity": "encoder"}}, "description.sensors.default.velocity",
     "difference, plant"),
    ({"default": {"position_noise_rad": -1e-3}},
     "description.sensors.default.position_noise_rad", ">= 0"),
    ({"default": {"encoder_counts_per_rev": 4096.5}},
     "description.sensors.default.encoder_counts_per_rev", "whole number"),
    ({"default": {"measurement_delay_periods": 1e9}},
     "description.sensors.default.measurement_delay_periods", "<= 1000"),
    ({"default": {"actuation_delay_periods": "one"}},
     "description.sensors.default.actuation_delay_periods", "expected a number"),
    ({"default": {"noise": 0.1}}, "description.sensors.default.noise", "unknown field"),
    ({"seed": -1}, "description.sensors.seed", ">= 0"),
    ({"arm1_joint2": {"velocity_noise_rad_s": float("nan")}},
     "description.sensors.arm1_joint2.velocity_noise_rad_s", "finite"),
    ({"arm3_joint1": {"position_noise_rad": 1e-4}}, "description.sensors.arm3_joint1",
     "unknown joint"),
    ({"default": [1, 2]}, "description.sensors.default", "expected a mapping"),
])
def test_bad_sensor_blocks_name_file_and_field(tmp_path, block, field, words):
    path = sensor_description(tmp_path, block)
    with pytest.raises(ConfigError) as info:
        build_model(load_description(path))
    assert info.value.field == field and info.value.source == str(path)
    assert words in info.value.message


def _headless_log(tmp_path: Path, sensors: dict | None, law: str = "proposed",
                  name: str = "dualarm.yaml", scenario: Path | None = None):
    spec = load_spec(scenario or short_scenario(tmp_path, duration_s=4.0),
                     sensor_description(tmp_path, sensors, name))
    log = HeadlessRunner().run(spec, law)
    metrics = law_metrics(log, spec)
    return log, {k: v for k, v in metrics.items() if k not in ("wall_time_s", "realtime_factor")}


def test_an_ideal_sensors_block_changes_nothing(tmp_path):
    """Every field ideal (the defaults) must give today's run bit for bit."""
    _, without = _headless_log(tmp_path, None)
    _, ideal = _headless_log(tmp_path, {"seed": 5, "default": {
        "encoder_counts_per_rev": 0, "velocity": "plant", "measurement_delay_periods": 0,
        "actuation_delay_periods": 0}}, name="ideal.yaml")
    assert without == ideal


def test_headless_run_with_sensors_is_reproducible_and_logs_the_truth(tmp_path, monkeypatch):
    scenario = no_reversal_scenario(tmp_path)
    given: list[np.ndarray] = []
    compute = ComputedTorqueLaw.compute

    def recording(self, q, *args):
        given.append(np.array(q))
        return compute(self, q, *args)

    monkeypatch.setattr(ComputedTorqueLaw, "compute", recording)
    log, first = _headless_log(tmp_path, NOISY, "ctc", scenario=scenario)
    seen = np.array(given)  # the q the law was given
    _, second = _headless_log(tmp_path, NOISY, "ctc", "again.yaml", scenario)
    assert first == second
    _, other = _headless_log(tmp_path, {**NOISY, "seed": 8}, "ctc", "other.yaml", scenario)
    assert other != first
    assert first["divergence_reason"] is None
    # The law saw the delayed, quantised, noisy reading; the log (and so the metrics)
    # keeps the truth: a period's motion, half a count and the noise separate them.
    step = np.abs(np.diff(log.q_rad, axis=0)).max()
    assert np.abs(seen[1:] - log.q_rad[:-1]).max() < np.pi / 131072 + 6 * 1e-4
    assert np.abs(seen - log.q_rad).max() > 0.5 * step


def test_simulator_core_publishes_the_reading_and_applies_the_delayed_command(tmp_path):
    desc = load_description(sensor_description(tmp_path, NOISY))
    plant_arms = build_model(desc, plant=True)
    q0 = np.array([np.pi / 2, 0.2, -0.3] * 2)
    core = SimulatorCore(MultiArmPlant(plant_arms), 10_000_000, 1.0, q0)
    names = plant_arms.joint_names
    reference = SensorModel(desc.sensors, names, DT_S)
    q, dq = reference.measure(q0, np.zeros(6))
    np.testing.assert_array_equal(core.measured_q_rad, q)
    commands = [np.full(6, 0.5 * (k + 1)) for k in range(4)]
    for k, command in enumerate(commands):
        truth = (core.plant.q_rad.copy(), core.plant.dq_rad_s.copy())
        core.offer_command(names, command, core.t_ns)
        result = core.step()
        # Lockstep: it advanced on this answer but applied the one before (zeros first).
        np.testing.assert_array_equal(result.torque_nm, commands[k - 1] if k else 0.0)
        np.testing.assert_array_equal(core.reported_effort_nm(), result.torque_nm)
        np.testing.assert_array_equal(result.q_rad, truth[0])
        q, dq = reference.measure(core.plant.q_rad, core.plant.dq_rad_s)
        np.testing.assert_array_equal(core.measured_q_rad, q)
        np.testing.assert_array_equal(core.measured_dq_rad_s, dq)
        assert not np.array_equal(core.measured_q_rad, core.plant.q_rad)
