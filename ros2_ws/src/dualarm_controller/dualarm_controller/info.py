"""What a controller says about itself on the latched `/controller/info` topic.

One definition for every writer: the controller node latches it at start-up, and a bag
of a headless run (dualarm_study.analysis.bag_export) carries the same, so a report
from a bag (analysis.from_bag reads "law", "joints", "n_arms", "gain_set" and
"rate_hz") finds what the node would have said.
"""

from __future__ import annotations

from typing import Any

from dualarm_description.model import MultiArmModel

from .controller import REFERENCE_SIGNAL
from .gains import ControllerConfig
from .laws import LAWS


def controller_info(config: ControllerConfig, model: MultiArmModel) -> dict[str, Any]:
    """The `/controller/info` JSON object of the law `config.law` run with `config` on
    `model`: its name and gain set, the rate, the joints and arms it drives, and the
    signals it publishes on /controller/internals (the law's internals, then the
    reference the core adds)."""
    return {"law": config.law, "gain_set": config.gain_set, "rate_hz": config.rate_hz,
            "joints": list(model.joint_names), "n_arms": model.n_arms,
            "arms": list(model.description.arm_names),
            "signals": [*LAWS[config.law].internal_names, REFERENCE_SIGNAL]}
