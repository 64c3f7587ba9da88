"""The shipped datasets equal what datasets/generate.py makes, and estimate as documented."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from pcc_estimation import evaluation as ev
from pcc_estimation.estimators import make_estimator
from pcc_estimation.recording import read_recording

ROOT = Path(__file__).resolve().parents[1]


def _generator():
    spec = importlib.util.spec_from_file_location("generate", ROOT / "datasets" / "generate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_shipped_datasets_are_current():
    gen = _generator()
    for name, scenario in gen.DATASETS.items():
        assert gen.differences(name, scenario, ROOT / "datasets" / name) == []


@pytest.mark.parametrize("name", ["seed-static-1min", "seed-dynamic-30s", "three-segment-30s"])
def test_drift_aware_beats_baseline(name):
    rec = read_recording(ROOT / "datasets" / name)
    err = {}
    for est in ("baseline", "closed-form"):
        errors = ev.frame_errors(rec, make_estimator(est).run(rec))
        err[est] = ev.summarize(errors, rec)["tip_err_pct"]
    assert err["closed-form"] < 0.6
    assert err["baseline"] > err["closed-form"]
