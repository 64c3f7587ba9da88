"""Tests of pcc_estimation.evaluation on tiny in-memory recordings."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from pcc_estimation import evaluation as ev
from pcc_estimation.kinematics import (
    exp_so3,
    forward_kinematics,
    matrix_to_quat_wxyz,
    segment_translation,
)
from pcc_estimation.recording import CalibrationSpec, Meta, Recording, RobotSpec, SegmentSpec

RATE = 10.0
STRAIGHT_UNTIL = 0.25  # frames t = 0.0, 0.1, 0.2 are the calibration window


def make_meta(lengths=(0.5,), base_wxyz=(1.0, 0.0, 0.0, 0.0)) -> Meta:
    segs = tuple(SegmentSpec(length=L) for L in lengths)
    return Meta(
        rate_hz=RATE,
        robot=RobotSpec(segs, base_wxyz),
        calibration=CalibrationSpec(straight_until=STRAIGHT_UNTIL),
        name="tiny",
    )


def make_frames(q: np.ndarray, drift: np.ndarray | None = None, gt: bool = True) -> pd.DataFrame:
    """Frame table for truth ``q`` (frames, n, 2): identity IMU quaternions, gt_ columns."""
    frames, n = q.shape[:2]
    d: dict[str, np.ndarray] = {"t": np.arange(frames) / RATE}
    for i in range(1, n + 1):
        for a, v in zip("wxyz", (1.0, 0.0, 0.0, 0.0), strict=True):
            d[f"imu{i}_q{a}"] = np.full(frames, v)
        if gt:
            d[f"gt_seg{i}_dx"] = q[:, i - 1, 0]
            d[f"gt_seg{i}_dy"] = q[:, i - 1, 1]
            if drift is not None:
                d[f"gt_imu{i}_drift"] = drift[:, i - 1]
    return pd.DataFrame(d)


def make_recording(q, drift=None, lengths=(0.5,), base_wxyz=(1.0, 0.0, 0.0, 0.0)) -> Recording:
    q = np.asarray(q, dtype=float)
    drift = None if drift is None else np.asarray(drift, dtype=float)
    return Recording.from_frames(make_meta(lengths, base_wxyz), make_frames(q, drift))


def make_estimates(rec: Recording, q, drift=None) -> pd.DataFrame:
    """Estimates table with ``q`` (frames, n, 2) and ``drift`` (frames, n), tips by FK."""
    q = np.asarray(q, dtype=float)
    n = rec.n
    drift = np.zeros((len(rec), n)) if drift is None else np.asarray(drift, dtype=float)
    tip = forward_kinematics(q, rec.robot.lengths, rec.robot.R_W_0).tip
    d: dict[str, np.ndarray] = {"t": rec.t.copy()}
    for i in range(1, n + 1):
        d[f"seg{i}_dx"] = q[:, i - 1, 0]
        d[f"seg{i}_dy"] = q[:, i - 1, 1]
    for i in range(1, n + 1):
        d[f"imu{i}_drift"] = drift[:, i - 1]
    d["tip_x"], d["tip_y"], d["tip_z"] = tip.T
    return pd.DataFrame(d)


def bending_q(frames: int = 8, n: int = 2) -> np.ndarray:
    """Straight during calibration, then a growing 3D bend."""
    t = np.arange(frames) / RATE
    ramp = np.clip(t - STRAIGHT_UNTIL, 0.0, None)[:, None]
    q = np.zeros((frames, n, 2))
    q[:, :, 0] = ramp * np.linspace(1.0, 2.0, n)
    q[:, :, 1] = -0.5 * ramp
    return q


# --------------------------------------------------------------------------------------------
def test_perfect_estimates_give_zero_errors() -> None:
    q = bending_q()
    drift = np.linspace(0.0, 0.3, len(q))[:, None] * np.array([1.0, -2.0])
    rec = make_recording(q, drift, lengths=(0.4, 0.35), base_wxyz=(0.0, 1.0, 0.0, 0.0))
    est = make_estimates(rec, q, drift)
    errors = ev.frame_errors(rec, est)
    metric_cols = [c for c in errors.columns if c != "t"]
    assert set(metric_cols) == {
        "tip_err_m",
        "tip_err_pct",
        "seg1_pos_err_m",
        "seg2_pos_err_m",
        "seg1_dR",
        "seg2_dR",
        "seg1_q_err",
        "seg2_q_err",
        "imu1_drift_err",
        "imu2_drift_err",
    }
    assert (errors[metric_cols].to_numpy() == 0.0).all()
    summary = ev.summarize(errors, rec)
    assert summary["frames_evaluated"] == 5
    assert summary["frames_skipped"] == 0
    for key, value in summary.items():
        if not key.startswith("frames_"):
            assert value == 0.0, key


def test_known_q_offset_gives_analytic_tip_error() -> None:
    L, a = 0.5, 0.1
    frames = 6
    q_true = np.zeros((frames, 1, 2))
    rec = make_recording(q_true, lengths=(L,))
    q_hat = q_true.copy()
    q_hat[:, 0, 0] = a
    errors = ev.frame_errors(rec, make_estimates(rec, q_hat))
    # Independent: t(q) = L / D^2 [(1 - cos D) dx, (1 - cos D) dy, D sin D] with D = a, dy = 0.
    expected = math.dist((L * (1 - math.cos(a)) / a, 0.0, L * math.sin(a) / a), (0.0, 0.0, L))
    assert np.allclose(errors["tip_err_m"], expected, rtol=1e-12, atol=0)
    # Same through the library's segment map, and in percent of the length.
    t_lib = segment_translation(np.array([a, 0.0]), L) - segment_translation(np.zeros(2), L)
    assert np.isclose(np.linalg.norm(t_lib), expected, rtol=1e-12)
    assert np.allclose(errors["tip_err_pct"], 100.0 * expected / L, rtol=1e-12)
    assert np.allclose(errors["seg1_q_err"], a, rtol=1e-12)
    summary = ev.summarize(errors, rec)
    assert summary["tip_err_m"] == pytest.approx(expected, rel=1e-12)
    assert summary["tip_err_m_p95"] == pytest.approx(expected, rel=1e-12)
    assert summary["tip_err_pct_max"] == pytest.approx(100.0 * expected / L, rel=1e-12)
    assert summary["q_err_deg"] == pytest.approx(math.degrees(a), rel=1e-12)
    assert summary["seg1_q_err_deg"] == pytest.approx(math.degrees(a), rel=1e-12)


def test_estimated_lengths_are_used() -> None:
    q = np.zeros((5, 1, 2))
    rec = make_recording(q, lengths=(0.5,))
    est = make_estimates(rec, q)
    est["seg1_length"] = 0.52
    errors = ev.frame_errors(rec, est)
    assert np.allclose(errors["tip_err_m"], 0.02, rtol=1e-12)
    lengths = ev.estimate_lengths(est.drop(columns="seg1_length"), rec.robot.lengths)
    assert lengths.shape == (5, 1) and (lengths == 0.5).all()


def test_drift_error_wraps() -> None:
    frames = 5
    q = np.zeros((frames, 1, 2))
    rec = make_recording(q, np.full((frames, 1), math.radians(179.0)))
    est = make_estimates(rec, q, np.full((frames, 1), math.radians(-179.0)))
    errors = ev.frame_errors(rec, est)
    assert np.allclose(errors["imu1_drift_err"], math.radians(2.0), rtol=1e-9)
    assert ev.summarize(errors, rec)["drift_err_deg"] == pytest.approx(2.0, rel=1e-9)
    assert ev.wrap_angle(math.pi) == pytest.approx(math.pi)
    assert ev.wrap_angle(-math.pi) == pytest.approx(math.pi)
    # The sign is kept: estimate below the truth -> negative error.
    est2 = make_estimates(rec, q, np.full((frames, 1), math.radians(178.0)))
    assert np.allclose(ev.frame_errors(rec, est2)["imu1_drift_err"], math.radians(-1.0))


def test_nan_rows_and_bad_frames_are_excluded_and_counted() -> None:
    q = bending_q(frames=10, n=2)
    frames = make_frames(q, np.zeros((10, 2)))
    frames.loc[7, "imu2_qx"] = np.nan  # a bad input frame
    rec = Recording.from_frames(make_meta((0.4, 0.35)), frames, skip_bad=True)
    assert not rec.valid[7]
    q_hat = q + 0.01
    est = make_estimates(rec, q_hat)
    est.loc[4, ["seg1_dx", "seg1_dy", "imu1_drift"]] = np.nan  # estimator gave up
    assert np.isfinite(est.loc[7].to_numpy()).all()  # finite, but the input frame was bad
    est["valid"] = 1
    est.loc[8, "valid"] = 0  # flagged by the estimator
    errors = ev.frame_errors(rec, est)
    for r in (4, 7, 8):
        assert errors.drop(columns="t").iloc[r].isna().all()
    summary = ev.summarize(errors, rec)
    # Window t > 0.25: rows 3..9 (7 frames), of which 4, 7, 8 are skipped.
    assert summary["frames_evaluated"] == 4
    assert summary["frames_skipped"] == 3
    assert np.isfinite(summary["tip_err_m"])
    expected_q = np.hypot(0.01, 0.01)
    assert summary["q_err_deg"] == pytest.approx(math.degrees(expected_q), rel=1e-9)
    # since overrides the window.
    assert ev.summarize(errors, rec, since=0.75)["frames_evaluated"] == 1  # row 9 only


def test_delta_r_zero_at_t0_and_constant_offset() -> None:
    frames, a = 6, 0.3
    q_true = np.zeros((frames, 1, 2))
    rec = make_recording(q_true)
    # Estimate right at calibration, then a constant bend offset a about the y axis.
    q_hat = q_true.copy()
    q_hat[3:, 0, 0] = a
    errors = ev.frame_errors(rec, make_estimates(rec, q_hat))
    dR = errors["seg1_dR"].to_numpy()
    assert dR[0] == 0.0
    assert np.allclose(dR[:3], 0.0)
    # R_hat^T R_true = Exp(-a e_y): |R - I|_F = sqrt(2 (1 - cos a)^2 + 2 sin^2 a).
    hand = math.sqrt(2 * (1 - math.cos(a)) ** 2 + 2 * math.sin(a) ** 2)
    assert hand == pytest.approx(2 * math.sqrt(2) * math.sin(a / 2))
    assert np.allclose(dR[3:], hand, rtol=1e-12)
    # A constant offset from t0 on is removed by the t0 reference.
    q_const = q_true.copy()
    q_const[:, 0, 0] = a
    dR_const = ev.frame_errors(rec, make_estimates(rec, q_const))["seg1_dR"].to_numpy()
    assert np.allclose(dR_const, 0.0, atol=1e-15)


def test_check_estimates_messages() -> None:
    q = np.zeros((5, 2, 2))
    rec = make_recording(q, lengths=(0.3, 0.3))
    est = make_estimates(rec, q)
    ev.check_estimates(est, rec)
    with pytest.raises(ValueError, match=r"^run\.csv: missing column seg2_dy$"):
        ev.check_estimates(est.drop(columns="seg2_dy"), rec, source="run.csv")
    with pytest.raises(ValueError, match="missing column tip_z"):
        ev.frame_errors(rec, est.drop(columns="tip_z"))
    shifted = est.copy()
    shifted.loc[3, "t"] += 0.05
    with pytest.raises(ValueError, match=r"run\.csv: row 4: t = 0\.35 but recording tiny has t"):
        ev.check_estimates(shifted, rec, source="run.csv")
    with pytest.raises(ValueError, match="4 rows but recording tiny has 5 frames"):
        ev.check_estimates(est.iloc[:4], rec)
    extra = est.assign(seg3_dx=0.0)
    with pytest.raises(ValueError, match="seg3_dx but recording tiny has 2 segments"):
        ev.check_estimates(extra, rec)
    # t written with fewer digits still matches.
    rounded = est.assign(t=np.round(est["t"] + 1e-8, 7))
    ev.check_estimates(rounded, rec)


def test_no_truth_raises() -> None:
    q = np.zeros((5, 1, 2))
    frames = make_frames(q, gt=False)
    rec = Recording.from_frames(make_meta(), frames)
    with pytest.raises(ValueError, match="recording tiny has no truth: no gt_ or mc_ columns"):
        ev.frame_errors(rec, make_estimates(rec, q))


def test_mocap_fallback_with_occlusion(tmp_path) -> None:
    frames_n = 8
    q = bending_q(frames=frames_n, n=2)
    lengths = (0.4, 0.35)
    base_R = exp_so3([0.2, -0.1, 0.4])
    base_p = np.array([0.1, -0.2, 1.0])
    pose = forward_kinematics(q, lengths, base_R, base_p)
    # A constant marker-body rotation on segment 2: Delta R must ignore it.
    X = exp_so3([0.0, 0.3, 0.1])
    frames = make_frames(q, gt=False)
    bodies = {
        "base": (np.broadcast_to(base_p, (frames_n, 3)), np.broadcast_to(base_R, (frames_n, 3, 3))),
        "seg1": (pose.p_W_i[:, 1], pose.R_W_i[:, 1]),
        "seg2": (pose.p_W_i[:, 2], pose.R_W_i[:, 2] @ X),
    }
    for body, (p, R) in bodies.items():
        quat = matrix_to_quat_wxyz(R)
        for k, a in enumerate("xyz"):
            frames[f"mc_{body}_{a}"] = p[:, k]
        for k, a in enumerate("wxyz"):
            frames[f"mc_{body}_q{a}"] = quat[:, k]
    occluded = [c for c in frames.columns if c.startswith("mc_seg2_")]
    frames.loc[5, occluded] = np.nan
    rec = Recording.from_frames(make_meta(lengths), frames)
    assert rec.gt_q() is None
    est = make_estimates(rec, q)
    errors = ev.frame_errors(rec, est)
    assert not any(c.endswith("_q_err") or c.endswith("_drift_err") for c in errors.columns)
    assert np.isnan(errors.loc[5, "tip_err_m"]) and np.isnan(errors.loc[5, "seg2_dR"])
    assert errors.loc[5, "seg1_pos_err_m"] == pytest.approx(0.0, abs=1e-12)
    ok = errors.drop(index=5).drop(columns="t").to_numpy()
    assert np.allclose(ok, 0.0, atol=1e-9)
    summary = ev.summarize(errors, rec)
    assert summary["frames_evaluated"] == 4  # rows 3..7 without 5
    assert summary["frames_skipped"] == 1
    assert "q_err_deg" not in summary and "drift_err_deg" not in summary
    # An offset estimate is measured against the mocap tip.
    q_off = q.copy()
    q_off[:, 1, 1] += 0.05
    err_off = ev.frame_errors(rec, make_estimates(rec, q_off))
    assert (err_off.drop(index=5)["tip_err_m"] > 1e-3).all()
    shapes = ev.plot_shapes(rec, {"offset": est}, [0.5, 0.7], tmp_path / "mocap_shapes.png")
    assert shapes.stat().st_size > 1000


def test_evaluation_table_and_format() -> None:
    q = bending_q(frames=8, n=2)
    rec = make_recording(q, np.zeros((8, 2)), lengths=(0.4, 0.35))
    runs = [
        ev.EvaluationRun("tiny", "perfect", rec, make_estimates(rec, q), seconds=0.008),
        {
            "recording": "tiny",
            "estimator": "offset",
            "rec": rec,
            "est": make_estimates(rec, q + 0.02),
        },
    ]
    table = ev.evaluation_table(runs)
    assert list(table["estimator"]) == ["perfect", "offset"]
    assert list(table.columns[:3]) == ["recording", "estimator", "tip_err_m"]
    assert table.columns[-1] == "us_per_frame"
    assert table.loc[0, "us_per_frame"] == pytest.approx(1000.0)
    assert pd.isna(table.loc[1, "us_per_frame"])
    assert table.loc[1, "tip_err_pct"] > 0.0
    assert table.loc[0, "frames_evaluated"] == 5
    text = ev.format_table(table)
    lines = text.splitlines()
    assert len(lines) == 3 and "perfect" in lines[1] and "offset" in lines[2]
    assert "1000.0" in lines[1] and lines[2].rstrip().endswith("-")
    short = ev.format_table(table, columns=["estimator", "tip_err_pct", "frames_evaluated"])
    assert short.splitlines()[1].split() == ["perfect", "0.00", "5"]


def test_figures_are_written(tmp_path) -> None:
    q = bending_q(frames=8, n=2)
    drift = np.linspace(0.0, 0.2, 8)[:, None] * np.ones(2)
    rec = make_recording(q, drift, lengths=(0.4, 0.35))
    ests = {"perfect": make_estimates(rec, q, drift), "offset": make_estimates(rec, q + 0.05)}
    ests["offset"].loc[6, ["seg1_dx", "seg1_dy"]] = np.nan
    errors = {k: ev.frame_errors(rec, e) for k, e in ests.items()}
    paths = [
        ev.plot_tip_error(errors, tmp_path / "tip.png", title="tiny", log=False),
        ev.plot_drift(rec, ests, tmp_path / "drift.png"),
        ev.plot_q(rec, ests, tmp_path / "q.png"),
        ev.plot_shapes(rec, ests, [0.0, 0.5, 0.6], tmp_path / "sub" / "shapes.png"),
    ]
    for p in paths:
        assert p.exists() and p.stat().st_size > 1000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_figures_read_at_a_glance(tmp_path) -> None:
    from dataclasses import replace

    from PIL import Image

    from pcc_estimation.recording import BendWindow

    q = bending_q(frames=8, n=2)
    drift = np.linspace(0.0, 0.2, 8)[:, None] * np.ones(2)
    rec = make_recording(q, drift, lengths=(0.4, 0.35))
    cal = CalibrationSpec(STRAIGHT_UNTIL, (BendWindow(0.25, 0.45, 0.0),), mocap_until=0.35)
    rec = replace(rec, meta=replace(rec.meta, calibration=cal))
    ests = {"perfect": make_estimates(rec, q, drift), "offset": make_estimates(rec, q + 0.05)}
    errors = {k: ev.frame_errors(rec, e) for k, e in ests.items()}
    windows = [
        "calibration: straight and still",
        "calibration: bends",
        "calibration: motion capture",
    ]
    figs = {
        "tip": ev.tip_error_figure(errors, rec=rec),
        "drift": ev.drift_figure(rec, ests),
        "q": ev.q_figure(rec, ests),
        "shapes": ev.shapes_figure(rec, ests, [0.3, 0.7]),
    }
    panels = {"tip": (2, 1), "drift": (2, 2), "q": (2, 4), "shapes": (1, 2)}
    for key, fig in figs.items():
        assert fig.get_suptitle().startswith("tiny: "), key
        assert fig.get_suptitle().endswith("of perfect, offset"), key
        rows, cols = panels[key]
        assert len(fig.axes) == rows * cols, key
        (legend,) = fig.legends
        labels = [t.get_text() for t in legend.get_texts()]
        if key == "shapes":
            assert labels == ["truth", "perfect", "offset"]
        else:
            assert labels == (["truth"] if key != "tip" else []) + windows, key
            # one row per estimator, named; the truth is drawn over the estimate
            for k, name in enumerate(ests):
                assert fig.axes[k * cols].get_ylabel().startswith(name + "\n"), key
            if key != "tip":
                for ax in fig.axes:
                    *_, est_line, truth_line = ax.get_lines()
                    assert truth_line.get_color() == "k"
                    assert truth_line.get_zorder() > est_line.get_zorder()
                    assert est_line.get_color() != "k"
        # the legend and the title stay off every panel
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        boxes = [legend.get_window_extent(renderer), fig._suptitle.get_window_extent(renderer)]
        assert not _overlap(*boxes), key
        for ax in fig.axes:
            assert not any(_overlap(b, ax.get_window_extent(renderer)) for b in boxes), key
    mean_after = errors["offset"]["tip_err_pct"][rec.t > STRAIGHT_UNTIL].mean()
    assert f"mean {mean_after:.2f} %" in figs["tip"].axes[1].get_title(loc="right")
    assert [ax.get_title() for ax in figs["drift"].axes[:2]] == [
        "IMU 1 drift about gravity",
        "IMU 2 drift about gravity",
    ]
    path = ev.plot_q(rec, ests, tmp_path / "q.png", title="bench 3")
    with Image.open(path) as png:
        assert png.text["Title"] == "bench 3: bending q of perfect, offset"
        assert png.text["Description"] == "legend: " + "; ".join(["truth", *windows])
