"""Checked numeric option types for the command lines (``pcc`` and ``pcc simulate``'s options).

Every numeric option's ``type=`` is made by :func:`number`, so a rate of 0, a negative or NaN
duration or a fractional count stops argparse with one line giving the valid range, e.g.
``argument --rate: must be a finite number > 0 (Hz), got '0'``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = [
    "OneLineParser",
    "finite_float",
    "id_list",
    "int_at_least",
    "nonneg_float",
    "number",
    "positive_float",
]


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``PROG: error: ...``), exit status 2.

    Sub-parsers made with ``add_subparsers`` inherit the class, so every verb's errors are.
    """

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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
    return convert


def positive_float(unit: str = "") -> Callable[[str], float]:
    """A finite number > 0."""
    return number(unit, gt=0)


def nonneg_float(unit: str = "") -> Callable[[str], float]:
    """A finite number >= 0."""
    return number(unit, ge=0)


def finite_float(unit: str = "") -> Callable[[str], float]:
    """Any finite number."""
    return number(unit)


def int_at_least(low: int) -> Callable[[str], float]:
    """An integer >= ``low``."""
    return number(ge=low, integer=True)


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
