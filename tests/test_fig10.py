"""Smoke test of experiments/fig10_shape_control.py on a short run."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]


def test_fig10_quick(tmp_path):
    path = ROOT / "experiments" / "fig10_shape_control.py"
    spec = importlib.util.spec_from_file_location("fig10", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--quick", "--hold", "6", "--out", str(tmp_path)]) == 0
    table = pd.read_csv(tmp_path / "fig10.csv")
    assert (tmp_path / "fig10.png").stat().st_size > 1000
    worst = table.groupby(["scenario", "controller"])["steady_err_deg"].max()
    assert worst[("load", "open-loop")] > 3.0  # the load is not seen in open loop
    assert worst[("load", "smoother")] < 1.0 and worst[("push", "smoother")] < 1.0
