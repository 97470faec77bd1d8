"""The one `main` every node entry point shares: init, build, spin, clean errors.

A bad parameter or configuration file stops the node at start-up with exit status 2
and one line naming the parameter or file, like the `dualarm` command line.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

from . import runtime as rt
from .config import ConfigError

EXIT_CONFIG = 2


def run_node(build: Callable[[], Any], args: Sequence[str] | None = None) -> None:
    """Start the middleware with `args` (default sys.argv), build the node, spin it."""
    try:
        rt.init(args=list(args) if args is not None else None)
        wrapper = build()
    except (ConfigError, rt.ParameterError, rt.BackendError, ValueError, OSError) as exc:
        sys.stderr.write(f"error: {str(exc).splitlines()[0] if str(exc) else exc!r}\n")
        rt.shutdown()
        sys.exit(EXIT_CONFIG)
    except KeyboardInterrupt:
        rt.shutdown()
        sys.exit(130)
    rt.spin(wrapper.node)
