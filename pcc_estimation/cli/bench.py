"""``pcc bench``: speed benchmarks."""

from __future__ import annotations

import argparse


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``bench`` and its options."""
    b = sub.add_parser(
        "bench",
        help="speed benchmarks (table)",
        description="Throughput and per-frame latency of every estimator (2 segments).",
    )
    b.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    b.set_defaults(func=run)
    return b


def run(args: argparse.Namespace) -> int:
    """Print the benchmark table."""
    from ..bench import run_bench

    print(run_bench(quick=args.quick))
    return 0
