"""The parser, help layout and checked numeric option types of the command lines (``pcc`` and
``pcc simulate``'s options).

Every numeric option's ``type=`` is made by :func:`number`, so a rate of 0, a negative or NaN
duration or a fractional count stops argparse with one line giving the valid range, e.g.
``argument --rate: must be a finite number > 0 (Hz), got '0'``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import Any

__all__ = [
    "PLACEHOLDERS",
    "CommandParser",
    "OneLineParser",
    "PccHelpFormatter",
    "finite_float",
    "id_list",
    "int_at_least",
    "nonneg_float",
    "number",
    "positive_float",
    "renamed",
    "shown_default",
]


#: The placeholders (metavars) of numeric options, each with the unit its values are in (the
#: ``unit`` of its :func:`number` type; "" for a count, an index or a fraction). One placeholder
#: per meaning across every verb: ``--rate HZ`` everywhere, never ``RATE`` in one of them.
PLACEHOLDERS: dict[str, str] = {
    "HZ": "Hz",
    "S": "s",
    "M": "m",
    "DEG": "deg",
    "DEG_PER_MIN": "deg/min",
    "DEG_PER_SQRT_MIN": "deg/sqrt(min)",
    "M_PER_RAD": "m/rad",
    "FRACTION_PER_RAD": "1/rad",
    "FRACTION": "",
    "N": "",
    "SEED": "",
    "BAUD": "baud",
    # several values of one option: their units are in its help
    "IMU": "",
    "LO": "",
    "HI": "",
    "W": "",
    "X": "",
    "Y": "",
    "Z": "",
}


class PccHelpFormatter(argparse.HelpFormatter):
    """The ``--help`` layout of every ``pcc`` parser.

    - An option's default is appended to its help, ``(default: X)``, wherever it has one (not
      None or False, not a flag's), so no help text has to repeat it by hand.
    - A description or epilog of several lines is kept as written (tables, examples); a
      one-line one is wrapped to the terminal.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        shown = shown_default(action)
        if shown is None or "%(default)" in text:
            return text
        return f"{text} (default: {shown.replace('%', '%%')})"

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text.strip():
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def shown_default(action: argparse.Action) -> str | None:
    """The default of ``action`` as ``--help`` shows it, or None where there is none to show
    (None, False, a flag's, or suppressed)."""
    d = action.default
    if d is None or d is False or d is argparse.SUPPRESS or action.nargs == 0:
        return None
    if isinstance(d, (list, tuple)):
        return " ".join(_shown(v) for v in d)
    return _shown(d)


def _shown(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``PROG: error: ...``), exit status 2,
    with :class:`PccHelpFormatter` help.

    Sub-parsers made with ``add_subparsers`` are of :class:`CommandParser`, so every verb's
    errors are one line too, and name the verb.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", PccHelpFormatter)
        super().__init__(*args, **kwargs)

    def add_subparsers(self, **kwargs: Any) -> Any:
        kwargs.setdefault("parser_class", CommandParser)
        return super().add_subparsers(**kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class CommandParser(OneLineParser):
    """The parser of one sub-command (``pcc control``, ``pcc import rosbag``): an argument it
    does not know is its own error (``pcc control: error: unrecognized arguments: ... (see pcc
    control --help)``), not handed up to the top-level parser to report as its own."""

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:  # type: ignore[override]
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras


def number(
    unit: str = "",
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    integer: bool = False,
) -> Callable[[str], float]:
    """An argparse ``type=``: a finite number (or integer) within the given bounds.

    Parameters
    ----------
    unit : str
        Shown after the range in the message.
    ge, gt, le, lt : float, optional
        Closed or open lower and upper bounds.
    integer : bool
        Parse an integer (``2.5`` is refused).

    Returns
    -------
    callable
        ``str -> float`` (or ``int``) raising ``argparse.ArgumentTypeError`` with the range.
    """
    low, high = (gt if gt is not None else ge), (lt if lt is not None else le)
    if low is not None and high is not None:
        rng = (
            f" in {'(' if gt is not None else '['}{low:g}, {high:g}{')' if lt is not None else ']'}"
        )
    elif low is not None:
        rng = f" {'>' if gt is not None else '>='} {low:g}"
    elif high is not None:
        rng = f" {'<' if lt is not None else '<='} {high:g}"
    else:
        rng = ""
    what = ("an integer" if integer else "a finite number") + rng + (f" ({unit})" if unit else "")

    def convert(text: str) -> float:
        try:
            x: float = int(text) if integer else float(text)
        except ValueError:
            x = math.nan
        ok = math.isfinite(x)
        ok = ok and (gt is None or x > gt) and (ge is None or x >= ge)
        ok = ok and (lt is None or x < lt) and (le is None or x <= le)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return x

    convert.__name__ = "integer" if integer else "number"
    convert.unit = unit  # type: ignore[attr-defined]  # for the --help checks (PLACEHOLDERS)
    return convert


def renamed(new: str) -> type[argparse.Action]:
    """An ``action=`` for the old name of an option renamed ``new``: it stores like ``new``
    (give it ``dest=`` and ``type=`` as ``new``'s, and ``help=argparse.SUPPRESS``) and prints a
    note on stderr that the old name is going."""

    class Renamed(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):  # noqa: D102
            print(
                f"{parser.prog}: note: {option_string} is deprecated and goes in the next "
                f"release: use {new}",
                file=sys.stderr,
            )
            setattr(namespace, self.dest, values)

    return Renamed


def positive_float(unit: str = "") -> Callable[[str], float]:
    """A finite number > 0."""
    return number(unit, gt=0)


def nonneg_float(unit: str = "") -> Callable[[str], float]:
    """A finite number >= 0."""
    return number(unit, ge=0)


def finite_float(unit: str = "") -> Callable[[str], float]:
    """Any finite number."""
    return number(unit)


def int_at_least(low: int, unit: str = "") -> Callable[[str], float]:
    """An integer >= ``low``."""
    return number(unit, ge=low, integer=True)


def id_list(low: int, high: int) -> Callable[[str], list[int]]:
    """Comma-separated distinct integer IDs in ``[low, high]`` (e.g. Dynamixel IDs 0..252), as
    a list of int."""
    what = f"comma-separated distinct integers in [{low}, {high}]"

    def convert(text: str) -> list[int]:
        try:
            ids = [int(x) for x in text.split(",")]
        except ValueError:
            ids = []
        if not ids or len(set(ids)) != len(ids) or not all(low <= i <= high for i in ids):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return ids

    convert.__name__ = "ids"
    return convert
