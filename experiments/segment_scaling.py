"""Step latency of closed-form, EKF, graph and smoother at 2, 4 and 8 segments (issue 17).

The rows the full ``pcc bench`` adds, alone and with repeats: 10 s of the dynamic preset at
35 Hz (the public 8-BNO055 bag's rate), segments of 0.1 m.

Usage::

    python experiments/segment_scaling.py [--repeats N] [--duration S] [--segments N ...]
"""

from __future__ import annotations

import argparse

import pandas as pd

from pcc_estimation.bench import segment_rows


def main(argv: list[str] | None = None) -> int:
    """Print the table (latencies in ms); returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs per cell, least kept")
    ap.add_argument("--duration", type=float, default=10.0, help="recording length, s")
    ap.add_argument("--segments", type=int, nargs="+", default=[2, 4, 8], help="sizes")
    args = ap.parse_args(argv)
    df = pd.DataFrame(segment_rows(args.duration, args.repeats, tuple(args.segments)))
    df["value"] = (df["value"] / 1e3).map(lambda v: f"{v:.2f}")
    df["unit"] = "ms"
    print(df.to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
