"""The simulator's tunables: one typed schema holding the one default of each.

`SimulatorSettings` owns the physics sub-step, the command gate and the safe action. A
simulator file (config/simulator.yaml: the `simulator` node's section of a ROS parameter
file) lists only the values it changes; `settings_from_parameters` checks them, naming
the file and the field. dualarm_study.spec carries the result (StudySpec.simulator) to
the headless runner and, as parameters, to the simulator node, so a headless run and a
graph run integrate alike; the node declares its parameters from the same schema
(`SETTINGS`: descriptions, ranges, which may change at run time), so a node started by
hand has these defaults too. Pure: no middleware.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from dualarm_msgs_util.config import Fields
from dualarm_msgs_util.stamps import MAX_STAMP_S

from .plant import DEFAULT_SUBSTEP_S
from .safe_action import (
    BRAKE_DAMPING_NM_S_RAD,
    DEFAULT_SAFE_ACTION,
    HOLD_DECEL_RAD_S2,
    HOLD_KD_NM_S_RAD,
    HOLD_KP_NM_RAD,
    SAFE_ACTIONS,
    SafeSettings,
)
from .simulator import DEFAULT_MAX_COMMAND_AGE_S

#: The node whose section of a parameter file holds these settings.
SIMULATOR_NODE = "simulator"
#: Upper ends of the ranges: values a node can honour, so that no value in range is one
#: it cannot (1e300 s as a command age overflowed the stamp arithmetic). A wait longer
#: than a minute is no timeout but an outage (s).
MAX_WAIT_S = 60.0
#: A command answering a state this old (s) answers no live state.
MAX_COMMAND_AGE_LIMIT_S = 10.0
#: Gains (N*m/rad, N*m*s/rad) and a deceleration (rad/s^2) far beyond any drive; the
#: stability check at rate_hz refuses unstable ones well below.
MAX_DRIVE_GAIN = 1e6
MAX_DECEL_RAD_S2 = 1e6
#: The shortest and longest physics sub-step (s) accepted.
MIN_SUBSTEP_S = 1e-6
MAX_SUBSTEP_S = 1.0
#: Without a valid command for this long (wall s), realtime applies the safe action (ten
#: periods at 100 Hz).
DEFAULT_COMMAND_TIMEOUT_S = 0.1


def _setting(default: Any, description: str, *, low: float | None = None,
             high: float | None = None, read_only: bool = False) -> Any:
    """A field of SimulatorSettings: its default, and what the node's parameter
    descriptor says of it (description, inclusive range, read-only after start-up)."""
    return field(default=default, metadata={"description": description, "low": low,
                                            "high": high, "read_only": read_only})


@dataclass(frozen=True)
class SimulatorSettings:
    """The simulator's tunables, named like its parameters; each field's default is the
    one default of that value (a simulator file lists what differs)."""

    #: Physics sub-step inside a control period (s): the cheapest meeting the accuracy
    #: goal for every law (plant.DEFAULT_SUBSTEP_S, bench/bench_substeps.py). Shared by the
    #: headless runner and the simulator node.
    substep_s: float = _setting(DEFAULT_SUBSTEP_S, "physics sub-step (s)", low=MIN_SUBSTEP_S,
                                high=MAX_SUBSTEP_S, read_only=True)
    #: Realtime: without a valid command for this long (wall s), the safe action.
    command_timeout_s: float = _setting(
        DEFAULT_COMMAND_TIMEOUT_S, "realtime: apply the safe torque after this long without "
        "a valid command (s)", low=1e-6, high=MAX_WAIT_S)
    #: Realtime: refuse a named command answering a state older than this (sim s; never
    #: shorter than one control period). A stamp after the simulator's time is refused
    #: too; stamp 0 is the state at t = 0 and goes stale like any other.
    max_command_age_s: float = _setting(
        DEFAULT_MAX_COMMAND_AGE_S, "realtime: refuse a command answering a state older than "
        "this (s; at least one period)", low=0.0, high=MAX_COMMAND_AGE_LIMIT_S)
    #: What the drives do without a valid command (dualarm_sim/safe_action.py): hold (stop
    #: on a ramp at hold_decel_rad_s2, then hold with a PD plus the nominal gravity), brake
    #: (tau = -safe_damping_nm_s_rad dq) or zero. The hold gains act once per period: the
    #: node refuses a hold that is unstable at rate_hz (the defaults: spectral radius 0.53
    #: at 100 Hz, unstable at 20 Hz and below).
    safe_action: str = _setting(DEFAULT_SAFE_ACTION, "without a valid command: hold (stop, "
                                "then hold with a PD plus nominal gravity) | brake | zero")
    safe_damping_nm_s_rad: float = _setting(
        BRAKE_DAMPING_NM_S_RAD, "safe_action brake: tau = -D dq (N*m*s/rad)", low=0.0,
        high=MAX_DRIVE_GAIN)
    hold_kp_nm_rad: float = _setting(HOLD_KP_NM_RAD, "safe_action hold: stiffness (N*m/rad)",
                                     low=0.0, high=MAX_DRIVE_GAIN)
    hold_kd_nm_s_rad: float = _setting(HOLD_KD_NM_S_RAD,
                                       "safe_action hold: damping (N*m*s/rad)", low=0.0,
                                       high=MAX_DRIVE_GAIN)
    hold_decel_rad_s2: float = _setting(HOLD_DECEL_RAD_S2, "safe_action hold: deceleration "
                                        "of the stop (rad/s^2)", low=1e-6,
                                        high=MAX_DECEL_RAD_S2)

    @property
    def safe(self) -> SafeSettings:
        """The safe action these settings give; ValueError names a bad field."""
        return SafeSettings(**{f.name: getattr(self, f.name)
                               for f in dataclasses.fields(SafeSettings)})

    def parameters(self) -> dict[str, Any]:
        """The settings as the simulator node's parameters (name -> value)."""
        return dataclasses.asdict(self)


#: The schema's fields, in order: what the node declares and a simulator file may set.
SETTINGS = dataclasses.fields(SimulatorSettings)
#: The settings a node may change while it runs (the rest are read-only).
TUNABLE = tuple(f.name for f in SETTINGS if not f.metadata["read_only"])
#: Readers or writers of a topic a graph of ours could have.
MAX_ENDPOINTS = 1000
#: The longest look for another graph before the first state (wall s).
MAX_GRAPH_CHECK_S = 60.0


@dataclass(frozen=True)
class RunSettings:
    """How one run drives the simulator node: set by whoever starts it (a study, `dualarm
    up`, a launch file) for that run, not by the study's files."""

    mode: str = _setting("lockstep", "lockstep | realtime", read_only=True)
    wait_for_scenario: bool = _setting(
        False, "lockstep: hold the first state until the whole fault schedule has arrived",
        read_only=True)
    min_state_subscribers: int = _setting(
        1, "lockstep: readers of /joint_states to wait for before the first state",
        low=0, high=MAX_ENDPOINTS, read_only=True)
    stop_after_s: float = _setting(
        0.0, "stop stepping at this sim time (0: never)", low=0.0, high=float(MAX_STAMP_S))
    republish_period_s: float = _setting(
        0.5, "lockstep: re-send an unanswered state after this long (wall s)", low=1e-3,
        high=MAX_WAIT_S)
    graph_check_s: float = _setting(
        1.0, "look this long for another simulator on the domain before the first state "
        "(wall s)", low=0.0, high=MAX_GRAPH_CHECK_S, read_only=True)
    max_command_writers: int = _setting(
        1, "writers of each effort-command topic expected (more: a second controller; "
        "commands are then ignored)", low=1, high=MAX_ENDPOINTS, read_only=True)


#: The run settings as the node declares them.
RUN_SETTINGS = dataclasses.fields(RunSettings)


def settings_from_parameters(params: dict[str, Any] | None, source: str) -> SimulatorSettings:
    """The settings of a simulator file's `simulator` section: each field it names,
    checked against its type and range; the others at their defaults.

    Raises:
        ConfigError: naming ``source`` and the field: unknown, of the wrong type, out of
            range, or a safe action that is not one of SAFE_ACTIONS.
    """
    f = Fields(params, source)
    names = [s.name for s in SETTINGS]
    for key in f.keys():
        if key not in names:
            raise f.error(key, f"unknown simulator setting (expected one of {', '.join(names)})")
    values: dict[str, Any] = {}
    for s in SETTINGS:
        if isinstance(s.default, str):
            values[s.name] = f.string(s.name, s.default)
        else:
            values[s.name] = f.number(s.name, s.default, low=s.metadata["low"],
                                      high=s.metadata["high"])
    if values["safe_action"] not in SAFE_ACTIONS:
        raise f.error("safe_action", f"must be one of {', '.join(SAFE_ACTIONS)}, got "
                                     f"{values['safe_action']!r}")
    return SimulatorSettings(**values)
