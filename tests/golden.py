"""Golden estimates: every estimator on short recordings, as estimated when the file was made.

Restructuring must not change any estimator's output (issue 13: equal to 1e-9 rad). This module
builds the recordings (the shipped datasets, cut short, and short simulations of the presets that
exercise calibration from bends, declared mountings, tendons and extensible segments), runs every
estimator through the same path as ``pcc reprocess``, and stores the estimates' numeric columns in
``tests/data/golden/estimates.npz``. ``python -m tests.golden`` regenerates it: only do that on
purpose, for a change that is meant to move the numbers, and say so in the commit.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from pcc_estimation.calibration import calibrate
from pcc_estimation.estimators import ESTIMATORS, make_estimator
from pcc_estimation.recording import Recording, read_recording
from pcc_estimation.simulate import SCENARIOS, DriftJump, simulate_recording

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).parent / "data" / "golden" / "estimates.npz"
#: Frames of each recording estimated (10 s at 20 Hz: calibration, bends or poses, a drift jump).
FRAMES = 200
#: Every this many-th estimate row is stored (the estimators carry state from frame to frame, so
#: equal samples mean an equal trajectory; it keeps the file small).
EVERY = 4
#: Estimate columns compared: configuration, drift, lengths, torsion, tip and the stds (the
#: diagnostic flags are not).
_COLUMNS = re.compile(r"t|tip_[xyz]|seg\d+_(dx|dy|length)(_std)?|imu\d+_(drift|torsion)(_std)?")
#: The recording on which the smoother's whole-recording batch mode is also stored.
BATCH_ON = "seed-dynamic-30s"
#: The recordings on which the smoother's ISAM2 window is also stored (the default window is the
#: numpy one since issue 17; these are the smoother's estimates from before it).
ISAM2_ON = ("seed-dynamic-30s", "twisted-arm")


def _cut(rec: Recording, frames: int = FRAMES) -> Recording:
    return Recording.from_frames(rec.meta, rec.frames.iloc[:frames].reset_index(drop=True))


RECORDINGS = (
    "seed-static-1min",
    "seed-dynamic-30s",
    "three-segment-30s",
    "horizontal-base-1min",
    "twisted-arm",
    "extensible-arm",
    "mid-segment-imus",
)


def recordings() -> dict[str, Recording]:
    """The golden recordings by name."""
    out = {name: _cut(read_recording(ROOT / "datasets" / name)) for name in RECORDINGS[:4]}
    short = {
        "twisted-arm": replace(
            SCENARIOS["twisted-arm"],
            duration=18.0,  # 2 s straight and two 6 s bends calibrate it
            jumps=(DriftJump(t=16.0, imu=2, angle_deg=20.0),),
        ),
        "extensible-arm": replace(
            SCENARIOS["extensible-arm"],
            duration=10.0,
            hold=2.0,
            jumps=(DriftJump(t=7.0, imu=2, angle_deg=25.0),),
        ),
        "mid-segment-imus": replace(SCENARIOS["mid-segment-imus"], duration=10.0, hold=2.0),
    }
    for name, sc in short.items():
        out[name] = simulate_recording(sc)
    return out


def numeric(df: pd.DataFrame) -> pd.DataFrame:
    """The compared columns of an estimate, as float."""
    cols = [c for c in df.columns if _COLUMNS.fullmatch(c)]
    return df[cols].iloc[::EVERY].astype(float)


def cases() -> list[tuple[str, str, dict[str, float]]]:
    """(recording, estimator, parameters) of every stored estimate."""
    out = [(r, e, {}) for r in RECORDINGS for e in ESTIMATORS]
    out += [(r, "smoother", {"solver": "isam2"}) for r in ISAM2_ON]
    return out + [(BATCH_ON, "smoother", {"batch": 1})]


def key(recording: str, estimator: str, params: dict[str, float]) -> str:
    """The name of one case in :data:`GOLDEN`."""
    return "/".join([recording, estimator, *(f"{k}={v}" for k, v in params.items())])


def estimate(rec: Recording, name: str, params: dict[str, float]) -> pd.DataFrame:
    """``pcc reprocess``'s path: the meta's calibration, then ``run``; compared columns only."""
    return numeric(make_estimator(name, **params).run(rec, calibrate(rec)))


def generate(only: str | None = None) -> None:
    """Write :data:`GOLDEN` from the code as it is now (with ``only``, the cases whose key starts
    with it recomputed and the others kept as stored)."""
    recs = recordings()
    arrays: dict[str, np.ndarray] = {}
    if only is not None:
        with np.load(GOLDEN) as old:
            arrays = {k: old[k] for k in old.files}
    for rname, ename, params in cases():
        if only is not None and not re.match(only, key(rname, ename, params)):
            continue
        df = estimate(recs[rname], ename, params)
        arrays[key(rname, ename, params) + ":values"] = df.to_numpy()
        arrays[key(rname, ename, params) + ":columns"] = np.array(df.columns, dtype=str)
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(GOLDEN, **arrays)


if __name__ == "__main__":
    import sys

    # python -m tests.golden [REGEX]: all cases, or those whose key matches REGEX
    generate(sys.argv[1] if len(sys.argv) > 1 else None)
    print(f"wrote {GOLDEN}")
