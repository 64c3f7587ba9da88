"""Every parser of ``pcc`` (verbs and nested formats): help texts, placeholders and defaults,
and an unknown option reported by the verb it was given to."""

from __future__ import annotations

import argparse
import re

import pytest

from pcc_estimation.argtypes import PLACEHOLDERS, shown_default
from pcc_estimation.cli import build_parser, main


def _parsers(parser: argparse.ArgumentParser):
    """``parser`` and every sub-command parser under it, at any depth."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                yield from _parsers(sub)


PARSERS = {p.prog: p for p in _parsers(build_parser())}
SKIP = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)


def _normal(text: str) -> str:
    """Help text with argparse's wrapping undone (line breaks, also after a hyphen)."""
    return " ".join(re.sub(r"-\n\s+", "-", text).split())


def test_every_nested_parser_is_walked():
    assert {"pcc import rosbag", "pcc import table", "pcc control", "pcc live"} <= set(PARSERS)


@pytest.mark.parametrize("prog", sorted(PARSERS))
def test_options_have_help_units_and_defaults(prog):
    parser = PARSERS[prog]
    text = _normal(parser.format_help())
    for a in parser._actions:
        if isinstance(a, SKIP) or a.help == argparse.SUPPRESS:
            continue
        name = (a.option_strings or [a.dest])[0]
        assert a.help and a.help.strip(), f"{prog} {name}: no help"
        assert a.type not in (int, float), f"{prog} {name}: use argtypes.number (a checked range)"
        unit = getattr(a.type, "unit", None)
        if unit is not None:  # a number: its placeholders say what it is, in its unit
            parts = a.metavar if isinstance(a.metavar, tuple) else (a.metavar,)
            for mv in parts:
                assert mv in PLACEHOLDERS, f"{prog} {name}: placeholder {mv!r} not in PLACEHOLDERS"
            if len(parts) == 1:
                assert PLACEHOLDERS[parts[0]] == unit, f"{prog} {name} {parts[0]}: unit {unit!r}"
        shown = shown_default(a)
        if shown is not None:
            assert _normal(f"(default: {shown})") in text, f"{prog} {name}: default not shown"


@pytest.mark.parametrize(
    ("argv", "verb", "bad"),
    [
        (
            ["control", "--bogus", "1", "--target", "0", "0", "--record", "r"],
            "pcc control",
            "--bogus 1",
        ),
        (
            ["import", "table", "l.csv", "--spec", "s", "--out", "o", "--bogus"],
            "pcc import table",
            "--bogus",
        ),
    ],
)
def test_an_unknown_option_is_the_verbs_error(argv, verb, bad, capsys):
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == f"{verb}: error: unrecognized arguments: {bad} (see {verb} --help)"


def test_live_calibration_seconds_renamed_straight_until(capsys):
    args = build_parser().parse_args(["live", "--straight-until", "1.5"])
    assert args.straight_until == 1.5 and capsys.readouterr().err == ""
    args = build_parser().parse_args(["live", "--calibration", "2.5"])  # the old name, going
    assert args.straight_until == 2.5
    assert "--calibration is deprecated" in capsys.readouterr().err
