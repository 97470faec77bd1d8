"""How long `colcon build` of the workspace takes, as tests/packaging/test_colcon_build.py
runs it (fresh build/ and install/ in a temporary folder, the venv's colcon).

The test used to assert a bound on this wall time; on two shared noisy cores that fails
for reasons that are not ours, so the number lives here: the median of ``--runs``.

    .venv/bin/python bench/bench_colcon_build.py [--runs 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "ros2_ws" / "src"
#: A build still running after this long (wall s) is stuck, not slow.
BUILD_TIMEOUT_S = 600


def build_once(root: Path) -> float:
    """One clean build into ``root``; returns its wall time (s)."""
    colcon = Path(sys.executable).with_name("colcon")
    env = dict(os.environ, COLCON_HOME=str(root / "colcon_home"))
    for stale in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH"):
        env.pop(stale, None)
    cmd = [str(colcon), "--log-base", str(root / "log"), "build", "--base-paths", str(SRC),
           "--build-base", str(root / "build"), "--install-base", str(root / "install"),
           "--event-handlers", "console_direct-"]
    start = time.monotonic()
    proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True,
                          timeout=BUILD_TIMEOUT_S, check=False)
    elapsed_s = time.monotonic() - start
    if proc.returncode != 0:
        sys.exit(f"colcon build failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return elapsed_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    times_s = []
    for run in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="colcon_bench_") as root:
            times_s.append(build_once(Path(root)))
        print(f"run {run + 1}: {times_s[-1]:.1f} s", flush=True)
    packages = sorted(p.parent.name for p in SRC.glob("*/setup.py"))
    print(f"colcon build of {len(packages)} packages ({', '.join(packages)}): median "
          f"{statistics.median(times_s):.1f} s over {args.runs} runs")


if __name__ == "__main__":
    main()
