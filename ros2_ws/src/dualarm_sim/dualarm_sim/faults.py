"""Fault inputs on the wire: JSON in std_msgs/String on /scenario/faults.

A message says when it takes effect (`onset_s`, sim time) and what changes, with
joints and arms named exactly as in a scenario file's phase:

    {"onset_s": 20.0, "source": "scenario", "phase": "p3", "index": 2, "count": 4,
     "complete": true,
     "direction": {"arm1_joint1": -1.0},
     "friction": {"default": {"viscous_nm_s_rad": 0.2, "coulomb_nm": 0.3,
                              "epsilon_rad_s": 0.01}},
     "wrench": {"arm2": {"force_n": [0, 0, 10], "torque_nm": [0, 0, 0]}},
     "mass_scale": {"arm2": 1.2}}

`complete: true` (the scenario node's phases) states the whole fault state: it
replaces the current one. `complete: false` (a fault injected by hand) changes
only the fields it names, resolved against the fault state when it is received;
the next scheduled phase replaces it like any other state. The scenario node
publishes its whole schedule up front (`index`/`count` tell a simulator when it
has all of it), so a lockstep
run applies every fault at exactly its onset step. Messages are validated on
receipt with the scenario file's own rules.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from dualarm_msgs_util.config import ConfigError, Fields

from .scenario import FaultState, Timeline, apply_fault_fields, healthy_faults

FIELD_KEYS = ("direction", "friction", "wrench", "mass_scale")
#: The most messages a scenario schedule may have (each is remembered by its index, so a
#: hostile "schedule" of endless indices would grow without bound).
MAX_SCHEDULE_MESSAGES = 1000
SOURCE = "/scenario/faults"


@dataclass(frozen=True)
class FaultMessage:
    onset_s: float
    state: FaultState
    complete: bool
    source: str = "manual"
    phase: str = ""
    index: int | None = None
    count: int | None = None
    fields: dict | None = None


def fault_fields(state: FaultState, joints: list[str], arms: list[str]) -> dict[str, Any]:
    """Every field of a fault state, by name (what a complete message carries)."""
    friction = {j: {"viscous_nm_s_rad": float(state.viscous_nm_s_rad[i]),
                    "coulomb_nm": float(state.coulomb_nm[i]),
                    "epsilon_rad_s": float(state.epsilon_rad_s[i])} for i, j in enumerate(joints)}
    out: dict[str, Any] = {
        "direction": {j: float(state.direction_gain[i]) for i, j in enumerate(joints)},
        "friction": friction,
        "wrench": {a: {"force_n": [float(x) for x in state.wrench_world[i, :3]],
                       "torque_nm": [float(x) for x in state.wrench_world[i, 3:]]}
                   for i, a in enumerate(arms)},
    }
    scales = {a: float(state.mass_scale[i]) for i, a in enumerate(arms)
              if not math.isnan(state.mass_scale[i])}
    if scales:
        out["mass_scale"] = scales
    return out


def encode(onset_s: float, fields: dict[str, Any], *, complete: bool, source: str = "manual",
           phase: str = "", index: int | None = None, count: int | None = None) -> str:
    """The JSON text of one fault message."""
    msg: dict[str, Any] = {"onset_s": float(onset_s), "source": source, "phase": phase,
                           "complete": bool(complete)}
    if index is not None:
        msg["index"], msg["count"] = int(index), int(count if count is not None else 0)
    for key in FIELD_KEYS:
        if key in fields:
            msg[key] = fields[key]
    return json.dumps(msg, allow_nan=False, separators=(",", ":"))


def schedule_events(timeline: Timeline) -> list[tuple[float, str, FaultState]]:
    """(onset s, phase name, fault state) of the schedule: the defaults at t = 0 (unless a
    phase starts there), then each phase and each gap after a phase."""
    events: list[tuple[float, str, FaultState]] = [(0.0, "defaults", timeline.defaults)]
    for p in timeline.phases:
        events.append((p.t_start_s, p.name, p.faults))
        nxt = timeline.phase_index(p.t_end_s)
        if p.t_end_s < timeline.duration_s and nxt is None:
            events.append((p.t_end_s, f"after_{p.name}", timeline.defaults))
    if len(events) > 1 and events[1][0] == 0.0:
        events.pop(0)
    return events


def schedule_messages(timeline: Timeline, joints: list[str], arms: list[str]) -> list[str]:
    """The scenario node's schedule as fault messages, one per schedule event."""
    events = schedule_events(timeline)
    count = len(events)
    return [encode(t, fault_fields(s, joints, arms), complete=True, source="scenario",
                   phase=name, index=i, count=count) for i, (t, name, s) in enumerate(events)]


def decode(text: str, current: FaultState, joints: list[str], arms: list[str]) -> FaultMessage:
    """Parse and validate a fault message; ConfigError names the offending field.

    A complete message starts from no fault at all (healthy_faults), a partial one
    from `current`."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(SOURCE, "", f"not JSON: {exc.msg} at column {exc.colno}") from None
    f = Fields(data, SOURCE)
    for key in f.keys():
        if key not in FIELD_KEYS + ("onset_s", "source", "phase", "complete", "index", "count"):
            raise f.error(key, "unknown field")
    onset = f.number("onset_s", low=0.0)
    complete = bool(f.raw("complete", False))
    base = healthy_faults(len(joints), len(arms)) if complete else current
    state = apply_fault_fields(f, base, joints, arms)
    index, count = f.raw("index"), f.raw("count")
    if index is not None and not (isinstance(index, int) and isinstance(count, int)
                                  and 0 <= index < count):
        raise f.error("index", f"expected 0 <= index < count, got {index!r} / {count!r}")
    if index is not None and count > MAX_SCHEDULE_MESSAGES:
        raise f.error("count", f"a schedule of at most {MAX_SCHEDULE_MESSAGES} messages, "
                               f"got {count}")
    return FaultMessage(onset, state, complete, str(f.raw("source", "manual")),
                        str(f.raw("phase", "")), index, count,
                        {k: data[k] for k in FIELD_KEYS if k in data})
