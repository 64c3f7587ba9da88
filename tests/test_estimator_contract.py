"""The estimator contract of ``estimators/base.py``: frozen states, restore, reset."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from pcc_estimation.calibration import calibrate
from pcc_estimation.estimators import ESTIMATORS, frames_of, make_estimator
from tests.golden import _cut, recordings

NAMES = list(ESTIMATORS)


@pytest.fixture(scope="module")
def rec():
    # tendons (length states), a drift jump, bends: every part of the state moves
    return _cut(recordings()["extensible-arm"], 160)


def _arrays(state):
    return {
        f.name: copy.deepcopy(getattr(state, f.name))
        for f in dataclasses.fields(state)
        if isinstance(getattr(state, f.name), np.ndarray)
    }


def _rows(est, frames):
    return np.array([list(est.step(f).row().values()) for f in frames], dtype=float)


@pytest.mark.parametrize("name", NAMES)
def test_states_are_frozen_and_never_mutated(rec, name):
    est = make_estimator(name)
    est.reset(calibrate(rec))
    frames = list(frames_of(rec))
    for f in frames[:60]:
        est.step(f)
    state = est.state
    assert dataclasses.is_dataclass(state)
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.q = None  # type: ignore[misc]
    before = _arrays(state)
    for f in frames[60:]:
        est.step(f)
    for key, value in before.items():
        np.testing.assert_array_equal(getattr(state, key), value, err_msg=key)


@pytest.mark.parametrize("name", [n for n in NAMES if ESTIMATORS[n].restorable])
def test_restore_goes_back(rec, name):
    est = make_estimator(name)
    est.reset(calibrate(rec))
    frames = list(frames_of(rec))
    for f in frames[:80]:
        est.step(f)
    state, lengths = est.state, est.length_state
    first = _rows(est, frames[80:])
    est.restore(state, lengths)
    again = _rows(est, frames[80:])
    np.testing.assert_array_equal(again, first)


def test_the_smoother_says_it_cannot_restore(rec):
    est = make_estimator("smoother")
    est.reset(calibrate(rec))
    with pytest.raises(TypeError, match="smoother: its state cannot be restored"):
        est.restore(est.state)


@pytest.mark.parametrize("name", NAMES)
def test_reset_starts_over(rec, name):
    est = make_estimator(name)
    cal = calibrate(rec)
    frames = list(frames_of(rec))[:60]
    est.reset(cal)
    first = _rows(est, frames)
    est.reset(cal)
    np.testing.assert_array_equal(_rows(est, frames), first)
