"""The smoother's batch mode on overlapping chunks (issue 17): equal to the one-piece solve
within its std, rows and state as the one-piece run, the same result on a Dask scheduler."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import partial

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.calibration import calibrate
from pcc_estimation.estimators import make_estimator
from pcc_estimation.estimators.graph import chunk_plan
from pcc_estimation.simulate import SCENARIOS, simulate_recording

from .conftest import TOL_BANDED, TOL_CHUNK_STD, TOL_EXACT
from .synth import make_recording

# 40 s at 20 Hz in 4 chunks of 10 s, 5 s of overlap (the defaults are 300 s and 30 s; the test
# keeps the ratio of overlap to the model's time constants, not the length)
CHUNKED = {"batch": 1, "chunk": 10.0, "overlap": 5.0}


@pytest.fixture(scope="module")
def dynamic():
    sc = replace(SCENARIOS["seed-dynamic"], duration=40.0, rate_hz=20.0, raw=False, mocap=False)
    rec = simulate_recording(sc)
    return rec, calibrate(rec)


@pytest.fixture(scope="module")
def one_piece(dynamic):
    rec, cal = dynamic
    return make_estimator("smoother", batch=1, chunk=0).run(rec, cal)


def _max_over_std(one: pd.DataFrame, other: pd.DataFrame) -> float:
    cols = [c for c in one.columns if f"{c}_std" in one.columns]
    diff = np.abs(one[cols].to_numpy() - other[cols].to_numpy())
    return float(np.nanmax(diff / one[[f"{c}_std" for c in cols]].to_numpy()))


def test_chunk_plan_tiles_and_overlaps():
    t = np.arange(0.0, 40.0, 0.05)
    plan = chunk_plan(t, 10.0, 5.0)
    assert len(plan) == 4
    assert [p[2] for p in plan] == [0, *[p[3] for p in plan[:-1]]] and plan[-1][3] == len(t)
    for lo, hi, a, b in plan:
        assert lo <= a < b <= hi
        assert lo == 0 or t[a] - t[lo] == pytest.approx(5.0)
        assert hi == len(t) or t[hi - 1] - t[b - 1] == pytest.approx(5.0)
    # no cut inside the calibration window: the first chunk keeps it whole
    plan = chunk_plan(t, 10.0, 5.0, straight_until=25.0)
    assert len(plan) == 2 and t[plan[0][3]] == pytest.approx(30.0)
    # shorter than 1.5 chunks, or chunk 0: one piece
    assert chunk_plan(t, 30.0, 5.0) == [(0, len(t), 0, len(t))]
    assert chunk_plan(t, 0.0, 5.0) == [(0, len(t), 0, len(t))]


def test_chunked_equals_one_piece_within_std(dynamic, one_piece):
    rec, cal = dynamic
    est = make_estimator("smoother", **CHUNKED)
    chunked = est.run(rec, cal)
    assert list(chunked.columns) == list(one_piece.columns) and len(chunked) == len(rec)
    np.testing.assert_array_equal(chunked["t"], one_piece["t"])
    assert _max_over_std(one_piece, chunked) < TOL_CHUNK_STD
    # the stds themselves: the chunk's start prior is wide, so they are the one-piece ones
    std = [c for c in one_piece.columns if c.endswith("_std")]
    np.testing.assert_allclose(chunked[std], one_piece[std], rtol=0.1)
    # the state after run() is the one-piece run's: the last frame's estimate
    one = make_estimator("smoother", batch=1, chunk=0)
    one.run(rec, cal)
    a, b = one.state, est.state
    assert (a.k, a.t) == (b.k, b.t)
    np.testing.assert_allclose(b.q, a.q, atol=TOL_CHUNK_STD * one_piece[std].min().min())
    assert a.values is None and b.values is None  # the numpy window keeps no gtsam Values
    np.testing.assert_allclose(b.torsion, a.torsion, atol=1e-3)


def test_chunked_clean_recording_is_exact():
    """Noise-free readings and a near-exact IMU model: every chunk finds the exact answer."""
    rng = np.random.default_rng(20261216)
    frames, n = 60, 2
    t = np.linspace(0, 3, frames)[:, None, None]
    q = 0.6 * np.sin(2 * np.pi * t / 3 + rng.uniform(0, 6, (1, n, 2)))
    drift = np.linspace(0, 0.4, frames)[:, None] * np.array([1.0, -0.7])
    rec = make_recording(q, drift, seed=11)
    params = {"orientation_sigma_deg": 1e-6, "min_orientation_sigma_deg": 1e-9, "torsion_deg": 0}
    one = make_estimator("smoother", batch=1, chunk=0, **params).run(rec)
    chunked = make_estimator("smoother", batch=1, chunk=0.9, overlap=0.3, **params).run(rec)
    cols = [c for c in one.columns if c.startswith(("seg", "imu")) and not c.endswith("_std")]
    np.testing.assert_allclose(chunked[cols], one[cols], atol=TOL_EXACT)


def test_invalid_frames_at_chunk_boundaries(dynamic):
    rec, cal = dynamic
    valid = rec.valid.copy()
    plan = chunk_plan(rec.t, CHUNKED["chunk"], CHUNKED["overlap"])
    cuts = [a for _, _, a, _ in plan[1:]]
    bad = [row for c in cuts for row in (c - 1, c, c + 1)] + [len(rec) - 1]
    valid[bad] = False
    rec_bad = replace(rec, valid=valid)
    one = make_estimator("smoother", batch=1, chunk=0).run(rec_bad, cal)
    chunked = make_estimator("smoother", **CHUNKED).run(rec_bad, cal)
    assert len(chunked) == len(rec)
    values = [c for c in chunked.columns if c not in ("t", "valid")]
    assert (chunked.loc[bad, "valid"] == 0).all()
    assert chunked.loc[bad, values].isna().all().all()
    assert chunked.drop(index=bad)[values].notna().all().all()
    assert _max_over_std(one, chunked) < TOL_CHUNK_STD


def test_short_recording_is_one_piece(dynamic, one_piece):
    rec, cal = dynamic
    df = make_estimator("smoother", batch=1, chunk=30.0, overlap=5.0).run(rec, cal)
    pd.testing.assert_frame_equal(df, one_piece, check_exact=True)


def test_dask_equals_serial_chunked(dynamic):
    """A real Dask scheduler (in-process workers, threads): the same floats as in this process."""
    distributed = pytest.importorskip("distributed")
    from pcc_estimation.sweep import run_tasks

    rec, cal = dynamic
    rec = replace(rec, valid=rec.t <= 24.0)  # 3 chunks of the first 24 s: seconds, not minutes
    params = {**CHUNKED, "chunk": 8.0}
    serial = make_estimator("smoother", **params).run(rec, cal)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster),
    ):
        est = make_estimator("smoother", **params)
        on_dask = est.run(
            rec, cal, map_chunks=partial(run_tasks, scheduler=cluster.scheduler_address)
        )
    pd.testing.assert_frame_equal(on_dask, serial, check_exact=True)
    assert math.isclose(est.state.t, 24.0)


@pytest.mark.parametrize(
    ("scenario", "params"),
    [
        ("extensible-arm", {}),  # tendon priors (Huber pairs) and the length filter
        ("seed-dynamic", {"motion": "constant-velocity", "robust": "none"}),
        ("seed-dynamic", {"torsion_deg": 0, "chunk": 4.0, "overlap": 1.0}),  # wide priors
    ],
)
def test_the_window_chunks_equal_the_gtsam_chunks(scenario, params):
    """Each chunk (or the one piece) solved as a numpy window against the same factors as a
    gtsam graph (``solver=isam2``: its Gauss-Newton, linear solves and Marginals): rounding
    only, the chunks' wide priors included."""
    sc = replace(SCENARIOS[scenario], duration=10.0, raw=False, mocap=False)
    rec = simulate_recording(sc)
    cal = calibrate(rec)
    window = make_estimator("smoother", batch=1, **params).run(rec, cal)
    graph = make_estimator("smoother", batch=1, solver="isam2", **params).run(rec, cal)
    assert list(window.columns) == list(graph.columns)
    np.testing.assert_allclose(window.to_numpy(), graph.to_numpy(), rtol=0, atol=TOL_BANDED)
