"""experiments/compare_estimators.py: one command, Dask or not the same table, and the same
numbers as ``pcc evaluate`` on the estimates it writes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pandas as pd
import pytest

from pcc_estimation.cli import main as pcc

ROOT = Path(__file__).resolve().parents[1]


def _script():
    path = ROOT / "experiments" / "compare_estimators.py"
    spec = importlib.util.spec_from_file_location("compare_estimators", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    mod = _script()
    base = [
        "--quick",
        "--recordings",
        "static-holds,horizontal-base",
        "--estimators",
        "closed-form,ekf",
    ]
    out_dask = tmp_path_factory.mktemp("dask")
    out_serial = tmp_path_factory.mktemp("serial")
    assert mod.main([*base, "--out", str(out_dask), "--workers", "2"]) == 0
    assert mod.main([*base, "--out", str(out_serial), "--serial"]) == 0
    return out_dask, out_serial


def test_dask_and_serial_agree(runs):
    out_dask, out_serial = runs
    a = pd.read_csv(out_dask / "results.csv").drop(columns=["us_per_frame"])
    b = pd.read_csv(out_serial / "results.csv").drop(columns=["us_per_frame"])
    pd.testing.assert_frame_equal(a, b)
    assert len(a) == 4 and (out_dask / "static-holds.shapes.png").exists()
    assert "| static-holds | ekf |" in (out_dask / "results.md").read_text()


def test_table_matches_pcc_evaluate(runs, capsys):
    out, _ = runs
    table = pd.read_csv(out / "results.csv")
    row = table[(table.recording == "horizontal-base") & (table.estimator == "ekf")].iloc[0]
    capsys.readouterr()
    rec = out / "horizontal-base"
    assert pcc(["evaluate", str(rec), str(out / "horizontal-base.ekf.csv")]) == 0
    lines = dict(line.split() for line in capsys.readouterr().out.splitlines()[1:])
    assert float(lines["tip_err_pct"]) == pytest.approx(row["tip_err_pct"], abs=0.006)
    assert float(lines["drift_err_deg"]) == pytest.approx(row["drift_err_deg"], abs=0.006)


@pytest.mark.parametrize("label", list(_script().suite()))
def test_ekf_on_the_whole_suite(label):
    """The EKF's mean tip error stays below 0.6 % of the length on every suite recording."""
    from pcc_estimation import evaluation as ev
    from pcc_estimation.estimators import make_estimator
    from pcc_estimation.simulate import simulate_recording

    rec = simulate_recording(_script().suite()[label])
    s = ev.summarize(ev.frame_errors(rec, make_estimator("ekf").run(rec)), rec)
    assert s["tip_err_pct"] < 0.6, (label, s["tip_err_pct"])
