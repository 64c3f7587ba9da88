"""The core issue's acceptance figures, on the built-in seed-like recording."""

from __future__ import annotations

import pytest

from pcc_estimation import evaluation as ev
from pcc_estimation.estimators import make_estimator
from pcc_estimation.simulate import SCENARIOS, simulate_recording


@pytest.fixture(scope="module")
def results():
    """2 segments, 0.75 m, 0.3 deg noise, ~1 deg/min drift ramps and a 25 deg jump."""
    sc = SCENARIOS["seed-static"]
    assert sc.noise_deg == 0.3 and sc.drift_rate_deg_per_min == 1.0
    assert any(abs(j.angle_deg) == 25.0 for j in sc.jumps)
    rec = simulate_recording(sc)
    assert rec.robot.total_length == pytest.approx(0.75)
    out = {}
    for name in ("baseline", "reference", "closed-form"):
        out[name] = ev.summarize(ev.frame_errors(rec, make_estimator(name).run(rec)), rec)
    return out


@pytest.mark.parametrize("name", ["reference", "closed-form"])
def test_drift_aware_tip_error(results, name):
    assert results[name]["tip_err_pct"] < 0.6
    assert results["baseline"]["tip_err_pct"] >= 4 * results[name]["tip_err_pct"]
