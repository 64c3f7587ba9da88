"""pcc live --sim end to end: the real driver on a pty, the recording, and offline equality."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.cli import main


@pytest.mark.parametrize("name", ["closed-form", "smoother"])
def test_live_sim_equals_reprocess(tmp_path, capsys, name):
    rec = tmp_path / "rec"
    argv = ["live", "--sim", "--duration", "3", "--estimator", name, "--record", str(rec)]
    assert main([*argv, "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "latency median" in out and "frames in" in out
    est = tmp_path / "re.csv"
    assert main(["reprocess", str(rec), "--estimator", name, "--out", str(est), "--quiet"]) == 0
    live = pd.read_csv(rec / "estimates.csv")
    offline = pd.read_csv(est)[live.columns]
    assert len(live) == len(offline) > 50
    np.testing.assert_allclose(live.to_numpy(), offline.to_numpy(), atol=1e-9, rtol=0)


def test_live_needs_a_source(capsys):
    assert main(["live", "--duration", "1"]) == 2
    assert "needs --sim, or --imu-port" in capsys.readouterr().err
