"""One owner per value (#19 item 3): every value a run uses is read from where it is
owned, and a missing required one is an error naming the file and the field."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from dualarm_controller.gains import load_controller_config
from dualarm_msgs_util.config import RATE_PARAMETER, WILDCARD_NODE, ConfigError

from ..conftest import CONFIG


def _write(data: dict, path: Path) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_a_controller_file_without_the_rate_is_refused_naming_it(tmp_path):
    """The rate fell back to a silent 100.0 in gains.py when the file had none."""
    data = yaml.safe_load((CONFIG / "controller.yaml").read_text())
    del data[WILDCARD_NODE]
    path = _write(data, tmp_path / "controller.yaml")
    with pytest.raises(ConfigError) as info:
        load_controller_config(path, 2, 3)
    assert info.value.source == str(path)
    assert info.value.field == f"{WILDCARD_NODE}.{RATE_PARAMETER}"
