"""pcc live --sim end to end: the real driver on a pty, the recording, and offline equality."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.cli import main


@pytest.mark.parametrize("name", ["closed-form", "smoother"])
def test_live_sim_equals_reprocess(tmp_path, capsys, name):
    rec = tmp_path / "rec"
    argv = ["live", "--sim", "--duration", "3", "--estimator", name, "--record", str(rec)]
    assert main([*argv, "--straight-until", "1.5", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "latency median" in out and "frames in" in out
    # --straight-until means the same with --sim: the simulated arm's window and the meta's
    assert json.loads((rec / "meta.json").read_text())["calibration"]["straight_until"] == 1.5
    est = tmp_path / "re.csv"
    assert main(["reprocess", str(rec), "--estimator", name, "--out", str(est), "--quiet"]) == 0
    live = pd.read_csv(rec / "estimates.csv")
    offline = pd.read_csv(est)[live.columns]
    assert len(live) == len(offline) > 50
    np.testing.assert_allclose(live.to_numpy(), offline.to_numpy(), atol=1e-9, rtol=0)
    # the recording carries the simulation's truth: pcc evaluate reads it
    assert main(["evaluate", str(rec), str(rec / "estimates.csv")]) == 0
    tip = float(capsys.readouterr().out.split("tip_err_pct ")[1].split()[0])
    assert 0.0 < tip < 1.0


def test_live_needs_a_source(capsys):
    assert main(["live", "--duration", "1"]) == 2
    assert "needs --sim, or --imu-port" in capsys.readouterr().err
    assert main(["live", "--sim", "--duration", "3", "--straight-until", "3"]) == 2
    assert "--straight-until (3 s) must end before --duration (3 s)" in capsys.readouterr().err


def test_live_sim_raw_mode_and_motors(tmp_path, capsys):
    """Raw (AMG) frames through the host Mahony filter, tendon lengths from emulated motors."""
    from pcc_estimation.recording import read_recording

    rec_dir = tmp_path / "rec"
    argv = [
        "live",
        "--sim",
        "--raw",
        "--sim-motors",
        "--duration",
        "6",
        "--estimator",
        "closed-form",
        "--record",
        str(rec_dir),
        "--quiet",
    ]
    assert main(argv) == 0
    rec = read_recording(rec_dir)
    assert rec.has("imu1_gx", "imu2_mz", "tendon1_length", "tendon6_length")
    est = pd.read_csv(rec_dir / "estimates.csv")
    assert est["seg1_dx"].notna().all() and len(est) == len(rec)
    out = tmp_path / "re.csv"
    assert main(["reprocess", str(rec_dir), "--estimator", "closed-form", "--out", str(out)]) == 0
    np.testing.assert_allclose(pd.read_csv(out)[est.columns].to_numpy(), est.to_numpy(), atol=1e-9)


def test_live_view_offscreen(tmp_path):
    png = tmp_path / "shape.png"
    argv = ["live", "--sim", "--duration", "3", "--view-png", str(png), "--quiet"]
    assert main(argv) == 0
    assert png.stat().st_size > 1000
