"""What the hostile-neighbour guards (#22) cost the lockstep loop, against another commit.

    .venv/bin/python bench/bench_guards.py [--against 9b756d2] [--repeats 3] [--duration 20]

Runs bench_graph.py's lockstep study (each node in its own process, collector and
recorder in the study's process, the bag written) with the packages of `--against` and
with this tree's, alternated in one run so that a busy spell of the machine hits both,
and compares the medians of the realtime factor in the loop (start-up excluded). The
goal of #22: at most 2 % slower. Every process imports the tree it is given (PYTHONPATH,
which the node processes inherit); each tree's own bench_graph.py measures it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_headless_study import REPO, export_tree, worker_env  # noqa: E402

#: The commit before the guards.
BEFORE = "9b756d2"
GOAL_SLOWDOWN = 0.02


def measure(tree: Path, duration_s: float, folder: Path) -> float:
    """The lockstep loop's realtime factor with the packages of `tree`."""
    out = folder / "result.json"
    subprocess.run([sys.executable, str(tree / "bench" / "bench_graph.py"), "lockstep",
                    "--duration", str(duration_s), "--json", str(out)],
                   cwd=tree, env=worker_env(tree), check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())["lockstep"]["multi_process"]["realtime_factor_loop"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", default=BEFORE, help="git revision to compare with")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=20.0, help="scenario length (s)")
    args = parser.parse_args()
    factors: dict[str, list[float]] = {args.against: [], "this tree": []}
    with tempfile.TemporaryDirectory(prefix="bench_guards_") as scratch:
        old = Path(scratch) / "old"
        old.mkdir()
        export_tree(args.against, old)
        bench = subprocess.run(["git", "-C", str(REPO), "archive", args.against, "bench"],
                               check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=bench, check=True)
        for k in range(args.repeats):
            for label, tree in ((args.against, old), ("this tree", REPO)):
                with tempfile.TemporaryDirectory() as folder:
                    factors[label].append(measure(tree, args.duration, Path(folder)))
                print(f"  run {k + 1}/{args.repeats} {label}: {factors[label][-1]:.2f}x "
                      "real time in the loop", flush=True)
    before = statistics.median(factors[args.against])
    after = statistics.median(factors["this tree"])
    slowdown = before / after - 1.0
    print(f"\nlockstep loop, {args.duration:g} s scenario, median of {args.repeats}: "
          f"{args.against} {before:.2f}x, this tree {after:.2f}x real time; "
          f"{100 * slowdown:+.1f} % time per period (goal <= {100 * GOAL_SLOWDOWN:g} %: "
          f"{'met' if slowdown <= GOAL_SLOWDOWN else 'missed'})")


if __name__ == "__main__":
    main()
