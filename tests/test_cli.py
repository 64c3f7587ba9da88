"""The pcc command line, end to end on small simulated recordings."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from PIL import Image

from pcc_estimation import evaluation as ev
from pcc_estimation.cli import main
from pcc_estimation.cli.evaluate import estimator_label


@pytest.fixture
def rec_dir(tmp_path):
    out = tmp_path / "rec"
    argv = ["simulate", "--out", str(out), "--duration", "12", "--hold", "3", "--seed", "3"]
    assert main(argv) == 0
    return out


def test_simulate_reprocess_evaluate(rec_dir, tmp_path, capsys):
    for name in ("baseline", "reference", "closed-form"):
        est = tmp_path / f"{name}.csv"
        assert main(["reprocess", str(rec_dir), "--estimator", name, "--out", str(est)]) == 0
        df = pd.read_csv(est)
        frames = pd.read_csv(rec_dir / "frames.csv")
        assert len(df) == len(frames)
        assert (df["t"] == frames["t"]).all()
        for col in ("seg1_dx", "seg2_dy", "imu1_drift", "imu2_drift", "tip_x", "tip_y", "tip_z"):
            assert col in df.columns
    capsys.readouterr()
    figs = tmp_path / "figs"
    est = str(tmp_path / "closed-form.csv")
    assert main(["evaluate", str(rec_dir), est, "--figures", str(figs)]) == 0
    out = capsys.readouterr().out
    assert "tip_err_pct" in out and "drift_err_deg" in out
    assert (figs / "tip_error.png").stat().st_size > 1000
    name = json.loads((rec_dir / "meta.json").read_text())["name"]
    shown = {"tip_error.png": "tip error", "q.png": "bending q", "drift.png": "drift"}
    shown["shapes.png"] = "shapes"
    assert set(shown) == set(ev.EVALUATE_FIGURES)
    for fig, what in shown.items():
        with Image.open(figs / fig) as png:  # named after the estimator, not the file
            assert png.text["Title"] == f"{name}: {what} of closed-form"


def test_compare_on_recordings(rec_dir, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", str(rec_dir), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    for name in ("baseline", "reference", "closed-form"):
        assert name in text
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary["estimator"]) == {
        "baseline",
        "reference",
        "closed-form",
        "graph",
        "smoother",
        "ekf",
    }
    for fig in ("tip_error", "q", "drift", "shapes"):
        with Image.open(out / f"rec.{fig}.png") as png:
            assert png.text["Title"].startswith("rec: ")
            assert png.text["Title"].endswith(", ".join(summary["estimator"]))


@pytest.mark.parametrize(
    ("path", "label"),
    [
        ("out/seed-static.closed-form.csv", "closed-form"),
        ("graph.csv", "graph"),
        ("run1-ekf.csv", "ekf"),
        ("rec/estimates.csv", "estimates.csv"),
        ("e.csv", "e.csv"),
    ],
)
def test_evaluate_names_the_estimator(path, label) -> None:
    assert estimator_label(path) == label


def test_compare_numbers_match_evaluate(rec_dir, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", str(rec_dir), "--out", str(out), "--estimators", "closed-form"]) == 0
    summary = pd.read_csv(out / "summary.csv")
    capsys.readouterr()
    assert main(["evaluate", str(rec_dir), str(out / "rec.closed-form.csv")]) == 0
    lines = dict(line.split() for line in capsys.readouterr().out.splitlines()[1:])
    assert float(lines["tip_err_pct"]) == pytest.approx(summary["tip_err_pct"][0], abs=0.006)


@pytest.mark.parametrize(
    ("argv", "pattern"),
    [
        (
            ["reprocess", "/no/such/rec", "--estimator", "baseline", "--out", "x.csv"],
            "not a recording",
        ),
        (["evaluate", "/no/such/rec", "x.csv"], "not a recording folder"),
    ],
)
def test_errors_are_one_line(argv, pattern, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pcc: error:") and pattern in err and "\n" not in err
    assert "Traceback" not in err


def test_bad_row_stops_or_is_skipped(rec_dir, tmp_path, capsys):
    df = pd.read_csv(rec_dir / "frames.csv", dtype=str)
    df.loc[100, "imu2_qz"] = "garbage"
    df.to_csv(rec_dir / "frames.csv", index=False)
    est = tmp_path / "e.csv"
    argv = ["reprocess", str(rec_dir), "--estimator", "closed-form", "--out", str(est)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "row 101 (line 102), column imu2_qz: not a number ('garbage')" in err
    assert main([*argv, "--skip-bad"]) == 0
    err = capsys.readouterr().err
    assert "skipped 1 bad row(s)" in err
    out = pd.read_csv(est)
    assert out["seg1_dx"].isna().sum() == 1 and pd.isna(out.loc[100, "seg2_dy"])


def test_bad_param_is_reported(rec_dir, capsys):
    argv = ["reprocess", str(rec_dir), "--estimator", "reference", "--out", "x.csv"]
    assert main([*argv, "--param", "gian=0.3"]) == 2
    assert "no parameter 'gian'" in capsys.readouterr().err


def test_calibrate_prints_alignment(rec_dir, capsys):
    assert main(["calibrate", str(rec_dir)]) == 0
    out = capsys.readouterr().out
    assert "imu1: alignment" in out and "imu2: alignment" in out


def test_bench_quick(capsys):
    assert main(["bench", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "closed-form offline, segment-frames/s" in out and "reference step latency" in out
    assert "pcc reprocess peak memory, 10 min at 20 Hz" in out


def test_help_states_assumptions(capsys):
    with pytest.raises(SystemExit):
        main(["reprocess", "--help"])
    out = capsys.readouterr().out
    assert "closed-form:" in out and "No drift model" in out


def test_compare_through_dask_equals_serial(rec_dir, tmp_path):
    args = ["compare", str(rec_dir), "--estimators", "closed-form,ekf", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--workers", "2"]) == 0
    a = pd.read_csv(tmp_path / "a" / "summary.csv").drop(columns=["us_per_frame"])
    b = pd.read_csv(tmp_path / "b" / "summary.csv").drop(columns=["us_per_frame"])
    pd.testing.assert_frame_equal(a, b)


def test_reprocess_smoother_chunks_on_dask_equal_serial(rec_dir, tmp_path, capsys):
    """The smoother's chunks on two local Dask worker processes (the tasks pickled): the same
    estimate CSV as solved here; --workers on another estimator is refused in one line."""
    argv = ["reprocess", str(rec_dir), "--estimator", "smoother", "--quiet"]
    argv += ["--param", "batch=1", "--param", "chunk=4", "--param", "overlap=1"]
    here, there = tmp_path / "here.csv", tmp_path / "there.csv"
    assert main([*argv, "--out", str(here), "--workers", "1"]) == 0
    assert main([*argv, "--out", str(there), "--workers", "2"]) == 0
    pd.testing.assert_frame_equal(pd.read_csv(here), pd.read_csv(there), check_exact=True)
    capsys.readouterr()
    bad = ["reprocess", str(rec_dir), "--estimator", "closed-form", "--out", str(here)]
    assert main([*bad, "--workers", "2", "--force"]) == 2
    assert "only the smoother's batch mode" in capsys.readouterr().err


def test_reprocess_workers_without_dask_names_the_extra(rec_dir, tmp_path, capsys, monkeypatch):
    """--workers 2 where Dask is not installed: one line naming the extra, before any work."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "distributed" else real(name, *a),
    )
    argv = ["reprocess", str(rec_dir), "--estimator", "smoother", "--param", "batch=1"]
    assert main([*argv, "--out", str(tmp_path / "e.csv"), "--workers", "2"]) == 2
    assert "pip install 'pcc-estimation[dask]'" in capsys.readouterr().err
