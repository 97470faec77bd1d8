"""The output folder of a study or a report: checked before the work starts."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from dualarm_msgs_util.errors import ConfigError


def prepare_output_dir(path: str | os.PathLike[str]) -> Path:
    """Create ``path`` if needed and make sure we can write there, before a long run
    (a read-only --out used to fail only once the whole study had run).

    Raises:
        ConfigError: naming the folder (the user's --out) and why.
    """
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise ConfigError(out, "", f"cannot write the output folder there "
                                   f"({exc.strerror or exc})") from None
    return out
