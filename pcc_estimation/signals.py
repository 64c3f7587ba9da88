"""Signals as exceptions, so every way out of a command runs the same clean-up.

Python turns SIGINT into ``KeyboardInterrupt``, which unwinds the stack through every ``finally``
and ``with``; SIGTERM (``kill``) and SIGHUP (a closed terminal) end the process at once by
default, leaving tendon motors torqued and files half written. :func:`exit_signals_as_exceptions`
(what ``pcc``'s ``main`` runs every command in) makes SIGTERM and SIGHUP raise
:class:`Terminated` the same way, and keeps SIGINT's ``KeyboardInterrupt``:

- Only the first signal is raised; later ones, while the command is already on its way out, are
  ignored, so a second Ctrl-C cannot cut a clean-up short. Every clean-up of the project is
  bounded in time (joins and device transactions have timeouts).
- Inside :func:`deferred` (switching motors off), a signal is held and raised when the block
  ends, never in the middle of it.
- A signal the process inherited as ignored (``nohup``, a background job's SIGINT) stays
  ignored.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "deferred", "exit_signals_as_exceptions", "signal_name"]

#: Signals turned into exceptions (SIGHUP does not exist on Windows).
EXIT_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)


class Terminated(BaseException):
    """The process was asked to stop by a signal (a ``BaseException``, like
    ``KeyboardInterrupt``, so ``except Exception`` does not swallow it).

    Parameters
    ----------
    signum : int
        The signal; the command's exit status is ``128 + signum``.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal_name(signum))
        self.signum = signum


def signal_name(signum: int) -> str:
    """``"SIGTERM"`` for 15, and so on."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class _State:
    installed = False
    stopping = False  # one signal raised already: the command is on its way out
    depth = 0  # nesting of deferred()
    pending: int | None = None  # a signal held by deferred()


_state = _State()


def _exception(signum: int) -> BaseException:
    if signum == signal.SIGINT:
        return KeyboardInterrupt()
    return Terminated(signum)


def _handler(signum: int, frame: object) -> None:
    if _state.stopping:
        return
    if _state.depth:
        if _state.pending is None:
            _state.pending = signum
        return
    _state.stopping = True
    raise _exception(signum)


@contextlib.contextmanager
def exit_signals_as_exceptions() -> Iterator[None]:
    """Within the block, SIGINT raises ``KeyboardInterrupt`` and SIGTERM / SIGHUP raise
    :class:`Terminated`, in the main thread (see the module docstring). Elsewhere than in the
    main thread, or nested, it does nothing."""
    if threading.current_thread() is not threading.main_thread() or _state.installed:
        yield
        return
    previous = {}
    try:
        for s in EXIT_SIGNALS:
            if signal.getsignal(s) is not signal.SIG_IGN:
                previous[s] = signal.signal(s, _handler)
        _state.installed, _state.stopping, _state.depth, _state.pending = True, False, 0, None
        yield
    finally:
        _state.stopping = True  # a signal now would interrupt restoring the handlers
        for s, h in previous.items():
            signal.signal(s, h)
        _state.installed = False


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold exit signals until the block ends (for steps that must not be cut in the middle,
    such as switching every motor off). A held signal is raised when the block ends normally;
    if the block raises, that exception goes on and the signal is dropped (the command is on
    its way out already). Only effective under :func:`exit_signals_as_exceptions`."""
    _state.depth += 1
    ok = False
    try:
        yield
        ok = True
    finally:
        _state.depth -= 1
        if _state.depth == 0 and _state.pending is not None:
            signum, _state.pending = _state.pending, None
            if ok and not _state.stopping:
                _state.stopping = True
                raise _exception(signum)
            _state.stopping = True
