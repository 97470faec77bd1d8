"""The headless study and the sweep run where ROS is not installed (#19 item 2): with
rclpy and every ROS message package made unimportable, `dualarm study --headless` and
`dualarm sweep` run, and give the same metrics as with ROS importable."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from ..conftest import REPO
from ..graph.scenarios import paper_first_phase

#: A sitecustomize that makes ROS unimportable in the process it starts in: rclpy, the
#: rosidl runtime and every message or interface package.
BLOCKER = '''
import importlib.abc, sys

class NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.partition(".")[0]
        if (top in ("rclpy", "rpyutils", "builtin_interfaces", "unique_identifier_msgs")
                or top.startswith("rosidl") or top.endswith(("_msgs", "_interfaces"))):
            raise ModuleNotFoundError(f"No module named {name!r} (ROS blocked)", name=name)
        return None

sys.meta_path.insert(0, NoRos())
'''


def _dualarm(args: list[str], tmp_path: Path, block: bool) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if block:
        (tmp_path / "blocker").mkdir(exist_ok=True)
        (tmp_path / "blocker" / "sitecustomize.py").write_text(BLOCKER)
        env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "blocker"),
                                             env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "dualarm_study.cli", *args], cwd=REPO,
                          env=env, capture_output=True, text=True, timeout=300)


def _metrics(path: Path) -> dict:
    """metrics.json without what differs between two runs of the same thing (times)."""
    data = json.loads(path.read_text())
    data.pop("meta", None)
    for law in data.values():
        for key in ("wall_time_s", "realtime_factor", "loop_wall_time_s"):
            law.pop(key, None)
    return data


def test_headless_study_and_sweep_run_without_ros(tmp_path: Path) -> None:
    check = _dualarm(["study", "--help"], tmp_path, block=True)
    assert check.returncode == 0, check.stderr
    probe = subprocess.run([sys.executable, "-c", "import rclpy"], capture_output=True,
                           text=True, env={**os.environ, "PYTHONPATH": str(tmp_path / "blocker")})
    assert "ROS blocked" in probe.stderr  # the blocker works

    scenario = paper_first_phase(tmp_path, duration_s=1.0)
    runs = {}
    for block in (True, False):
        out = tmp_path / f"study_{block}"
        done = _dualarm(["study", "--headless", "--quiet", "--controllers", "proposed,ssmc",
                         "--scenario", str(scenario), "--out", str(out)], tmp_path, block)
        assert done.returncode == 0, done.stderr[-3000:]
        assert "ROS blocked" not in done.stderr
        runs[block] = _metrics(out / "metrics.json")
    assert runs[True] == runs[False]

    sweeps = {}
    for block in (True, False):
        out = tmp_path / f"sweep_{block}"
        done = _dualarm(["sweep", "--cases", "2", "--seed", "7", "--laws", "proposed",
                         "--jobs", "1", "--out", str(out)], tmp_path, block)
        assert done.returncode == 0, done.stderr[-3000:]
        result = json.loads((out / "sweep.json").read_text())
        result.pop("meta", None)
        for law in result.values():
            law.pop("wall_time_s", None)
        sweeps[block] = result
    assert sweeps[True] == sweeps[False]
