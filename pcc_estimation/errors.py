"""The project's error types: every user-facing fault is a :class:`PccError`.

``pcc`` prints a ``PccError`` (and an ``OSError``, a file problem) as one line and exits 2; any
other exception is a bug and keeps its traceback. Each module raises a subclass for the faults of
its inputs (a recording, a bag, a port, a motor, an output folder), at the place the fault is
found, with a message that names the file (row, column, topic, port or motor) and what is wrong.
"""

from __future__ import annotations

__all__ = ["PccError", "OutputError", "UsageError"]


class PccError(Exception):
    """A fault of the user's input, files or devices; ``str()`` is one line saying where."""


class OutputError(PccError):
    """An output that would overwrite something (an existing result, or an input)."""


class UsageError(PccError, RuntimeError):
    """A request that cannot be carried out this way (a missing optional package, an offline-only
    estimator run live); also a ``RuntimeError``, as these were before."""
