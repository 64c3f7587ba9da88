"""Speed benchmarks behind ``pcc bench`` (2 segments, 20 Hz, simulated).

Timings are wall-clock on whatever machine runs them; the README quotes one run.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import replace

import numpy as np
import pandas as pd

from .calibration import calibrate
from .estimators import frames_of, make_estimator
from .recording import Recording, read_recording, write_recording
from .simulate import SCENARIOS, Scenario, simulate_recording

__all__ = ["run_bench", "bench_rows"]

LONG_S = 2.5 * 3600.0  # the seed's static experiment: nine poses of 15 min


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
    name: str, rec: Recording, frames: int, batch_steps: list[bool] | None = None
) -> np.ndarray:
    """Per-frame ``step`` latencies in us over the first ``frames`` frames after calibration.

    ``batch_steps`` (smoother only) receives, per frame, whether gtsam's ISAM2 took a batch step
    in its update (reordered and relinearised every factor of the window: the spikes)."""
    est = make_estimator(name)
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
    return pd.DataFrame(rows)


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
        for name in ("graph", "smoother"):
            batch: list[bool] | None = [] if name == "smoother" else None
            lat = _latency(name, rec, len(rec), batch)[len(rec) // 4 :]  # after the window fills
            note = f"{rate:g} Hz, lag 1 s" if name == "smoother" else f"{rate:g} Hz"
            rows.append(
                {
                    "measurement": f"{name} update latency, median",
                    "value": float(np.median(lat)),
                    "unit": "us",
                    "note": note,
                }
            )
            rows.append(
                {
                    "measurement": f"{name} update latency, mean",
                    "value": float(np.mean(lat)),
                    "unit": "us",
                    "note": note,
                }
            )
            rows.append(
                {
                    "measurement": f"{name} update latency, p99",
                    "value": float(np.percentile(lat, 99)),
                    "unit": "us",
                    "note": note,
                }
            )
            rows.append(
                {
                    "measurement": f"{name} update latency, max",
                    "value": float(np.max(lat)),
                    "unit": "us",
                    "note": note,
                }
            )
            if batch is not None:
                rows.append(
                    {
                        "measurement": "smoother updates relinearising the whole window",
                        "value": 100.0 * float(np.mean(batch[len(rec) // 4 :])),
                        "unit": "%",
                        "note": f"{note}: ISAM2 batch steps",
                    }
                )
    minutes = 0.5 if quick else 10.0
    rec = simulate_recording(_scenario(60.0 * minutes))
    est = make_estimator("smoother", batch=True)
    t0 = time.perf_counter()
    est.run(rec)
    rows.append(
        {
            "measurement": f"smoother batch, {minutes:g} min at 20 Hz",
            "value": time.perf_counter() - t0,
            "unit": "s",
            "note": "whole-recording smoothing with std",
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
