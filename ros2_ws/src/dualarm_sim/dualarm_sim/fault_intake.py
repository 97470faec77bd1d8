"""The simulator's fault inputs: messages decoded, scheduled on its core, drops reported.

/scenario/faults (one message a phase, or a value set by hand) and /scenario/schedule
(the whole schedule in one message, for a simulator that joins late) both end here: each
message is validated with the scenario file's rules (faults.decode) and scheduled on the
SimulatorCore; a bad one is refused through the node's throttle, one key per kind of
refusal, and a valid one the full pending queue cannot keep is reported as dropped
(a throttled warning and a `faults_dropped` event on /study/events). Pure: the node
hands in its throttled `note`, its logger's `info` and a publisher of events.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from dualarm_msgs_util.errors import ConfigError
from dualarm_msgs_util.topics import study_event_json

from .faults import FaultMessage, decode_schedule
from .faults import decode as decode_fault
from .simulator import FaultRejected, SimulatorCore

#: Dropped fault messages go to /study/events at most this often (wall s), each event with
#: the counts since the last: a flood must not flood the latched events either.
DROPPED_EVENT_PERIOD_S = 1.0
#: Why a valid fault message was dropped (event reasons: fixed texts, not the input's).
PUSHED_OUT = "pushed out by a fault message due sooner (the pending ones are full)"
NOT_KEPT = "the pending fault messages are full and all due no later than it"


class FaultIntake:
    """Fault and schedule messages into a SimulatorCore, refusals and drops reported."""

    def __init__(self, core: SimulatorCore, note: Callable[..., None],
                 info: Callable[[str], None], publish_event: Callable[[str], None]) -> None:
        self.core = core
        self._note = note
        self._info = info
        self._publish_event = publish_event
        #: Valid fault messages the simulator did not keep (MAX_PENDING_FAULTS others wait).
        self.faults_dropped = 0
        self._drops_unreported = 0
        self._drop_reason = ""
        self._drops_event_wall = -math.inf

    def on_fault(self, msg: Any) -> None:
        """Schedule a fault message; a bad one is refused and logged, changing nothing.

        A partial message builds on the state in force at its onset: the last message
        still waiting to apply before it, else the current state (a SetParameters request
        may be forwarded as several messages back to back; resolved each against the
        current state, the last would undo the others)."""
        core = self.core
        try:
            fault = decode_fault(msg, core.faults_before, core.joint_names, core.arm_names)
        except ConfigError as exc:
            # One key per kind of refusal (faults.REFUSAL_KINDS): one reason must not hide
            # the others, and the sender chooses no key.
            kind = getattr(exc, "kind", "value")
            self._note(f"rejected fault message ({kind})", f"rejected fault message: {exc}")
            return
        if self._take(fault):
            self._scheduled(fault)

    def on_schedule(self, msg: Any) -> None:
        """Schedule every message of a one-message schedule (/scenario/schedule) that did
        not come on /scenario/faults already; a bad one is refused whole, changing nothing."""
        core = self.core
        try:
            faults = decode_schedule(msg, core.joint_names, core.arm_names)
        except ConfigError as exc:
            kind = getattr(exc, "kind", "value")
            self._note(f"rejected schedule message ({kind})", f"rejected schedule message: {exc}")
            return
        taken = sum(self._take(fault) for fault in faults)
        self._note("schedule taken", f"schedule of {len(faults)} messages from '{msg.node}': "
                  f"{taken} not known before", severity="info")

    def _take(self, fault: FaultMessage) -> bool:
        """Schedule a valid fault message (reporting what is dropped); False if it was a
        schedule message already known or was not kept."""
        core = self.core
        if core.knows(fault):
            return False  # a schedule message already taken (re-sent, or on both topics)
        try:
            evicted = core.add_fault(fault)
        except FaultRejected as exc:
            self._dropped(fault, NOT_KEPT, str(exc))
            return False
        if evicted is not None:
            self._dropped(evicted, PUSHED_OUT, f"{PUSHED_OUT}, at t = {fault.onset_s:g} s")
        return True

    def _scheduled(self, fault: FaultMessage) -> None:
        if fault.index is None:
            what = f"fault from '{fault.source}'"
        else:
            what = f"phase '{fault.phase}'" if fault.phase else "the defaults (no phase)"
        line = f"{what} scheduled at t = {fault.onset_s:g} s"
        if fault.index is not None:  # a scenario's schedule: one line per phase, once each
            self._info(line)
        else:
            # One reason for all: `node` is the sender's to choose, a key per name would grow.
            self._note("fault scheduled (partial)", line, severity="info")

    def _dropped(self, message: FaultMessage, reason: str, detail: str) -> None:
        """A valid fault message not kept: a throttled warning, and /study/events."""
        self.faults_dropped += 1
        self._drops_unreported += 1
        self._drop_reason = reason
        self._note("fault message dropped", f"dropped the fault message from "
                  f"'{message.source}' due at t = {message.onset_s:g} s: {detail}")
        self.report_drops()

    def report_drops(self) -> None:
        """The drops since the last "faults_dropped" event, at most once per
        DROPPED_EVENT_PERIOD_S (in the bag: the latched events keep the last 100)."""
        now = time.monotonic()
        if not self._drops_unreported or now - self._drops_event_wall < DROPPED_EVENT_PERIOD_S:
            return
        self._publish_event(study_event_json(
            "faults_dropped", self.core.t_s, count=self._drops_unreported,
            total=self.faults_dropped, reason=self._drop_reason))
        self._drops_unreported = 0
        self._drops_event_wall = now
