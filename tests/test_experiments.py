"""Smoke tests of the ``experiments/`` scripts: each ``main(argv)`` on a tiny input."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pandas as pd
import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _load(name: str) -> ModuleType:
    """Import a script from ``experiments/`` (not a package) by its file path."""
    path = EXPERIMENTS / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"experiments_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fig6() -> ModuleType:
    return _load("fig6_drift_sweep")


@pytest.fixture(scope="module")
def table1() -> ModuleType:
    return _load("table1_static_sweep")


def test_fig6_small_grid(fig6: ModuleType, tmp_path: Path, capsys) -> None:
    argv = ["--out", str(tmp_path), "--samples", "10", "--drifts", "0", "45"]
    assert fig6.main(argv + ["--reference-stride", "3"]) == 0
    for name in ("fig6.csv", "fig6_mean_error.png", "fig6_heatmap.png"):
        assert (tmp_path / name).stat().st_size > 0
    table = pd.read_csv(tmp_path / "fig6.csv")
    assert set(table.estimator) == {"baseline", "closed-form", "reference"}
    assert sorted(set(table.drift_deg)) == [0.0, 45.0]
    aware = table[table.estimator.isin(["closed-form", "reference"])]
    assert (aware.max_err_rad < 1e-6).all()
    base = table[table.estimator == "baseline"].set_index("drift_deg")
    assert base.loc[0.0, "max_err_rad"] < 1e-12
    # This convention's baseline error is exactly sin(theta / 2) |q|.
    assert base.loc[45.0, "slope_lsq"] == pytest.approx(base.loc[45.0, "slope_theory"], rel=1e-9)
    assert "check passed" in capsys.readouterr().out


def test_fig6_check_fails_on_impossible_tolerance(fig6: ModuleType, tmp_path: Path) -> None:
    argv = ["--out", str(tmp_path), "--samples", "6", "--drifts", "0", "20", "--tol", "0"]
    assert fig6.main(argv + ["--reference-stride", "0"]) == 1


def test_fig6_full_square_grid(fig6: ModuleType) -> None:
    assert len(fig6.joint_grid(10, 2.0, full_square=True).q) == 100
    disk = fig6.joint_grid(10, 2.0)
    assert 0 < len(disk.q) < 100
    assert disk.image(disk.q[:, 0]).shape == (10, 10)


def test_table1_small_sweep(table1: ModuleType, tmp_path: Path, capsys) -> None:
    argv = ["--out", str(tmp_path), "--angles", "-30", "0", "30", "--hold", "2"]
    argv += ["--transition", "1", "--straight-until", "1"]
    assert table1.main(argv) == 0
    table = pd.read_csv(tmp_path / "table1.csv")
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert list(table.angle_deg) == [-30.0, 0.0, 30.0]
    for name in ("baseline", "reference", "closed-form"):
        for i in (1, 2):
            assert table[f"{name}_seg{i}_dR"].notna().all()
            assert (table[f"{name}_seg{i}_err_cm"] >= 0).all()
    assert list(summary.estimator) == ["baseline", "reference", "closed-form"]
    pct = summary.set_index("estimator").holds_tip_err_pct
    # A 25 deg jump on IMU 2: the drift-aware estimators must beat the drift-blind baseline.
    assert pct["closed-form"] < pct["baseline"]
    assert pct["reference"] < pct["baseline"]
    assert "closed-form" in capsys.readouterr().out


def test_real_world_robustness_quick(tmp_path: Path, capsys) -> None:
    rw = _load("real_world_robustness")
    argv = ["--quick", "--out", str(tmp_path), "--estimators", "closed-form", "ekf"]
    assert rw.main(argv + ["--recordings", "twisted-arm", "--mocap"]) == 0
    table = pd.read_csv(tmp_path / "robustness.csv")
    assert set(table.calibration) == {"straight", "bends", "mocap"}
    by = table.set_index(["calibration", "estimator"]).tip_err_pct
    for name in ("closed-form", "ekf"):
        assert by["bends", name] < 1.0 and by["mocap", name] < 1.0
        assert by["straight", name] > 2.0
    twists = pd.read_csv(tmp_path / "twists.csv")
    assert len(twists) == 4 and ((twists.estimate_deg - twists.true_deg).abs() < 0.3).all()
    assert "Mean tip error" in (tmp_path / "robustness.md").read_text()
    with pytest.raises(SystemExit):
        rw.main(["--quick", "--out", str(tmp_path), "--recordings", "nonexistent"])


def test_extensible_segments_quick(tmp_path: Path) -> None:
    ex = _load("extensible_segments")
    argv = ["--quick", "--out", str(tmp_path), "--shortening", "0", "0.12"]
    assert ex.main(argv + ["--estimators", "closed-form"]) == 0
    t = pd.read_csv(tmp_path / "lengths.csv").set_index(["shortening_per_rad", "lengths"])
    err = t.tip_err_pct
    assert err[0.12, "tendons"] < 1.0 < err[0.12, "declared"]
    assert abs(err[0.0, "tendons"] - err[0.0, "declared"]) < 0.01
    assert (tmp_path / "lengths.md").read_text().count("|") > 10


def test_real_arm_on_a_folder(tmp_path: Path) -> None:
    from dataclasses import replace

    from pcc_estimation.recording import write_recording
    from pcc_estimation.simulate import SCENARIOS, simulate_recording

    ra = _load("real_arm")
    rec = simulate_recording(replace(SCENARIOS["extensible-arm"], duration=12.0, jumps=()))
    folder = write_recording(tmp_path / "arm", rec.meta, rec.frames)
    argv = [str(folder), "--estimators", "closed-form", "ekf", "--out", str(tmp_path / "gt")]
    assert ra.main(argv) == 0
    t = pd.read_csv(tmp_path / "gt" / "real_arm.csv").set_index(["estimator", "lengths"])
    assert len(t) == 2 + 2 * 2 and set(t.truth) == {"gt"}
    err = t.tip_err_pct
    assert err["PCC oracle", "true"] < 1e-9 < 1.0 < err["PCC oracle", "declared"]
    for name in ("closed-form", "ekf"):
        # Lengths from the tendons beat the declared ones; nothing beats the oracle's floor.
        assert err[name, "sensors"] < 1.0 < err[name, "declared"]
        assert err[name, "declared"] >= err["PCC oracle", "declared"] - 0.05
    v = pd.read_csv(tmp_path / "gt" / "verdicts.csv").iloc[0]
    assert v.sensors_limited_by == "imus" and v.sensor_gain_pct > 1.0
    md = (tmp_path / "gt" / "real_arm.md").read_text()
    assert "| arm |" not in md and f"| {rec.meta.name} | gt | declared |" in md
    assert "the length sensors gain" in md
    # --quick on a folder keeps 20 s after the calibration windows; here 3 s after the 2 s one.
    cut = ra.head(rec, 3.0)
    assert len(cut) == 101 and cut.t[-1] == pytest.approx(5.0) and len(cut.frames) == 101

    # The same recording evaluated against its motion capture, as a lab would.
    argv = [str(folder), "--estimators", "ekf", "--mocap-truth", "--out", str(tmp_path / "mc")]
    assert ra.main(argv + ["--quick"]) == 0
    t = pd.read_csv(tmp_path / "mc" / "real_arm.csv").set_index(["estimator", "lengths"])
    assert set(t.truth) == {"mocap"}
    assert t.tip_err_pct["PCC oracle", "measured"] < 0.2 < t.tip_err_pct["ekf", "sensors"]


def test_real_arm_default_set_quick(tmp_path: Path) -> None:
    from pcc_estimation.simulate import SCENARIOS

    ra = _load("real_arm")
    assert ra.main(["--quick", "--estimators", "closed-form", "--out", str(tmp_path)]) == 0
    t = pd.read_csv(tmp_path / "real_arm.csv")
    expect = ["extensible-arm"] + (["pneumatic-arm"] if "pneumatic-arm" in SCENARIOS else [])
    assert list(dict.fromkeys(t.recording)) == expect
    assert len(pd.read_csv(tmp_path / "verdicts.csv")) == len(expect)


def test_real_arm_without_length_sensors(tmp_path: Path) -> None:
    from dataclasses import replace

    from pcc_estimation.recording import write_recording
    from pcc_estimation.simulate import SCENARIOS, simulate_recording

    ra = _load("real_arm")
    sc = replace(SCENARIOS["extensible-arm"], duration=8.0, jumps=(), tendons=False)
    rec = simulate_recording(sc)
    assert not rec.tendon_columns
    folder = write_recording(tmp_path / "arm", rec.meta, rec.frames)
    assert ra.main([str(folder), "--estimators", "ekf", "--out", str(tmp_path)]) == 0
    t = pd.read_csv(tmp_path / "real_arm.csv")
    assert list(t.lengths[t.estimator == "ekf"]) == ["declared"]
    v = pd.read_csv(tmp_path / "verdicts.csv").iloc[0]
    assert "no length sensors" in v.text and v.declared_best == "ekf"
    assert "| sensors (oracle: true) | 0.00 | - |" in (tmp_path / "real_arm.md").read_text()


def test_segment_scaling_table(capsys) -> None:
    """The segment-scaling table (issue 17): one row pair per estimator and size."""
    assert (
        _load("segment_scaling").main(["--repeats", "1", "--duration", "3", "--segments", "1"]) == 0
    )
    out = capsys.readouterr().out
    for name in ("closed-form", "ekf", "graph", "smoother"):
        assert f"{name} step latency, 1 segments, median" in out


def test_smoother_latency_table(capsys) -> None:
    """The smoother's latency table on 4 s at 50 Hz, one repeat."""
    script = _load("smoother_latency")
    assert script.main(["--rate", "50", "--seconds", "4", "--skip", "0.5", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    assert "| window | cpu |" in out and "| isam2 | wall |" in out and "batch steps" in out
    assert "catch-up" in out


def test_smoother_chunks_table(capsys) -> None:
    """The chunked smoother's table on 30 s in 3 chunks, without Dask (tested elsewhere)."""
    script = _load("smoother_chunks")
    argv = ["--minutes", "0.5", "--workers", "0", "--param", "chunk=10", "--param", "overlap=3"]
    assert script.main(argv) == 0
    out = capsys.readouterr().out
    assert "| 0.5 min (601 frames) | one piece |" in out and "| chunks, here |" in out
