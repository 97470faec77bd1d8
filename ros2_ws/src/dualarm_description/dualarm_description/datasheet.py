"""The drives' datasheet: the description's `sensors` block, parsed and checked.

Encoder resolution, position and velocity noise levels, the velocity source (the
drive's own difference of positions, or the plant's) and the measurement and actuation
delays, per joint (a per-joint entry overrides `default`; a field left out is ideal).
These are facts the simulator's sensor model reproduces (dualarm_sim.sensors) and the
controller compensates (dualarm_controller.drives); the seed of the noise is the
simulator's alone. Pure: no middleware.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dualarm_msgs_util.config import ConfigError, Fields

VELOCITY_SOURCES = ("difference", "plant")
#: The fields of `default` and of a per-joint entry.
JOINT_FIELDS = ("encoder_counts_per_rev", "position_noise_rad", "velocity",
                "velocity_noise_rad_s", "measurement_delay_periods", "actuation_delay_periods")
#: Keys of the block besides joint names.
BLOCK_KEYS = ("seed", "default")
#: Longest delay accepted (periods): 10 s at 100 Hz. A typo of 1e9 would otherwise
#: allocate a delay line the size of the machine's memory.
MAX_DELAY_PERIODS = 1000
#: Largest encoder resolution accepted (counts per revolution): 32 bit.
MAX_COUNTS_PER_REV = 2**32
#: Largest seed numpy's SeedSequence takes from a plain int here: 64 bit.
MAX_SEED = 2**64 - 1


@dataclass(frozen=True)
class JointSensorSpec:
    """One joint's sensor; the defaults are ideal (today's exact, undelayed state)."""

    encoder_counts_per_rev: int = 0
    position_noise_rad: float = 0.0
    velocity: str = "plant"
    velocity_noise_rad_s: float = 0.0
    measurement_delay_periods: int = 0
    actuation_delay_periods: int = 0


@dataclass(frozen=True)
class SensorConfig:
    """The parsed `sensors` block: the seed, `default`, and per-joint overrides."""

    seed: int = 0
    default: JointSensorSpec = JointSensorSpec()
    joints: dict[str, JointSensorSpec] = field(default_factory=dict)
    source: str = "<description>"
    field_prefix: str = "description.sensors"

    def for_joints(self, joint_names: list[str]) -> list[JointSensorSpec]:
        """One spec per joint in this order; a per-joint entry for a joint the model does
        not have is refused, naming it and the joints there are."""
        unknown = [n for n in self.joints if n not in joint_names]
        if unknown:
            raise ConfigError(self.source, f"{self.field_prefix}.{unknown[0]}",
                              f"unknown joint (joints: {', '.join(joint_names)})")
        return [self.joints.get(n, self.default) for n in joint_names]


def _integer(f: Fields, key: str, default: int, high: int) -> int:
    value = f.number(key, default, low=0.0, high=float(high))
    if value != int(value):
        raise f.error(key, f"expected a whole number, got {f.raw(key)!r}")
    return int(value)


def _joint_spec(f: Fields, base: JointSensorSpec) -> JointSensorSpec:
    for key in f.keys():
        if key not in JOINT_FIELDS:
            raise f.error(key, f"unknown field (expected one of {', '.join(JOINT_FIELDS)})")
    velocity = f.string("velocity", base.velocity)
    if velocity not in VELOCITY_SOURCES:
        raise f.error("velocity", f"must be one of {', '.join(VELOCITY_SOURCES)}, "
                                  f"got {velocity!r}")
    return JointSensorSpec(
        encoder_counts_per_rev=_integer(f, "encoder_counts_per_rev",
                                        base.encoder_counts_per_rev, MAX_COUNTS_PER_REV),
        position_noise_rad=f.number("position_noise_rad", base.position_noise_rad, low=0.0),
        velocity=velocity,
        velocity_noise_rad_s=f.number("velocity_noise_rad_s", base.velocity_noise_rad_s,
                                      low=0.0),
        measurement_delay_periods=_integer(f, "measurement_delay_periods",
                                           base.measurement_delay_periods, MAX_DELAY_PERIODS),
        actuation_delay_periods=_integer(f, "actuation_delay_periods",
                                         base.actuation_delay_periods, MAX_DELAY_PERIODS),
    )


def sensors_from_fields(f: Fields) -> SensorConfig:
    """Parse a `sensors` mapping; every error names the file and the dotted field. Joint
    names are checked against the model later (SensorConfig.for_joints)."""
    seed = _integer(f, "seed", 0, MAX_SEED)
    default = _joint_spec(f.sub("default"), JointSensorSpec())
    joints = {key: _joint_spec(f.sub(key), default) for key in f.keys() if key not in BLOCK_KEYS}
    return SensorConfig(seed, default, joints, f.source, f.prefix)
