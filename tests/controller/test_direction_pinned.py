"""The direction estimator's results are pinned to the bit (issue 12: its rewrite for
readability must not move one bit of any result).

Every pin below was computed by the code of commit 45bd50a (before the rewrite),
the noisy proposed run's by e390f33 (its law predicts from the measured velocity again):

- the paper study (config/study_paper.yaml, headless, 40 s) for `proposed` and
  `ssmc_tde`, with exact sensors and under the issue-14 sensor model (17-bit encoder,
  differenced velocity, one period of delay each way) plus small noise (1e-4 rad,
  5e-3 rad/s) so that every noise path of the estimator runs: a SHA-256 of the
  per-sample applied direction gain (`nussbaum_gain`) and of the torque command;
- twelve cases of `dualarm sweep` (seed 7): the per-case results of `sweep.evaluate`,
  exactly, and the SHA-256 of the torque and gain of each case's run.

A change of any bit of any sample fails. Regenerate (only for a change that is meant
to move results, and say why in the commit):
`.venv/bin/python -m tests.controller.test_direction_pinned`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from dualarm_study import sweep
from dualarm_study.analysis.metrics import RunSamples
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.spec import load_spec

from ..conftest import CONFIG
from ..sim.sensor_descriptions import sensor_description

#: The issue-14 sensor model with small noise on both readings.
NOISY_SENSORS = {"encoder_counts_per_rev": 131072, "velocity": "difference",
                 "measurement_delay_periods": 1, "actuation_delay_periods": 1,
                 "position_noise_rad": 1e-4, "velocity_noise_rad_s": 5e-3}
SENSOR_SEED = 7
SWEEP_CASES, SWEEP_SEED = 12, 7
LAWS = ("proposed", "ssmc_tde")

PINNED_PAPER = {
    ("exact", "proposed"): ("166d87f756470889b2e4e80ee66e049cef02dbb4e4e334d79a89c3c0d618ac0f",
                           "133384aa352cc03a03919c92d4ea358cce3eb712668f0b2ec0a87314f26e4a45"),
    ("exact", "ssmc_tde"): ("a4ad452526c83991fac49f11660b67f7c7ef3b0e3b78520c2e623ce6a8fd1f5b",
                           "532f9e8cd5e313e7e62775e6069c1e0df3898e33771bd9d5c1033b6057a2c743"),
    ("noisy", "proposed"): ("660db42fe3fd26c1c11d0863031510112f915fd90b8de463b3fc2f11ba68a661",
                           "f26a64f6d42528fcee5d9f442858fab8a7aaed189fb7fbf7708165bb59f6364b"),
    ("noisy", "ssmc_tde"): ("0790914d43dd47dff0d50834793b5c279f1005737c6e2e771ac47450f3d8425a",
                           "aa8c4971914900d259bc52c5b008bf6b91cca00753d053a0f1bd09d59977e821"),
}

PINNED_SWEEP = {
    0: ((
        (0.008628619509612356, 0.5400973182514532, 1.0),
        (0.0008178345237244145, 0.6479826118834763, 1.0),
        ), (None, 0.0, 0, True),
        "d9ea835a633ab7de7bbf28f4c435585effa6e73c9fc1239bbe148409b45f8e4d",
        "d1e56038bd042853fa8a4b247669d106f96f0f3fd2410b0e0a041c8e952a0ec6"),
    1: ((
        (0.008999433131214651, 0.5638867990533725, 1.0),
        (6.554310584050427e-06, 0.6220850922737846, 1.0),
        ), (None, 0.0, 0, True),
        "32e7f6b03f5837e2819f0a42baabd3e6bd6d2d8daed483b345748900ac7d165f",
        "19ce4d42422bce0787516985039e350e47fc3846499d51486ce014eb13533e7e"),
    2: ((
        (0.006253129212991482, 0.9288266446611875, 1.0),
        (0.004980746171995953, 0.3938504143278006, 1.0),
        ), (None, 0.0, 0, True),
        "5889554a966393971a0cd82a1cf1c7fbf48495330d0aae36a689267b99d94319",
        "ab53051ea535a98a67c9fe5c2aa666a8eba80006570c317b475bf05f7411f5d5"),
    3: ((
        (0.0070087898739088494, 0.8658489654544357, 1.0),
        (0.005293057809176105, 0.35720545733053205, 1.0),
        ), (None, 0.0, 0, True),
        "ae9e70a97473226831fc05f69b477bf5d3eac8347e118b46e1eaf7d439a2581e",
        "8b97151bdf7cfdac9df0801ed9eebfedaddd94bb2e1b04332600ca9f1b6ef021"),
    4: ((
        (0.3293730656236251, 2.0040973011573726, 1.0),
        (2.712287933981372e-05, 0.30125126795562795, 1.0),
        ), (None, 0.0, 0, True),
        "215e3d39ff98f786803e9dfb0f77c6b9b23370baca20a3fd9c617fee8d8b2349",
        "ebd0caecad98ff4363a8985242986e2eba859b9900bde637d7701da182cbe410"),
    5: ((
        (0.005570523323092047, 0.027672178008226207, 1.0),
        (0.008146799610633693, 0.2833383224826548, 1.0),
        ), (None, 0.0, 0, True),
        "08c7a213891312b1f7d83b1eb53eae13a77c9bb43047d4844c3009a40f2074c4",
        "22cf7395f2389dc6569f016694d29f3cbc13d13aa6212dd576a622bb25f85e9c"),
    6: ((
        (0.0005617042814449746, 0.05098909956855729, 1.0),
        (0.0023717736400552525, 0.37153563399858697, 1.0),
        ), (None, 0.0, 0, True),
        "08c7a213891312b1f7d83b1eb53eae13a77c9bb43047d4844c3009a40f2074c4",
        "ae9fb2c3d576d973dfc0e13bd57b6230f2592dc14935a08d6d10aeb9ff6f4526"),
    7: ((
        (0.34388542661752197, 1.847042603468638, 1.0),
        (0.009557214453615792, 0.6317195625330171, 1.0),
        ), (None, 0.0, 0, True),
        "9b09416b45c5cfe4aa92257162b8ff7fc8c29477d65a840cc25d339539d8ce24",
        "36d8b5f671cfad721701f7a164cfb3d6a74c9371a725bd9f2d62571bb87ffef1"),
    8: ((
        (0.09251978417903928, 2.0211550230488924, 1.0),
        (0.12330597133187826, 1.4839463538609972, 1.0),
        ), (None, 0.019999999999999574, 0, True),
        "15db065ea4462e3e97246dc66384e33ababccbbb51cc319ba5ba768093a99516",
        "f851fed753dbe201c456b0970a0a7808e33aa8088e0be118bac2881681d99acc"),
    9: ((
        (0.0014576206307785888, 0.6117094837627668, 1.0),
        (0.008764698831343232, 0.6069423803502652, 1.0),
        ), (None, 0.0, 0, True),
        "8047695e1252eaa0d2244da717195189ceaa84e177f930000424ac1adf66d692",
        "52b55b75b9ab865450aefa90e4a25910540f56632383f3cdf3875dd849170270"),
    10: ((
        (0.0033345647777585086, 0.11806429850126166, 1.0),
        (0.003232463646498651, 0.28497086928392373, 1.0),
        ), (None, 0.0, 0, True),
        "dfc2e9da2737bd7417ded2440bafff9d5e8879d842377def490beca88a0ccf60",
        "387a0fe0e3c6312b1b8358f61d94b41468dac71d8314f26a6d7327df3bf2a485"),
    11: ((
        (0.00691895256799846, 0.8807660027285357, 1.0),
        (0.0027678252454386154, 0.6031509365320425, 1.0),
        ), (None, 0.0, 0, True),
        "fa1b572db8fc8e18c6a8ce34ed47d53c1baf7dc9ad610c1d9e44d9ac384d8bf0",
        "f679a8f9a7541cd48032be85e9376ed7c096316eb97cecfddf413736c38c03ae"),
}


def digest(values: np.ndarray) -> str:
    """SHA-256 of the array's shape and float64 bytes: any bit of any sample counts."""
    data = np.ascontiguousarray(values, dtype=np.float64)
    return hashlib.sha256(repr(data.shape).encode() + data.tobytes()).hexdigest()


def log_digests(log: RunSamples) -> tuple[str, str]:
    """Digests of the applied direction gain and of the torque command, every sample."""
    return digest(log.internals["nussbaum_gain"]), digest(log.torque_nm)


def noisy_sensor_description(folder: Path) -> Path:
    """config/dualarm.yaml with a `sensors` block of NOISY_SENSORS."""
    return sensor_description(folder, {"seed": SENSOR_SEED, "default": NOISY_SENSORS},
                              "dualarm_noisy_sensors.yaml")


def paper_log(law: str, description: Path | None) -> RunSamples:
    spec = load_spec(CONFIG / "study_paper.yaml", description, CONFIG / "controller.yaml")
    return HeadlessRunner().run(spec, law)


def case_result(result: dict) -> tuple[tuple, tuple]:
    """What `sweep.evaluate` reports of a case, less its wall time: per event (recovery
    (s), peak (deg), band (deg)); then (divergence, longest saturation, false switches,
    the verdict)."""
    events = tuple((ev["recovery_s"], ev["peak_deg"], ev["band_deg"]) for ev in result["events"])
    return events, (result["diverged_at_s"], result["saturation_max_s"],
                    result["false_switches"], result["passed"])


def sweep_case(index: int) -> tuple[tuple, tuple, str, str]:
    """The case's evaluated result and the digests of its run (direction faults on)."""
    config = sweep.load_sweep_config()
    case = sweep.draw_cases(SWEEP_CASES, SWEEP_SEED, config)[index]
    log = sweep.run_timeline(sweep.case_timeline(case, config), config, "proposed", "robust")
    return *case_result(sweep.evaluate(case, config=config)), *log_digests(log)


@pytest.fixture(scope="module")
def noisy_description(tmp_path_factory) -> Path:
    return noisy_sensor_description(tmp_path_factory.mktemp("pinned"))


@pytest.mark.parametrize("law", LAWS)
def test_paper_study_with_exact_sensors_is_bit_identical(law: str) -> None:
    assert log_digests(paper_log(law, None)) == PINNED_PAPER["exact", law]


@pytest.mark.parametrize("law", LAWS)
def test_paper_study_with_noisy_sensors_is_bit_identical(law: str, noisy_description) -> None:
    log = paper_log(law, noisy_description)
    assert log.diverged_at_s is None, log.divergence_reason
    assert log_digests(log) == PINNED_PAPER["noisy", law]


@pytest.mark.parametrize("index", range(SWEEP_CASES))
def test_sweep_case_is_bit_identical(index: int) -> None:
    assert sweep_case(index) == PINNED_SWEEP[index]


def main() -> None:
    """Print the pins of the current code, in this file's format."""
    import tempfile

    print("PINNED_PAPER = {")
    with tempfile.TemporaryDirectory() as folder:
        noisy = noisy_sensor_description(Path(folder))
        for name, description in (("exact", None), ("noisy", noisy)):
            for law in LAWS:
                gain, torque = log_digests(paper_log(law, description))
                print(f'    ("{name}", "{law}"): ("{gain}",\n{" " * 27}"{torque}"),')
    print("}\n\nPINNED_SWEEP = {")
    for index in range(SWEEP_CASES):
        events, outcome, gain, torque = sweep_case(index)
        lines = [f"    {index}: (("] + [f"        {event!r}," for event in events]
        lines += [f"        ), {outcome!r},", f'        "{gain}",', f'        "{torque}"),']
        print("\n".join(lines))
    print("}")


if __name__ == "__main__":
    main()
