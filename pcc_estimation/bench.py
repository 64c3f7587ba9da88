"""Speed benchmarks behind ``pcc bench`` (2 segments, 20 Hz, simulated; the full run adds the
step latency of each estimator at 2, 4 and 8 segments, 35 Hz, and the smoother's batch mode on
the 2.5 h recording, its chunks here and on two local Dask workers).

Timings are wall-clock on whatever machine runs them; the README quotes one run.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from functools import partial

import numpy as np
import pandas as pd

from .calibration import calibrate
from .estimators import frames_of, make_estimator
from .recording import Recording, read_recording, write_recording
from .simulate import SCENARIOS, Scenario, resize_scenario, simulate_recording

__all__ = ["run_bench", "bench_rows", "segment_rows", "memory_rows", "write_long_recording"]

LONG_S = 2.5 * 3600.0  # the seed's static experiment: nine poses of 15 min
SEGMENTS = (2, 4, 8)  # the scaling rows: up to the 8 IMUs of real arms
SEGMENT_RATE_HZ = 35.0  # the public 8-BNO055 bag's rate
SEGMENT_LENGTH_M = 0.1  # per segment
# The memory rows' recordings: (hours, Hz), the last far longer than memory would hold whole.
MEMORY_RUNS = ((1 / 6, 20.0), (2.5, 20.0), (24.0, 100.0))
MEMORY_RUNS_QUICK = ((1 / 6, 20.0),)
# ... and which of them are also run in one piece (read whole: the peak grows with the length).
ONE_PIECE_MAX_FRAMES = 400_000


def _scenario(duration: float) -> Scenario:
    base = SCENARIOS["seed-static"]
    return replace(
        base,
        name="bench",
        duration=duration,
        hold=900.0 if duration >= LONG_S else base.hold,
        raw=False,
        mocap=False,
    )


def _latency(
    name: str,
    rec: Recording,
    frames: int,
    batch_steps: list[bool] | None = None,
    params: dict[str, object] | None = None,
) -> np.ndarray:
    """Per-frame ``step`` latencies in us over the first ``frames`` frames after calibration.

    ``batch_steps`` (the smoother with ``solver="isam2"`` only) receives, per frame, whether
    gtsam's ISAM2 took a batch step in its update (reordered and relinearised every factor of
    the window: its spikes)."""
    est = make_estimator(name, **(params or {}))
    est.reset(calibrate(rec))
    out = []
    for k, f in enumerate(frames_of(rec)):
        if k >= frames:
            break
        t0 = time.perf_counter()
        est.step(f)
        out.append(time.perf_counter() - t0)
        if batch_steps is not None:
            batch_steps.append(est.state.smoother.getISAM2Result().getBatchReorderTriggered())
    return 1e6 * np.array(out)


def bench_rows(quick: bool = False) -> pd.DataFrame:
    """Measure and return the benchmark table (one row per measurement).

    Parameters
    ----------
    quick : bool
        Short recordings (a smoke test, seconds); the full run simulates 2.5 h at 20 Hz.
    """
    rows: list[dict[str, object]] = []
    long_s = 600.0 if quick else LONG_S
    rec = simulate_recording(_scenario(long_s))
    F, n = len(rec), rec.n
    hours = long_s / 3600
    label = f"{hours:.2f} h at 20 Hz ({F} frames)"
    cal = calibrate(rec)
    for name in ("closed-form", "baseline"):
        est = make_estimator(name)
        t0 = time.perf_counter()
        est.run(rec, cal)
        dt = time.perf_counter() - t0
        rows.append(
            {
                "measurement": f"{name} offline, segment-frames/s",
                "value": F * n / dt,
                "unit": "1/s",
                "note": label,
            }
        )
        rows.append(
            {
                "measurement": f"{name} reprocess {label}",
                "value": dt,
                "unit": "s",
                "note": "vectorised run(), calibration excluded",
            }
        )
    # Streaming estimators are timed on a slice and extrapolated to the long recording.
    n_stream = 1000 if quick else 10000
    for name in ("baseline", "reference", "closed-form", "ekf"):
        lat = _latency(name, rec, n_stream)
        rows.append(
            {
                "measurement": f"{name} step latency, median",
                "value": float(np.median(lat)),
                "unit": "us",
                "note": f"{len(lat)} frames, 2 segments",
            }
        )
        rows.append(
            {
                "measurement": f"{name} step latency, p99",
                "value": float(np.percentile(lat, 99)),
                "unit": "us",
                "note": "",
            }
        )
        if name == "reference":
            rows.append(
                {
                    "measurement": f"reference reprocess {label}",
                    "value": float(lat.sum() / len(lat) * F / 1e6),
                    "unit": "s",
                    "note": f"extrapolated from {len(lat)} frames",
                }
            )
    rows += _graph_rows(quick)
    if not quick:
        rows += _long_batch_rows(rec, label)
        rows += segment_rows()
    with tempfile.TemporaryDirectory() as tmp:
        path = write_recording(os.path.join(tmp, "rec"), rec.meta, rec.frames)
        t0 = time.perf_counter()
        read_recording(path)
        rows.append(
            {
                "measurement": f"read + validate frames.csv, {label}",
                "value": time.perf_counter() - t0,
                "unit": "s",
                "note": "",
            }
        )
        rows += _whole_process_rows(path, label, repeats=1 if quick else 3)
    rows += memory_rows(MEMORY_RUNS_QUICK, one_piece=False) if quick else memory_rows()
    return pd.DataFrame(rows)


# The floor of a reprocess: a process that only reads frames.csv and writes the estimate (the
# same table, by the same writer, from a .npy that loads in milliseconds), with the imports that
# takes (pandas, the writer).
_FLOOR = """
import json, sys, numpy as np, pandas as pd
from pcc_estimation.output import atomic_to_csv
pd.read_csv(sys.argv[1])
est = pd.DataFrame(np.load(sys.argv[2]), columns=json.loads(sys.argv[3]))
atomic_to_csv(est, sys.argv[4], index=False)
"""


def _whole_process_rows(path: str, label: str, repeats: int) -> list[dict[str, object]]:
    """``pcc reprocess --estimator closed-form`` of the recording at ``path`` as a user runs it
    (a new process: imports, read, calibration, estimate, write), and the floor of the same
    reading and writing alone (``_FLOOR``), each the fastest of ``repeats`` runs, s."""
    out = os.path.join(os.path.dirname(path), "estimate.csv")
    copy = os.path.join(os.path.dirname(path), "floor.csv")
    cmd = [sys.executable, "-m", "pcc_estimation.cli", "reprocess", str(path)]
    cmd += ["--estimator", "closed-form", "--out", out, "--quiet", "--force"]

    def fastest(argv: list[str]) -> tuple[float, float]:
        """Wall-clock and CPU (user + system) time of the fastest run, s."""
        runs = []
        for _ in range(repeats):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            wall = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
            runs.append((wall, cpu))
        return min(runs)

    frames = os.path.join(path, "frames.csv")
    whole, whole_cpu = fastest(cmd)
    estimate = pd.read_csv(out)
    table = os.path.join(os.path.dirname(path), "estimate.npy")
    np.save(table, estimate.to_numpy())
    names = json.dumps(list(estimate.columns))
    base, base_cpu = fastest([sys.executable, "-c", _FLOOR, frames, table, names, copy])
    # CPU time too: on a shared machine the wall clock also counts the other processes' turns.
    return [
        {
            "measurement": f"pcc reprocess --estimator closed-form, whole process, {label}",
            "value": whole,
            "unit": "s",
            "note": f"fastest of {repeats}, CPU {whole_cpu:.2f} s",
        },
        {
            "measurement": "  floor: read frames.csv + write the estimate, whole process",
            "value": base,
            "unit": "s",
            "note": f"CPU {base_cpu:.2f} s; reprocess / floor = {whole / base:.2f} "
            f"(CPU {whole_cpu / base_cpu:.2f})",
        },
    ]


def write_long_recording(path: str, hours: float, rate_hz: float, block_s: float = 3600.0) -> int:
    """Write a recording of ``hours`` at ``rate_hz`` (the bench's 2-segment static scenario)
    into folder ``path`` without holding it: one block of ``block_s`` simulated, then its
    frames after the first repeated with the time shifted (each repeat a drift jump where the
    block's drift ends; the rate and the estimators' work per frame as in a real recording).

    Returns
    -------
    int
        Frames written.
    """
    block_s = min(block_s, 3600.0 * hours)
    sc = replace(_scenario(block_s), rate_hz=rate_hz)
    rec = simulate_recording(sc)
    meta = replace(rec.meta, name=f"bench-{hours:g}h-{rate_hz:g}hz")
    write_recording(path, meta, rec.frames, force=True)
    csv = os.path.join(path, "frames.csv")
    with open(csv, "rb") as fh:
        lines = fh.read().split(b"\n")[2:-1]  # the rows after the header and the first frame
    rests = [line[line.index(b",") :] for line in lines]
    t = rec.t[1:]
    del rec, lines
    total = round(3600.0 * hours * rate_hz) + 1
    written = len(t) + 1
    with open(csv, "ab") as fh:
        k = 1
        while written < total:
            take = min(len(t), total - written)
            stamps = [b"%.12g" % v for v in (t[:take] + k * block_s).tolist()]
            fh.write(b"\n".join(map(bytes.__add__, stamps, rests[:take])) + b"\n")
            written += take
            k += 1
    return written


def _peak_mb(argv: list[str]) -> float:
    """Peak resident memory of the process ``argv`` (it and nothing else: a fresh
    interpreter forks it), MB."""
    probe = (
        "import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, "
        "stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe, *argv], check=True, capture_output=True, text=True
    )
    return int(done.stdout.split()[-1]) / 1024.0  # ru_maxrss is in KiB on Linux


# The reprocess of one piece, as before chunks: the recording read whole, one run, one write.
_ONE_PIECE = """
import sys
from pcc_estimation.calibration import calibrate
from pcc_estimation.estimators import make_estimator
from pcc_estimation.output import atomic_to_csv
from pcc_estimation.recording import read_recording
rec = read_recording(sys.argv[1])
atomic_to_csv(make_estimator("closed-form").run(rec, calibrate(rec)), sys.argv[2], index=False)
"""


def memory_rows(
    runs: tuple[tuple[float, float], ...] = MEMORY_RUNS, one_piece: bool = True
) -> list[dict[str, object]]:
    """Peak memory of ``pcc reprocess --estimator closed-form`` (chunks of the default size) on
    recordings of each ``(hours, Hz)`` of ``runs`` (:func:`write_long_recording`), and (with
    ``one_piece``) of the same reprocess in one piece where it has at most
    ``ONE_PIECE_MAX_FRAMES`` frames, MB.

    Returns
    -------
    list of dict
        Rows of the bench table; the notes give the frames, the CSV size and the wall time.
    """
    rows: list[dict[str, object]] = []
    for hours, rate in runs:
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "rec")
            frames = write_long_recording(path, hours, rate)
            size = os.path.getsize(os.path.join(path, "frames.csv")) / 1e6
            out = os.path.join(tmp, "estimate.csv")
            cmd = [sys.executable, "-m", "pcc_estimation.cli", "reprocess", path]
            cmd += ["--estimator", "closed-form", "--out", out, "--quiet", "--force"]
            t0 = time.perf_counter()
            peak = _peak_mb(cmd)
            wall = time.perf_counter() - t0
            length = f"{hours * 60:g} min" if hours < 1 else f"{hours:g} h"
            label = f"{length} at {rate:g} Hz ({frames:,} frames, {size:,.0f} MB of CSV)"
            rows.append(
                {
                    "measurement": f"pcc reprocess peak memory, {label}",
                    "value": peak,
                    "unit": "MB",
                    "note": f"closed-form, in chunks; {wall:.0f} s",
                }
            )
            if one_piece and frames <= ONE_PIECE_MAX_FRAMES:
                whole = _peak_mb([sys.executable, "-c", _ONE_PIECE, path, out])
                rows.append(
                    {
                        "measurement": "  the same in one piece (read whole, one run)",
                        "value": whole,
                        "unit": "MB",
                        "note": "the recording and the estimate in memory at once",
                    }
                )
    return rows


def _graph_rows(quick: bool) -> list[dict[str, object]]:
    """Per-update latency of ``graph`` and ``smoother`` (2 segments, lag 1 s) at 20 and 100 Hz,
    and the smoother's offline batch time for a 10 min recording at 20 Hz."""
    rows: list[dict[str, object]] = []
    seconds = 8.0 if quick else 60.0
    for rate in (20.0, 100.0):
        sc = replace(
            SCENARIOS["seed-dynamic"],
            duration=seconds,
            rate_hz=rate,
            raw=False,
            mocap=False,
            name="bench",
        )
        rec = simulate_recording(sc)
        runs: list[tuple[str, str, dict[str, object]]] = [
            ("graph", "graph", {}),
            ("smoother", "smoother", {}),
        ]
        if not quick:  # the ISAM2 window for comparison (6-7 ms per update at 100 Hz)
            runs.append(("smoother (solver=isam2)", "smoother", {"solver": "isam2"}))
        for label, name, params in runs:
            isam2 = params.get("solver") == "isam2"
            batch: list[bool] | None = [] if isam2 else None
            # after the window fills
            lat = _latency(name, rec, len(rec), batch, params)[len(rec) // 4 :]
            note = f"{rate:g} Hz, lag 1 s" if name == "smoother" else f"{rate:g} Hz"
            for stat, value in (
                ("median", np.median(lat)),
                ("mean", np.mean(lat)),
                ("p99", np.percentile(lat, 99)),
                ("max", np.max(lat)),
            ):
                rows.append(
                    {
                        "measurement": f"{label} update latency, {stat}",
                        "value": float(value),
                        "unit": "us",
                        "note": note,
                    }
                )
            if batch is not None:
                rows.append(
                    {
                        "measurement": f"{label} updates relinearising the whole window",
                        "value": 100.0 * float(np.mean(batch[len(rec) // 4 :])),
                        "unit": "%",
                        "note": f"{note}: ISAM2 batch steps",
                    }
                )
    minutes = 0.5 if quick else 10.0
    rec = simulate_recording(_scenario(60.0 * minutes))
    for what, params in (("one piece", {"chunk": 0}), ("chunks, here", {})):
        est = make_estimator("smoother", batch=True, **params)
        t0 = time.perf_counter()
        est.run(rec)
        rows.append(
            {
                "measurement": f"smoother batch, {minutes:g} min at 20 Hz, {what}",
                "value": time.perf_counter() - t0,
                "unit": "s",
                "note": "whole-recording smoothing with std",
            }
        )
    return rows


def _long_batch_rows(rec: Recording, label: str, workers: int = 2) -> list[dict[str, object]]:
    """The smoother's batch mode on the long recording: its chunks here, one after the other,
    and on ``workers`` local Dask worker processes (the cluster's start and stop counted, as in
    ``pcc reprocess``), s."""
    from .sweep import run_tasks

    cal = calibrate(rec)
    rows: list[dict[str, object]] = []
    for what, mapper in (
        ("chunks, here", None),
        (f"chunks, {workers} local Dask workers", partial(run_tasks, workers=workers)),
    ):
        est = make_estimator("smoother", batch=True)
        t0 = time.perf_counter()
        est.run(rec, cal, map_chunks=mapper)
        rows.append(
            {
                "measurement": f"smoother batch, {label}, {what}",
                "value": time.perf_counter() - t0,
                "unit": "s",
                "note": f"chunk {est.params.chunk:g} s, overlap {est.params.overlap:g} s",
            }
        )
    return rows


def segment_rows(
    duration: float = 10.0, repeats: int = 1, segments: tuple[int, ...] = SEGMENTS
) -> list[dict[str, object]]:
    """Step latency of closed-form, EKF, graph and smoother at 2, 4 and 8 segments.

    Parameters
    ----------
    duration : float
        Length of each recording (the dynamic preset at 35 Hz, segments of 0.1 m), s; frames
        are timed after the first quarter (the smoother's window filled).
    repeats : int
        Runs per estimator and size; each statistic is the least over them (a shared machine).
    segments : tuple of int
        The sizes; the first is the reference of the notes' multiples.

    Returns
    -------
    list of dict
        Rows of the bench table, latencies in us; the note gives each median as a multiple of
        the same estimator's at the first size, to set against the state size (4 variables per
        segment).
    """
    rows: list[dict[str, object]] = []
    base: dict[str, float] = {}
    for n in segments:
        sc = resize_scenario(SCENARIOS["seed-dynamic"], n)
        sc = replace(
            sc,
            lengths=(SEGMENT_LENGTH_M,) * n,
            duration=duration,
            rate_hz=SEGMENT_RATE_HZ,
            raw=False,
            mocap=False,
            name="bench",
        )
        rec = simulate_recording(sc)
        for name in ("closed-form", "ekf", "graph", "smoother"):
            runs = [_latency(name, rec, len(rec))[len(rec) // 4 :] for _ in range(repeats)]
            median = min(float(np.median(lat)) for lat in runs)
            base.setdefault(name, median)
            rows.append(
                {
                    "measurement": f"{name} step latency, {n} segments, median",
                    "value": median,
                    "unit": "us",
                    "note": f"{SEGMENT_RATE_HZ:g} Hz, {median / base[name]:.1f}x of "
                    f"{segments[0]} segments",
                }
            )
            rows.append(
                {
                    "measurement": f"{name} step latency, {n} segments, p99",
                    "value": min(float(np.percentile(lat, 99)) for lat in runs),
                    "unit": "us",
                    "note": f"{len(runs[0])} frames, least of {repeats}",
                }
            )
    return rows


def run_bench(quick: bool = False) -> str:
    """Run :func:`bench_rows` and render it as a text table."""
    df = bench_rows(quick)

    def fmt(v: float) -> str:
        return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"

    df["value"] = df["value"].map(fmt)
    return df.to_string(index=False)
