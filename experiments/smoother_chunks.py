"""The smoother's whole-recording batch mode on long recordings (issue 17), as a table.

Simulates the seed's static protocol (``seed-static``, 2 segments, 20 Hz; 15 min holds from
2.5 h on, as ``pcc bench``) for each ``--minutes``, calibrates once and times
``SmootherEstimator.run`` with ``batch=1`` three ways: one piece (``chunk=0``), on overlapping
chunks solved one after the other here, and the same chunks on ``--workers`` local Dask worker
processes (the cluster started and stopped inside the timing, as ``pcc reprocess`` does; or on
``--scheduler``; ``--workers 0``: no Dask). Each is the fastest of ``--repeats`` runs, wall
time and this process's CPU time (the machine is shared); the chunked results are compared with
the one-piece one: the largest ``|difference| / std`` over every q and drift column, and the
largest difference.

    python experiments/smoother_chunks.py --minutes 10 150 --repeats 3
    python experiments/smoother_chunks.py --minutes 150 --param chunk=600
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from functools import partial

import numpy as np
import pandas as pd

from pcc_estimation.calibration import calibrate
from pcc_estimation.estimators import make_estimator
from pcc_estimation.simulate import SCENARIOS, simulate_recording
from pcc_estimation.sweep import run_tasks


def recording(minutes: float, rate_hz: float = 20.0):
    """The static protocol for ``minutes`` at ``rate_hz`` (holds of 15 min from 2.5 h)."""
    base = SCENARIOS["seed-static"]
    hold = 900.0 if minutes >= 150 else base.hold
    sc = replace(
        base,
        name="chunks",
        duration=60.0 * minutes,
        rate_hz=rate_hz,
        hold=hold,
        raw=False,
        mocap=False,
    )
    return simulate_recording(sc)


def timed(fn, repeats: int) -> tuple[pd.DataFrame, float, float]:
    """``fn()``'s result and the fastest of ``repeats`` wall and CPU times, s."""
    best = (np.inf, np.inf)
    out = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, (time.perf_counter() - t0, time.process_time() - c0))
    return out, best[0], best[1]


def against(one: pd.DataFrame, other: pd.DataFrame) -> tuple[float, float]:
    """Largest ``|other - one| / std(one)`` and ``|other - one|`` over q and drift, rad."""
    cols = [c for c in one.columns if f"{c}_std" in one.columns]
    diff = np.abs(other[cols].to_numpy() - one[cols].to_numpy())
    std = one[[f"{c}_std" for c in cols]].to_numpy()
    return float(np.nanmax(diff / std)), float(np.nanmax(diff))


def _run(rec, cal, params: dict, mapper) -> pd.DataFrame:
    """The smoother's batch mode with ``params``, its chunks mapped by ``mapper`` (or here)."""
    return make_estimator("smoother", batch=1, **params).run(rec, cal, map_chunks=mapper)


def main(argv: list[str] | None = None) -> int:
    """Print the table; 0 on success."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[10.0, 150.0])
    ap.add_argument("--rate", type=float, default=20.0, help="frame rate, Hz")
    ap.add_argument(
        "--workers", type=int, default=2, help="local Dask worker processes (0: no Dask row)"
    )
    ap.add_argument("--scheduler", help="a Dask scheduler's address instead of local workers")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    params = dict(kv.split("=", 1) for kv in args.param)
    mapper = partial(run_tasks, scheduler=args.scheduler, workers=args.workers)
    print(
        f"smoother batch=1, seed-static, 2 segments, {args.rate:g} Hz, params "
        f"{params or 'default'}; fastest of {args.repeats} (load average "
        f"{os.getloadavg()[0]:.1f}, {os.cpu_count()} cores)"
    )
    print("| recording | run | wall s | CPU s here | max abs diff / std | max abs diff, rad |")
    print("|---|---|---:|---:|---:|---:|")
    where = args.scheduler or f"{args.workers} local Dask workers"
    for minutes in args.minutes:
        rec = recording(minutes, args.rate)
        cal = calibrate(rec)
        label = f"{minutes:g} min ({len(rec)} frames)"
        one, wall, cpu = timed(partial(_run, rec, cal, {**params, "chunk": 0}, None), args.repeats)
        print(f"| {label} | one piece | {wall:.1f} | {cpu:.1f} | | |")
        runs = [("chunks, here", None)]
        if args.workers or args.scheduler:
            runs.append((f"chunks, {where}", mapper))
        for name, m in runs:
            df, wall, cpu = timed(partial(_run, rec, cal, params, m), args.repeats)
            ratio, diff = against(one, df)
            print(f"| {label} | {name} | {wall:.1f} | {cpu:.1f} | {ratio:.3f} | {diff:.1e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
