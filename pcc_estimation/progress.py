"""Progress of long work on stderr, on a terminal or not.

On a terminal, a tqdm bar. Otherwise (a log file, a pipe, a CI job) a bar's carriage returns
would be noise, and no output at all looks like a hang: one plain line when the task starts,
one at most every :data:`EVERY_S` seconds while it runs, and one when it ends, e.g.
``pcc compare: smoother on seed-static: 1200/2400 frames (50 %)``. stdout is never written,
so a command's results stay clean whatever is redirected.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any, TypeVar

__all__ = ["EVERY_S", "Progress", "track"]

#: Shortest interval between two plain progress lines of one task, s.
EVERY_S = 5.0

T = TypeVar("T")


class Progress:
    """Progress of one task of ``total`` items (frames, tasks) on stderr.

    Use as a context manager around the task (the start and end lines), and :meth:`wrap` the
    loop over its items (or call :meth:`update`); a task without an item loop (a vectorised
    estimator) gets its start and end lines only.

    Parameters
    ----------
    label : str
        What runs, e.g. ``"pcc compare: smoother on seed-static"``.
    total : int, optional
        Items of the task, if known.
    unit : str
        Name of the items, plural (``frames``, ``tasks``).
    enabled : bool
        False: nothing is written (``--quiet``).
    stream : file, optional
        Where to write (default: ``sys.stderr`` at the time of the call).
    tty : bool, optional
        Whether ``stream`` is a terminal (default: its ``isatty()``); a terminal gets a bar.
    every : float
        Shortest interval between two plain lines, s.
    """

    def __init__(
        self,
        label: str,
        total: int | None = None,
        unit: str = "frames",
        *,
        enabled: bool = True,
        stream: IO[str] | None = None,
        tty: bool | None = None,
        every: float = EVERY_S,
    ) -> None:
        self.label, self.total, self.unit, self.enabled = label, total, unit, enabled
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.every = every
        self.done = 0
        self._t0 = self._last = time.monotonic()
        self._bar: Any = None

    # -- the task ----------------------------------------------------------------------------
    def __enter__(self) -> Progress:
        self._t0 = self._last = time.monotonic()
        self._line("started")
        return self

    def __exit__(self, kind: object, *_: object) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        seconds = time.monotonic() - self._t0
        count = f", {self._count()}" if self.done else ""
        end = f"done{count} in {seconds:.1f} s" if kind is None else f"stopped at {self._count()}"
        self._line(end)

    # -- its items ---------------------------------------------------------------------------
    def wrap(self, items: Iterable[T]) -> Iterator[T]:
        """``items``, counting each one as done when the next is asked for. Several loops in
        turn (the chunks of a long recording) count into the same bar: it is advanced by
        :meth:`update`, not by tqdm's own iterator, which closes the bar at its loop's end."""
        for item in items:
            yield item
            self.update()

    def update(self, n: int = 1) -> None:
        """``n`` more items done; a plain line if :attr:`every` s passed since the last."""
        self.done += n
        if self.enabled and self.tty:
            if self._bar is None:
                from tqdm import tqdm

                self._bar = tqdm(
                    total=self.total, desc=self.label, unit=self._item, file=self.stream
                )
            self._bar.update(n)
            return
        now = time.monotonic()
        if now - self._last >= self.every:
            self._line(self._count())

    @property
    def _item(self) -> str:
        """The unit of one item (``frame``), for the bar."""
        return self.unit.removesuffix("s") or self.unit

    def _count(self) -> str:
        if not self.total:
            return f"{self.done} {self.unit}"
        return f"{self.done}/{self.total} {self.unit} ({100 * self.done / self.total:.0f} %)"

    def _line(self, what: str) -> None:
        """A plain line (not on a terminal, where the bar shows it)."""
        if not self.enabled or self.tty:
            return
        self._last = time.monotonic()
        print(f"{self.label}: {what}", file=self.stream, flush=True)


def track(
    items: Iterable[T], label: str, total: int | None = None, unit: str = "frames", **kw: Any
) -> Iterator[T]:
    """``items`` with their :class:`Progress` (start, lines, end) around the loop over them.

    Parameters
    ----------
    items : iterable
    label, total, unit, **kw
        As :class:`Progress`.
    """
    with Progress(label, total, unit, **kw) as p:
        yield from p.wrap(items)
