"""Per-update latency of the fixed-lag smoother at 100 Hz (issue 17), as a table.

Simulates ``seed-dynamic`` at ``--rate`` Hz (2 segments, lag 1 s by default), calibrates and
times every ``step``, once per window solver (``--solver``: the numpy window, gtsam's ISAM2):
the median, p99 and max per-update latency over the frames after the first ``--skip`` seconds of
estimation (the window filling), in wall time and in this process's CPU time (the machine is
shared: CPU time is what other processes disturb least), for ISAM2 the number of updates in
which it took a batch step (reordered and relinearised every factor of the window: its spikes),
and the time of the calibration window's catch-up (its frames estimated late, as the live loop
does). Each configuration runs ``--repeats`` times; the table shows the repeat with the lowest
CPU p99. One BLAS thread, as the ``pcc`` command runs (:mod:`pcc_estimation.blas`).

    python experiments/smoother_latency.py --rate 100 --seconds 20 --repeats 3
    python experiments/smoother_latency.py --solver isam2 --param marginalize_every=1
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

from pcc_estimation.blas import single_blas_thread

single_blas_thread()  # before numpy loads

import numpy as np  # noqa: E402

from pcc_estimation.calibration import calibrate  # noqa: E402
from pcc_estimation.estimators import frames_of, make_estimator  # noqa: E402
from pcc_estimation.recording import Recording  # noqa: E402
from pcc_estimation.simulate import SCENARIOS, simulate_recording  # noqa: E402


def latencies(rec: Recording, params: dict[str, str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame ``step`` wall and CPU times, s, (frames,) each, and whether ISAM2 took a batch
    step in that frame's update (frames,) bool (never, for the numpy window)."""
    est = make_estimator("smoother", **params)
    est.reset(calibrate(rec))
    wall, cpu = np.empty(len(rec)), np.empty(len(rec))
    batch = np.zeros(len(rec), dtype=bool)
    for k, f in enumerate(frames_of(rec)):
        t0, c0 = time.perf_counter(), time.process_time()
        est.step(f)
        wall[k], cpu[k] = time.perf_counter() - t0, time.process_time() - c0
        smoother = est.state.smoother
        if hasattr(smoother, "getISAM2Result"):
            batch[k] = smoother.getISAM2Result().getBatchReorderTriggered()
    return wall, cpu, batch


def summary(rec: Recording, wall: np.ndarray, cpu: np.ndarray, batch: np.ndarray, skip: float):
    """The table's numbers: latencies in ms, counts."""
    straight = rec.meta.calibration.straight_until
    window = rec.t <= straight
    live = rec.t > straight + skip
    out: dict[str, float] = {}
    for name, lat in (("wall", 1e3 * wall), ("cpu", 1e3 * cpu)):
        out[f"{name} median"] = float(np.median(lat[live]))
        out[f"{name} p99"] = float(np.percentile(lat[live], 99))
        out[f"{name} max"] = float(lat[live].max())
    out["batch steps"] = int(batch[live].sum())
    out["updates"] = int(live.sum())
    out["catch-up"] = float(1e3 * wall[window].sum())
    out["window frames"] = int(window.sum())
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the latency table; 0 on success."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--rate", type=float, default=100.0, help="frame rate, Hz")
    ap.add_argument("--seconds", type=float, default=20.0, help="recording length, s")
    ap.add_argument("--skip", type=float, default=1.0, help="estimation time not counted, s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument(
        "--solver",
        action="append",
        choices=("window", "isam2"),
        help="window solver(s) to time (repeatable; default: both)",
    )
    args = ap.parse_args(argv)
    sc = replace(
        SCENARIOS["seed-dynamic"],
        duration=args.seconds,
        rate_hz=args.rate,
        raw=False,
        mocap=False,
        name="latency",
    )
    rec = simulate_recording(sc)
    params = dict(kv.split("=", 1) for kv in args.param)
    print(
        f"smoother, {args.rate:g} Hz, {rec.n} segments, {len(rec)} frames, params "
        f"{params or 'default'}; best of {args.repeats} (load average {os.getloadavg()[0]:.1f})"
    )
    print("| solver | time | median | p99 | max | batch steps | catch-up |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for solver in args.solver or ["window", "isam2"]:
        p = {**params, "solver": solver}
        runs = [summary(rec, *latencies(rec, p), args.skip) for _ in range(args.repeats)]
        best = min(runs, key=lambda r: r["cpu p99"])
        for name in ("wall", "cpu"):
            cells = " | ".join(f"{best[f'{name} {s}']:.2f} ms" for s in ("median", "p99", "max"))
            extra = (
                f"{best['batch steps']} of {best['updates']} | {best['catch-up']:.0f} ms for "
                f"{best['window frames']} frames"
                if name == "wall"
                else " | "
            )
            print(f"| {solver} | {name} | {cells} | {extra} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
