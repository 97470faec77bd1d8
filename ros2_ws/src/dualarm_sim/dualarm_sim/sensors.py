"""Joint sensors and drive delays like a real arm's: what the controller measures, and
when its command reaches the motor.

Configured by the description's `sensors` block (config/dualarm.yaml shows it; a
per-joint entry overrides `default`, a field left out is ideal). Per joint and period:

- position: the true q plus N(0, position_noise_rad), read by an encoder of
  `encoder_counts_per_rev` counts (rounded to the nearest count, so the error is at
  most half a count; 0: not quantised). Noise comes first: the reading stays on the
  count grid, as a drive reports it.
- velocity: `difference`, the backward difference of that quantised position over the
  control period (what a drive without a velocity sensor reports), or `plant`, the
  true dq; either plus N(0, velocity_noise_rad_s). The first `difference` sample has
  no predecessor and reads 0 (the study starts at rest).
- measurement delay d: the state published at period k is the reading taken at k - d;
  before the line has filled it repeats the first reading (the arm is at rest then).
- actuation delay a: the torque applied over period k is the command received at k - a.
  In lockstep the simulator still advances when the answer to the current state
  arrives; it just applies the command from a periods earlier. Before a commands have
  arrived the drive applies zero torque: it has received nothing yet, and zero is what
  every path (headless, the node in both modes) can apply alike without the node's
  safe-action settings. The safe action itself acts at the drive, without delay; while
  it is in force its torque is what enters the line.

Random numbers come from one numpy Generator seeded with `seed` and drawn the same way
every period (position noise, then velocity noise, for every joint), so the same seed
gives bit-identical readings headless and over the graph. Without a `sensors` block
`make_sensor` returns IdealSensor, which hands the truth through unchanged.

Pure: no middleware. SimulatorCore (simulator.py) and the headless closed loop
(dualarm_study.closed_loop.run_study) both apply it, so the two paths cannot drift apart.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from dualarm_description.datasheet import SensorConfig


class IdealSensor:
    """No `sensors` block: the exact state, undelayed, and the command as it is."""

    ideal = True

    def reset(self) -> None:
        """Nothing to forget."""

    def measure(self, q_rad: np.ndarray, dq_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return q_rad, dq_rad_s

    def actuate(self, command_nm: np.ndarray) -> np.ndarray:
        return command_nm


class SensorModel:
    """Encoders, velocity estimate, noise and both delays of every joint (module doc)."""

    ideal = False

    def __init__(self, config: SensorConfig, joint_names: list[str], period_s: float) -> None:
        if period_s <= 0.0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        specs = config.for_joints(list(joint_names))
        self.config = config
        self.period_s = float(period_s)
        self.nv = len(specs)
        counts = np.array([s.encoder_counts_per_rev for s in specs], dtype=float)
        self.quantised = counts > 0
        #: One count (rad) per joint; 1 where not quantised (unused there).
        self.resolution_rad = np.where(self.quantised, 2.0 * np.pi / np.maximum(counts, 1.0),
                                       1.0)
        self.position_noise_rad = np.array([s.position_noise_rad for s in specs])
        self.velocity_noise_rad_s = np.array([s.velocity_noise_rad_s for s in specs])
        self.difference = np.array([s.velocity == "difference" for s in specs])
        self.measurement_delay = np.array([s.measurement_delay_periods for s in specs])
        self.actuation_delay = np.array([s.actuation_delay_periods for s in specs])
        self._joint = np.arange(self.nv)
        #: The common delay of every joint, or None when they differ: one stored reading or
        #: command is then the answer, without stacking the line (the same values).
        self._common_measurement_delay = _common(self.measurement_delay)
        self._common_actuation_delay = _common(self.actuation_delay)
        self._all_quantised = bool(self.quantised.all())
        self._all_difference = bool(self.difference.all())
        self.reset()

    def reset(self) -> None:
        """Back to the start: the seed's first numbers, empty delay lines."""
        self.rng = np.random.default_rng(self.config.seed)
        self._q_prev: np.ndarray | None = None
        self._readings: deque[tuple[np.ndarray, np.ndarray]] = deque(
            maxlen=int(self.measurement_delay.max()) + 1)
        self._commands: deque[np.ndarray] = deque(
            (np.zeros(self.nv) for _ in range(int(self.actuation_delay.max()))),
            maxlen=int(self.actuation_delay.max()) + 1)

    def read(self, q_rad: np.ndarray, dq_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """This period's reading of the true state, before the measurement delay."""
        noise_q = self.rng.standard_normal(self.nv) * self.position_noise_rad
        noise_dq = self.rng.standard_normal(self.nv) * self.velocity_noise_rad_s
        q = np.asarray(q_rad, dtype=float) + noise_q
        counted = np.round(q / self.resolution_rad) * self.resolution_rad
        q = counted if self._all_quantised else np.where(self.quantised, counted, q)
        previous = q if self._q_prev is None else self._q_prev
        self._q_prev = q
        differenced = (q - previous) / self.period_s
        dq = (differenced if self._all_difference
              else np.where(self.difference, differenced, np.asarray(dq_rad_s, dtype=float)))
        return q, dq + noise_dq

    def measure(self, q_rad: np.ndarray, dq_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Take this period's reading; return the one `measurement_delay_periods` old.
        Call exactly once per control period."""
        reading = self.read(q_rad, dq_rad_s)
        if not self._readings:
            self._readings.extend([reading] * self._readings.maxlen)
        self._readings.appendleft(reading)
        if self._common_measurement_delay is not None:
            q, dq = self._readings[self._common_measurement_delay]
            return q.copy(), dq.copy()
        q = np.array([r[0] for r in self._readings])[self.measurement_delay, self._joint]
        dq = np.array([r[1] for r in self._readings])[self.measurement_delay, self._joint]
        return q, dq

    def actuate(self, command_nm: np.ndarray) -> np.ndarray:
        """Take this period's command; return the torque the drive applies now, the
        command `actuation_delay_periods` old (zeros before that many arrived). Call
        exactly once per control period."""
        self._commands.appendleft(np.array(command_nm, dtype=float))
        if self._common_actuation_delay is not None:
            return self._commands[self._common_actuation_delay].copy()
        stacked = np.array(self._commands)
        return stacked[self.actuation_delay, self._joint]


def _common(delays: np.ndarray) -> int | None:
    """The delay every joint shares, or None."""
    return int(delays[0]) if delays.size and bool(np.all(delays == delays[0])) else None


def make_sensor(config: SensorConfig | None, joint_names: list[str],
                period_s: float) -> IdealSensor | SensorModel:
    """The sensor for a description's `sensors` block (None: IdealSensor)."""
    if config is None:
        return IdealSensor()
    return SensorModel(config, joint_names, period_s)
