"""The ``pcc`` command line: the top-level parser assembled from the verbs, and the one error
policy.

Every sub-command exits non-zero with one line ``pcc: error: ...`` on bad input (``--debug`` shows
the traceback instead).
"""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from ..argtypes import OneLineParser
from ..errors import PccError
from . import (
    bench,
    calibrate,
    compare,
    control,
    evaluate,
    import_mocap,
    imports,
    live,
    reprocess,
    simulate,
    view,
)
from .common import _estimator_help

__all__ = ["build_parser", "main"]

#: The verbs in the order ``pcc --help`` lists them; each adds its parser and sets its ``run``.
VERBS = (
    simulate,
    reprocess,
    evaluate,
    compare,
    view,
    calibrate,
    live,
    import_mocap,
    imports,
    control,
    bench,
)


def build_parser() -> argparse.ArgumentParser:
    """The ``pcc`` argument parser (all sub-commands)."""
    p = OneLineParser(
        prog="pcc",
        description="Shape estimation for soft continuum robots from embedded IMUs "
        "(piecewise constant curvature, drift-aware).",
        epilog=_estimator_help(),
    )
    p.add_argument("--version", action="version", version=f"pcc-estimation {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one line")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for verb in VERBS:
        verb.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pcc`` console script."""
    from ..signals import Terminated, exit_signals_as_exceptions

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # SIGTERM / SIGHUP unwind like Ctrl-C: every finally and with on the way out runs
        # (motors torque off, recordings closed), then one line and 128 + the signal.
        with exit_signals_as_exceptions():
            return int(args.func(args) or 0)
    except (PccError, OSError) as e:  # user-facing faults; anything else is a bug: traceback
        if args.debug:
            raise
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"pcc: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pcc: interrupted", file=sys.stderr)
        return 130
    except Terminated as e:
        print(f"pcc: terminated ({e})", file=sys.stderr)
        return 128 + e.signum
