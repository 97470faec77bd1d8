"""The paper study's results are pinned: speed work on the plant, the laws and the
estimator must not move them (issue 13: no metric may change by more than 0.01 deg)."""

from __future__ import annotations

import pytest

from dualarm_study.analysis.metrics import worst
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.runner import law_metrics
from dualarm_study.spec import load_spec

from ..conftest import CONFIG

#: Worst-joint RMS tracking error (deg) per phase p1..p4 of config/study_paper.yaml with
#: config/controller.yaml and the default 2.5 ms sub-step. ctc: computed by the code of
#: commit "Plant sub-step 2.5 ms by measured accuracy" (before the per-period speed work
#: of issue 13). proposed and ssmc: re-pinned by issue 14 on purpose - the tuned omega0
#: went 30 -> 50 rad/s (proposed p2 0.604 -> 0.360) and the direction estimator's
#: runaway test rescues SSMC's slow p3 recovery (ssmc p3 3.813 -> 2.337, p4 3.268 ->
#: 0.477); docs/sensors.md has the before/after table. None: the run was lost before
#: that phase (CTC after the p3 reversal).
PINNED_WORST_RMS_DEG = {
    "proposed": [0.1515894409519293, 0.3604760685643641, 0.3582873403157251,
                 0.11132996048044504],
    "ssmc": [3.2633952530852848, 12.72289941915889, 2.3370010037198186, 0.47690725552792185],
    "ctc": [1.7536635950136668, 6.7715983260227555, 79.7678542681631, None],
}
#: When CTC loses the arm after the p3 reversal (s), same origin.
PINNED_CTC_LOST_AT_S = 20.51
#: Allowed drift (deg): float rounding of equivalent arithmetic, far below issue 13's 0.01.
TOLERANCE_DEG = 1e-6
PINNED_SUBSTEP_S = 2.5e-3


@pytest.mark.parametrize("law", sorted(PINNED_WORST_RMS_DEG))
def test_paper_study_worst_joint_rms_is_pinned(law: str) -> None:
    spec = load_spec(CONFIG / "study_paper.yaml", controller=CONFIG / "controller.yaml")
    assert spec.simulator.substep_s == PINNED_SUBSTEP_S, "a new sub-step needs new pins"
    run = HeadlessRunner().run(spec, law)
    phases = law_metrics(run, spec)["phases"]
    got = [worst(p["rms_error_deg"]) for p in phases]
    for name, value, pinned in zip([p["name"] for p in phases], got,
                                   PINNED_WORST_RMS_DEG[law], strict=True):
        if pinned is None:
            assert value is None, f"{law} {name}: {value} deg, pinned as lost"
        else:
            assert value == pytest.approx(pinned, abs=TOLERANCE_DEG), f"{law} {name}"
    expected_lost = PINNED_CTC_LOST_AT_S if law == "ctc" else None
    assert run.diverged_at_s == expected_lost
