"""The line between bad input and bugs at the tools' boundary (issue #19, typed errors).

Bad input (a DualarmError) ends a tool with status 2 and one line; anything else is a bug
and must show as one: the exception propagates with its traceback (Python's status 1).
`dualarm` used to turn every ValueError, OSError and RuntimeError into the one line of
bad input, so a numpy error (np.linalg.LinAlgError is a ValueError) in a metric or a
broken invariant in a loader read as the user's fault, with no traceback.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dualarm_msgs_util import recorder_node, replayer_node
from dualarm_study import cli, runner, spec

from ..conftest import CONFIG, REPO, assert_one_line_error, dualarm_in_process

#: Internal errors as a bug raises them: the first three were reported as bad input.
INTERNAL_ERRORS = [
    np.linalg.LinAlgError("Singular matrix"),
    RuntimeError("an invariant broke"),
    FileNotFoundError(2, "No such file or directory", "/tmp/dualarm-internal"),
    ZeroDivisionError("float division by zero"),
    FloatingPointError("overflow encountered in multiply"),
]


def _raising(error: BaseException):
    def broken(*_args: object, **_kwargs: object) -> None:
        raise error
    return broken


def _short_scenario(tmp_path) -> str:
    """The paper's scenario cut to its first two phases, 12 s (about a second headless)."""
    text = (CONFIG / "study_paper.yaml").read_text()
    text = text[: text.index("      p3_arm1_joint1_reversed:")].replace("duration_s: 40.0",
                                                                        "duration_s: 12.0")
    path = tmp_path / "short.yaml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("error", INTERNAL_ERRORS, ids=lambda e: type(e).__name__)
def test_an_internal_error_while_loading_propagates(monkeypatch, capsys, tmp_path, error):
    monkeypatch.setattr(spec, "load_spec", _raising(error))
    with pytest.raises(type(error)) as raised:
        cli.main(["study", "--headless", "--quiet", "--out", str(tmp_path / "out")])
    assert raised.value is error
    assert "dualarm: error:" not in capsys.readouterr().err


def test_a_numpy_error_in_a_metric_propagates(monkeypatch, capsys, tmp_path):
    """After a real headless run: the metrics of the run hit the numpy error."""
    error = np.linalg.LinAlgError("SVD did not converge")
    monkeypatch.setattr(runner, "run_metrics", _raising(error))
    with pytest.raises(np.linalg.LinAlgError) as raised:
        cli.main(["study", "--headless", "--quiet", "--controllers", "proposed",
                  "--scenario", _short_scenario(tmp_path), "--out", str(tmp_path / "out")])
    assert raised.value is error
    assert "dualarm: error:" not in capsys.readouterr().err


#: `dualarm` as its console script runs it, with the scenario loader broken by a bug.
BROKEN_CLI = """
import sys
import numpy as np
import dualarm_study.spec
def broken(*args, **kwargs):
    raise np.linalg.LinAlgError("Singular matrix")
dualarm_study.spec.load_spec = broken
from dualarm_study.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_the_process_shows_the_traceback_and_exits_1(tmp_path):
    result = subprocess.run([sys.executable, "-c", BROKEN_CLI, "study", "--headless",
                             "--out", str(tmp_path / "out")], cwd=REPO, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 1, result.stderr
    assert "Traceback (most recent call last)" in result.stderr
    assert result.stderr.rstrip().endswith("numpy.linalg.LinAlgError: Singular matrix")
    assert "dualarm: error:" not in result.stderr


@pytest.mark.parametrize("args, needles", [
    (["study", "--headless", "--controllers", ","], ["--controllers", "at least one"]),
    (["sweep", "--jobs", "0"], ["--jobs", "at least 1"]),
    (["report", "no_such_bag"], ["no_such_bag", "no such bag"]),
    (["bag", "recover", "no_such_bag"], ["no_such_bag", "no such bag folder"]),
], ids=["controllers", "jobs", "report", "recover"])
def test_bad_input_is_still_one_line_and_status_2(capsys, tmp_path, args, needles):
    assert_one_line_error(dualarm_in_process(capsys, *args, *(
        ["--out", str(tmp_path / "out")] if args[0] in ("study", "report", "sweep") else [])),
        *needles)


def test_an_unwritable_out_is_one_line(capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    result = dualarm_in_process(capsys, "report", "no_such_bag", "--out",
                                str(blocker / "out"))
    assert_one_line_error(result, str(blocker / "out"), "cannot write")


# ------------------------------------------------- a node process that ends in a study


def test_a_study_tells_a_nodes_refusal_from_its_crash(tmp_path):
    """A node that exits 2 said why in one line (bad input); one that exits 1 printed a
    traceback (a bug). The study reported both as "exited with status N", one line and
    status 2 from the CLI."""
    from dualarm_msgs_util.errors import DualarmError
    from dualarm_study.graph_collector import GraphStudyError
    from dualarm_study.node_processes import node_exit_error

    (tmp_path / "controller.log").write_text(
        "[INFO] [controller]: starting\nerror: controller: parameter 'law' must be one of "
        "proposed, ssmc, ssmc_tde, ctc, got 'pid'\n")
    refused = node_exit_error("controller", 2, tmp_path)
    assert isinstance(refused, GraphStudyError)
    assert str(refused) == (f"the controller node exited with status 2: controller: "
                            f"parameter 'law' must be one of proposed, ssmc, ssmc_tde, ctc, "
                            f"got 'pid' (see {tmp_path / 'controller.log'})")
    (tmp_path / "simulator.log").write_text("Traceback (most recent call last):\n"
                                            "ZeroDivisionError: float division by zero\n")
    crashed = node_exit_error("simulator", 1, tmp_path)
    assert not isinstance(crashed, DualarmError)
    assert str(tmp_path / "simulator.log") in str(crashed) and "internal error" in str(crashed)
    killed = node_exit_error("scenario", -9, None)
    assert isinstance(killed, GraphStudyError) and "SIGKILL" in str(killed)


# ------------------------------------------------------------ the tools' run_tool


def test_a_tools_bad_option_is_one_line_and_status_2(capsys):
    assert recorder_node.main(["--duration", "-1"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["recorder: error: --duration: must be > 0 s, got -1.0"], lines


def test_a_tools_missing_bag_is_one_line_and_status_2(capsys, tmp_path):
    assert replayer_node.main([str(tmp_path / "nope")]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines == [f"replayer: error: {tmp_path / 'nope'}: no such bag"], lines


@pytest.mark.parametrize("error", INTERNAL_ERRORS[:3], ids=lambda e: type(e).__name__)
def test_an_internal_error_in_a_tool_propagates(monkeypatch, capsys, error):
    monkeypatch.setattr(recorder_node, "selected_topics", _raising(error))
    with pytest.raises(type(error)) as raised:
        recorder_node.main(["--duration", "1"])
    assert raised.value is error
    assert "error:" not in capsys.readouterr().err
