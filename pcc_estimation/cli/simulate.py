"""``pcc simulate``: write a simulated recording."""

from __future__ import annotations

import argparse

from ..recording import RECORDING_FILES, read_recording
from .common import _check_output, add_force


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``simulate`` and its options (the simulator's own, from :mod:`..simulate`)."""
    from ..simulate import add_scenario_arguments

    s = sub.add_parser(
        "simulate",
        help="write a simulated recording",
        description="Simulate a tendon-driven PCC robot with drifting IMUs and write a "
        "pcc-recording/1 folder (seeded, reproducible).",
    )
    s.add_argument("--out", required=True, help="recording folder to write")
    add_scenario_arguments(s)
    add_force(s)
    s.set_defaults(func=run)
    return s


def run(args: argparse.Namespace) -> int:
    """Simulate the scenario the options describe and write it to ``--out``."""
    from ..simulate import scenario_from_args, write_simulation

    _check_output(args, args.out, writes=RECORDING_FILES)
    scenario = scenario_from_args(args)
    path = write_simulation(scenario, args.out, force=args.force)
    rec = read_recording(path)
    print(
        f"wrote {path} ({len(rec)} frames, {rec.n} segments, {rec.t[-1] - rec.t[0]:.1f} s "
        f"at {rec.meta.rate_hz:g} Hz, scenario {scenario.name!r}, seed {scenario.seed})"
    )
    return 0
