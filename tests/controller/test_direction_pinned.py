"""The direction estimator's results are pinned to the bit (issue 12: its rewrite for
readability must not move one bit of any result).

The pins were first computed by the code of commit 45bd50a (before the rewrite), the
noisy proposed run's by e390f33 (its law predicts from the measured velocity again);
they are now those of 18cffa9 in NUMERIC_PROFILE (the same code as e83f612 for every
pinned run: the issue-13 speed work kept every bit on one machine):

- the paper study (config/study_paper.yaml, headless, 40 s) for `proposed` and
  `ssmc_tde`, with exact sensors and under the issue-14 sensor model (17-bit encoder,
  differenced velocity, one period of delay each way) plus small noise (1e-4 rad,
  5e-3 rad/s) so that every noise path of the estimator runs: a SHA-256 of the
  per-sample applied direction gain (`nussbaum_gain`) and of the torque command;
- twelve cases of `dualarm sweep` (seed 7): the per-case results of `sweep.scoring.evaluate`,
  exactly, and the SHA-256 of the torque and gain of each case's run.

A change of any bit of any sample fails. The runs go in a child process with one
numeric profile, NUMERIC_PROFILE: numpy and OpenBLAS pick their kernels by the CPU
(AVX-512 ones where there are), and the last bits differ with them (pins made on an
Intel machine failed 15 of 18 on an AMD one). The profile asks for the x86-64-v3
(AVX2, FMA) kernels everywhere; a CPU without AVX2 and FMA skips the pins. Regenerate
(only for a change that is meant to move results, and say why in the commit):
`.venv/bin/python -m tests.controller.test_direction_pinned`.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dualarm_study.analysis.metrics import RunSamples
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.spec import load_spec
from dualarm_study.sweep.cases import case_timeline, draw_cases
from dualarm_study.sweep.config import load_sweep_config
from dualarm_study.sweep.scoring import evaluate, run_timeline

from ..conftest import CONFIG, REPO
from ..sim.sensor_descriptions import sensor_description

#: The issue-14 sensor model with small noise on both readings.
NOISY_SENSORS = {"encoder_counts_per_rev": 131072, "velocity": "difference",
                 "measurement_delay_periods": 1, "actuation_delay_periods": 1,
                 "position_noise_rad": 1e-4, "velocity_noise_rad_s": 5e-3}
SENSOR_SEED = 7
SWEEP_CASES, SWEEP_SEED = 12, 7
LAWS = ("proposed", "ssmc_tde")
#: The kernels the pins are computed with, whatever the CPU (see the module docstring).
NUMERIC_PROFILE = {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1",
                   "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}
#: What the profile needs of the CPU (/proc/cpuinfo flags).
PROFILE_CPU_FLAGS = {"avx2", "fma"}
#: The pinned runs take ~2 min in the child process on a slow machine.
PIN_RUN_TIMEOUT_S = 900

PINNED_PAPER = {
    ("exact", "proposed"): ("7ec526a494c304573b2b3e5fbfab047778129de8605e6477d5b5c649edaf6ade",
                           "02a650a8731f2b016f61821aedf840f59b8048377626cafbf60cb45102e29deb"),
    ("exact", "ssmc_tde"): ("a4ad452526c83991fac49f11660b67f7c7ef3b0e3b78520c2e623ce6a8fd1f5b",
                           "532f9e8cd5e313e7e62775e6069c1e0df3898e33771bd9d5c1033b6057a2c743"),
    ("noisy", "proposed"): ("2347bc890c5d7ad5961dba3ffafe80dc15923abafd77945f3ce2b830ab9fc70c",
                           "fe708228c9ea90b0b5659bc93cc0cbf8ebba42f10d38770d01cd1b264d1d8f35"),
    ("noisy", "ssmc_tde"): ("830a9f1d36f8e203414786946836dbb4a52bd91cb0b196174ba64050546cb48b",
                           "b252cccac2f1189fc9739600ae044ca94495d75d5998f3bbc2e96dc4cde46f4e"),
}

PINNED_SWEEP = {
    0: ((
        (0.008628619509612356, 0.5400973182514659, 1.0),
        (0.0008178345237244145, 0.647982611883508, 1.0),
        ), (None, 0.0, 0, True),
        "cb2de590a238d554e74c028ca000d086c5e2c5511fbc2da9df802063c5ec28c2",
        "06d8c8646491b4e3c1c6aaac69876f69dd82d81cc52c7bc8192bfa7f7a15e314"),
    1: ((
        (0.008999433131214651, 0.5638867990533708, 1.0),
        (6.554310584050427e-06, 0.6220850922736637, 1.0),
        ), (None, 0.0, 0, True),
        "50837632117a5b819151492cafc51f9e2509c93504d35d9ca154a935a72fc8a8",
        "d2443806fe90a67e0c1bab8d3c416aa6cdcd87bb00a77db57df77c7eaaf9952c"),
    2: ((
        (0.006253129212991482, 0.9288266446612956, 1.0),
        (0.004980746171995953, 0.39385041432776247, 1.0),
        ), (None, 0.0, 0, True),
        "1f4b554b4faa25fef80d212a6cb0fbf8f35d5c5861231bb43252b72ae5191c37",
        "0ee4b45e8c0b7789c2e4bedf958cb765de8910df8943b9239b632c9775badb33"),
    3: ((
        (0.0070087898739088494, 0.8658489654545406, 1.0),
        (0.005293057809176105, 0.35720545733051773, 1.0),
        ), (None, 0.0, 0, True),
        "b8693bdeed22e73983bcb55fe4e76ed4b504469b56c10f11b0aa87849169aab1",
        "bd41ae5894e4c29fd42a8ca2e67f222e0e442be664e08291cf7d4aada1766884"),
    4: ((
        (0.3293730656236251, 2.004097301157433, 1.0),
        (2.712287933981372e-05, 0.3012512679556391, 1.0),
        ), (None, 0.0, 0, True),
        "8c3b4ad5b13899aa3147840d10ba0a8fb1c07ec31aeede7f1732571edfc1dc47",
        "1e105ce710661175f47b2a4a1c8badc17b36812ee5420e5484bff46c4ee37ef4"),
    5: ((
        (0.005570523323092047, 0.02767217800823893, 1.0),
        (0.008146799610633693, 0.2833383224827057, 1.0),
        ), (None, 0.0, 0, True),
        "08c7a213891312b1f7d83b1eb53eae13a77c9bb43047d4844c3009a40f2074c4",
        "1b7c5a627021eb8ce683a58b0dc33c8bb4f572535ea621a46c465722f7414917"),
    6: ((
        (0.0005617042814449746, 0.05098909956858591, 1.0),
        (0.0023717736400552525, 0.37153563399847883, 1.0),
        ), (None, 0.0, 0, True),
        "08c7a213891312b1f7d83b1eb53eae13a77c9bb43047d4844c3009a40f2074c4",
        "8178f9066771aa76f8b046ed875c4267cbbda0a9bb7a009bf0bbebc79f15e33c"),
    7: ((
        (0.34388542661752197, 1.8470426034686125, 1.0),
        (0.009557214453615792, 0.6317195625329789, 1.0),
        ), (None, 0.0, 0, True),
        "8aac2dbe36ad4eca99ae11282eeae61f13e726061fd73f7f6544397be781549e",
        "129601dc7ffcfbccf6a562f710e9fdb1dd2ea3010f2817933177d150ff1f8fb7"),
    8: ((
        (0.09251978417903928, 2.021155023048886, 1.0),
        (0.12330597133187826, 1.4839463538609303, 1.0),
        ), (None, 0.019999999999999574, 0, True),
        "25b53230c688b0845ee3fef7ef07dfd325cf68288cb4d9762a6eb5a7bd501e7a",
        "a6a93075c596a5cdec0278060902347b1841b91a22006958d7cb9c96c5768e9f"),
    9: ((
        (0.0014576206307785888, 0.6117094837627731, 1.0),
        (0.008764698831343232, 0.6069423803502842, 1.0),
        ), (None, 0.0, 0, True),
        "421399812cfb85f38286fb19a06e680ea821926a46b99d94a3ddbcba68f577e0",
        "18675cd096787f200e72a7fd24e8773befbff649915d49f2b9be474d8feb485a"),
    10: ((
        (0.0033345647777585086, 0.11806429850154154, 1.0),
        (0.003232463646498651, 0.28497086928391735, 1.0),
        ), (None, 0.0, 0, True),
        "6ee6de8fdb29f1368795b2446307ab5aa748332c0134e3a3eb0f1c70dc2fc2e6",
        "924bb7fd49a0ccd26ed8a98d5122b60cd1fdd572bcae541ac978fd63f1e14e79"),
    11: ((
        (0.00691895256799846, 0.8807660027285357, 1.0),
        (0.0027678252454386154, 0.6031509365320425, 1.0),
        ), (None, 0.0, 0, True),
        "cd59aca528159eb5f9a53a7efe89d13eec5afa2033e674b552217ea1d4cbf036",
        "bd888f1f8d9b1d057f6d50b365993837591bbc12a9bd458fb5c68ea43b862289"),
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
    """What `sweep.scoring.evaluate` reports of a case, less its wall time: per event
    (recovery (s), peak (deg), band (deg)); then (divergence, longest saturation, false
    switches, the verdict)."""
    events = tuple((ev["recovery_s"], ev["peak_deg"], ev["band_deg"]) for ev in result["events"])
    return events, (result["diverged_at_s"], result["saturation_max_s"],
                    result["false_switches"], result["passed"])


def sweep_case(index: int) -> tuple[tuple, tuple, str, str]:
    """The case's evaluated result and the digests of its run (direction faults on)."""
    config = load_sweep_config()
    case = draw_cases(SWEEP_CASES, SWEEP_SEED, config)[index]
    log = run_timeline(case_timeline(case, config), config, "proposed", "robust")
    return *case_result(evaluate(case, config=config)), *log_digests(log)


def current_pins() -> dict:
    """Every pinned value of the current code, in JSON's shapes (tuples as lists)."""
    import tempfile

    paper = {}
    with tempfile.TemporaryDirectory() as folder:
        noisy = noisy_sensor_description(Path(folder))
        for name, description in (("exact", None), ("noisy", noisy)):
            for law in LAWS:
                paper[f"{name}/{law}"] = log_digests(paper_log(law, description))
    sweep_pins = {str(index): sweep_case(index) for index in range(SWEEP_CASES)}
    return json.loads(json.dumps({"paper": paper, "sweep": sweep_pins}))


def cpu_has_profile() -> bool:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines()
                  if line.startswith("flags")), [])
    return PROFILE_CPU_FLAGS <= set(flags)


def run_in_profile(*args: str) -> subprocess.CompletedProcess:
    """This module's main in a child process with NUMERIC_PROFILE set before numpy loads."""
    return subprocess.run([sys.executable, "-m", "tests.controller.test_direction_pinned",
                           *args], cwd=REPO, env={**os.environ, **NUMERIC_PROFILE},
                          capture_output=True, text=True, timeout=PIN_RUN_TIMEOUT_S,
                          check=False)


@pytest.fixture(scope="module")
def pins_now() -> dict:
    if not cpu_has_profile():
        pytest.skip(f"the pins need a CPU with {sorted(PROFILE_CPU_FLAGS)} "
                    "(x86-64-v3 numerics)")
    done = run_in_profile("--json")
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def as_json(value: object) -> object:
    return json.loads(json.dumps(value))


@pytest.mark.parametrize("sensors", ["exact", "noisy"])
@pytest.mark.parametrize("law", LAWS)
def test_paper_study_is_bit_identical(sensors: str, law: str, pins_now: dict) -> None:
    assert pins_now["paper"][f"{sensors}/{law}"] == as_json(PINNED_PAPER[sensors, law])


@pytest.mark.parametrize("index", range(SWEEP_CASES))
def test_sweep_case_is_bit_identical(index: int, pins_now: dict) -> None:
    assert pins_now["sweep"][str(index)] == as_json(PINNED_SWEEP[index])


def main() -> None:
    """Print the pins of the current code in this file's format (computed in the numeric
    profile); `--json`, inside the profile: print them as one JSON line."""
    if "--json" in sys.argv[1:]:
        print(json.dumps(current_pins()))
        return
    done = run_in_profile("--json")
    if done.returncode != 0:
        sys.exit(done.stderr)
    pins = json.loads(done.stdout.strip().splitlines()[-1])
    print("PINNED_PAPER = {")
    for key, (gain, torque) in pins["paper"].items():
        name, law = key.split("/")
        print(f'    ("{name}", "{law}"): ("{gain}",\n{" " * 27}"{torque}"),')
    print("}\n\nPINNED_SWEEP = {")
    for index, (events, outcome, gain, torque) in pins["sweep"].items():
        lines = [f"    {index}: (("] + [f"        {tuple(event)!r}," for event in events]
        lines += [f"        ), {tuple(outcome)!r},", f'        "{gain}",',
                  f'        "{torque}"),']
        print("\n".join(lines))
    print("}")


if __name__ == "__main__":
    main()
