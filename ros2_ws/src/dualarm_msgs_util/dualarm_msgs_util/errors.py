"""The project's expected failures: one base class, and the few kinds callers tell apart.

A `DualarmError` is bad input a user or a neighbour gave (a file, a parameter, a message,
a bag): a tool reports it in one line and exits 2, a node refuses it and goes on.
Anything else raised is a bug and shows its traceback.
"""

from __future__ import annotations


class DualarmError(Exception):
    """An expected failure; the message names the culprit."""


class RefusedInput(DualarmError, ValueError):
    """A message or request a node refuses. `kind` is one of a small fixed set of reasons
    (for counting and throttled logging: never built from the input itself)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind
