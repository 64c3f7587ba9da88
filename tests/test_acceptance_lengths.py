"""Issue 8's acceptance figures: extensible segments, lengths from the tendon encoders.

2 segments, 0.75 m, shortening 6-8 % under load (0.12 per rad of bending), tendons stretching
0.5 mm per rad, 0.2 mm encoder noise, 1 deg/min drift and a 25 deg jump, random held poses.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pcc_estimation import evaluation as ev
from pcc_estimation.estimators import make_estimator
from pcc_estimation.simulate import SCENARIOS, simulate_recording

DRIFT_AWARE = ("closed-form", "reference", "graph", "smoother", "ekf")
SC = SCENARIOS["extensible-arm"]


def _tip(rec, name: str, **params) -> float:
    df = make_estimator(name, **params).run(rec)
    return ev.summarize(ev.frame_errors(rec, df), rec)["tip_err_pct"]


@pytest.fixture(scope="module")
def extensible():
    assert SC.tendon_noise == 0.0002 and SC.shortening_per_rad == 0.12 and SC.jumps
    rec = simulate_recording(SC)
    L = rec.frames[["gt_seg1_length", "gt_seg2_length"]].to_numpy()
    short = 100.0 * (1.0 - L[rec.t > SC.motion_start + SC.transition] / 0.375)
    assert 5.5 < np.median(short) < 8.0  # 6-8 % under load
    return rec


@pytest.mark.parametrize("name", DRIFT_AWARE)
def test_drift_aware_with_tendons(extensible, name):
    assert _tip(extensible, name) < 1.5


@pytest.mark.parametrize("name", ["closed-form", "ekf"])
def test_without_tendons_the_shortening_costs_percent(extensible, name):
    without = _tip(extensible, name, use_tendons=False)
    assert without > 3.0 and without > 5 * _tip(extensible, name), without


@pytest.mark.parametrize("name", ["closed-form", "ekf"])
def test_no_worse_without_shortening(name):
    rec = simulate_recording(replace(SC, shortening_per_rad=0.0, tendon_stretch_per_rad=0.0))
    assert _tip(rec, name) <= _tip(rec, name, use_tendons=False) + 0.005
