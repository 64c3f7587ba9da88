"""pcc view and pcc live --view rerun: saved .rrd files read back with rerun's own reader, the
scene's arrays, and the faults (no rerun, no display, an existing output)."""

from __future__ import annotations

import dataclasses
import os
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pcc_estimation import schema
from pcc_estimation.cli import main
from pcc_estimation.model.pcc import forward_kinematics
from pcc_estimation.recording import read_recording
from pcc_estimation.viewer import build_scene

from .conftest import TOL_RRD_POSITION_M, TOL_RRD_SCALAR

ROOT = Path(__file__).resolve().parents[1]
#: 30 s at 20 Hz, two segments, simulated truth and motion capture of the same run.
DATASET = ROOT / "datasets" / "seed-dynamic-30s"


@pytest.fixture(scope="module")
def estimates(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("est")
    paths = {}
    for name in ("closed-form", "baseline"):
        paths[name] = out / f"{name}.csv"
        argv = ["reprocess", str(DATASET), "--estimator", name, "--out", str(paths[name])]
        assert main([*argv, "--quiet"]) == 0
    return paths


def _read_rrd(path: Path) -> dict[str, dict[str, list]]:
    """Every temporal entity of an .rrd: its ``time`` (s) and component columns, row by row,
    through rerun's own reader."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            values = batch.column(name).to_pylist()
            if name == "time":
                values = [v.total_seconds() for v in values]
            cols.setdefault(name, []).extend(values)
    for cols in out.values():  # chunks may come in any order: sort every entity by time
        order = np.argsort(cols["time"], kind="stable")
        for name in cols:
            cols[name] = [cols[name][i] for i in order]
    return out


def test_view_saves_what_the_estimates_say(tmp_path, estimates, capsys):
    pytest.importorskip("rerun")
    rrd = tmp_path / "view.rrd"
    argv = ["view", str(DATASET), str(estimates["closed-form"]), str(estimates["baseline"])]
    assert main([*argv, "--save", str(rrd)]) == 0
    assert "to " + str(rrd) in capsys.readouterr().out
    rec = read_recording(DATASET)
    est = pd.read_csv(estimates["closed-form"])
    ent = _read_rrd(rrd)
    for path in (
        "/world/truth/shape",
        "/world/imus",
        "/world/estimates/baseline/shape",
        "/tip_error_pct/baseline",
        "/q_deg/seg2/dy/truth",
        "/drift_deg/imu2/truth",
    ):
        assert len(ent[path]["time"]) == len(rec), path
    shape = ent["/world/estimates/closed-form/shape"]
    np.testing.assert_allclose(shape["time"], rec.t, atol=1e-9, rtol=0)  # ns timeline
    k = 400  # a frame in the motion, after the 25 deg drift jump
    tip_rrd = np.array(ent["/world/estimates/closed-form/tip"]["Points3D:positions"][k][0])
    tip_est = est.loc[k, ["tip_x", "tip_y", "tip_z"]].to_numpy(float)
    np.testing.assert_allclose(tip_rrd, tip_est, atol=TOL_RRD_POSITION_M, rtol=0)
    strip = np.array(shape["LineStrips3D:strips"][k][0])
    np.testing.assert_allclose(strip[0], 0.0, atol=TOL_RRD_POSITION_M)  # base at the origin
    np.testing.assert_allclose(strip[-1], tip_est, atol=TOL_RRD_POSITION_M, rtol=0)
    q_rrd = ent["/q_deg/seg2/dx/closed-form"]["Scalars:scalars"][k][0]
    assert q_rrd == pytest.approx(np.degrees(est.loc[k, "seg2_dx"]), abs=TOL_RRD_SCALAR)
    true_tip = forward_kinematics(rec.gt_q()[k], rec.robot.lengths, rec.robot.R_W_0).tip
    truth = np.array(ent["/world/truth/shape"]["LineStrips3D:strips"][k][0])
    np.testing.assert_allclose(truth[-1], true_tip, atol=TOL_RRD_POSITION_M, rtol=0)
    # The IMU triads: three orthogonal arrows of one length per IMU, at the IMUs on the truth
    # (imu_s = 1: the segment tips).
    arrows = np.array(ent["/world/imus"]["Arrows3D:vectors"][k]).reshape(rec.n, 3, 3)
    gram = arrows @ np.swapaxes(arrows, 1, 2)
    np.testing.assert_allclose(
        gram, np.broadcast_to(gram[0, 0, 0] * np.eye(3), gram.shape), atol=1e-9
    )
    origins = np.array(ent["/world/imus"]["Arrows3D:origins"][k]).reshape(rec.n, 3, 3)
    np.testing.assert_allclose(origins[-1, 0], true_tip, atol=TOL_RRD_POSITION_M, rtol=0)


def test_view_never_overwrites(tmp_path, estimates, capsys):
    pytest.importorskip("rerun")
    rrd = tmp_path / "view.rrd"
    rrd.write_bytes(b"an earlier view")
    argv = ["view", str(DATASET), str(estimates["closed-form"]), "--save", str(rrd)]
    assert main(argv) == 2
    assert f"{rrd}: exists; choose a new file name or pass --force" in capsys.readouterr().err
    assert rrd.read_bytes() == b"an earlier view"
    assert main([*argv, "--force"]) == 0
    assert len(_read_rrd(rrd)["/q_deg/seg1/dx/closed-form"]["time"]) == 601


def test_view_without_display_says_what_to_do(monkeypatch, capsys):
    pytest.importorskip("rerun")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["view", str(DATASET)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pcc: error: pcc view: no display") and "--save FILE.rrd" in err
    assert len(err.splitlines()) == 1


def test_view_without_rerun_is_one_line():
    """The console script's own path with rerun made unimportable (as where it is not
    installed): one line saying how to get it, exit 2."""
    block = "import sys; sys.modules['rerun'] = None; from pcc_estimation.cli import main; "
    code = block + f"sys.exit(main(['view', {str(DATASET)!r}, '--save', 'never.rrd']))"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONSTARTUP"}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "pcc: error: pcc view needs rerun-sdk: pip install 'pcc-estimation[view]'"
    )


def test_live_view_rerun_without_rerun(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)
    argv = ["live", "--sim", "--duration", "2", "--view", "rerun", "--record", str(tmp_path / "r")]
    assert main(argv) == 2
    assert capsys.readouterr().err.strip() == (
        "pcc: error: pcc live --view rerun needs rerun-sdk: pip install 'pcc-estimation[view]'"
    )
    assert not (tmp_path / "r").exists()  # refused before any device or recording started


def test_live_streams_every_estimate_to_rerun(tmp_path, capsys):
    pytest.importorskip("rerun")
    rec_dir, rrd = tmp_path / "rec", tmp_path / "live.rrd"
    argv = ["live", "--sim", "--duration", "3", "--record", str(rec_dir), "--view-save", str(rrd)]
    assert main([*argv, "--quiet"]) == 0
    est = pd.read_csv(rec_dir / "estimates.csv")
    ent = _read_rrd(rrd)
    q = ent["/q_deg/seg1/dy/closed-form"]
    assert len(q["time"]) == len(est) > 50
    np.testing.assert_allclose(q["time"], est["t"], atol=1e-9, rtol=0)
    got = np.array([v[0] for v in q["Scalars:scalars"]])
    np.testing.assert_allclose(got, np.degrees(est["seg1_dy"]), atol=TOL_RRD_SCALAR, rtol=0)
    tips = np.array([v[0] for v in ent["/world/estimates/closed-form/tip"]["Points3D:positions"]])
    np.testing.assert_allclose(tips, est[["tip_x", "tip_y", "tip_z"]], atol=TOL_RRD_POSITION_M)


def test_scene_of_motion_capture_places_estimates_at_the_base_body(estimates):
    """Without gt_ columns the truth is the rigid bodies, and each shape stands on mc_base."""
    rec = read_recording(DATASET)
    gt = [c for c in rec.frames.columns if c.startswith("gt_")]
    mocap = dataclasses.replace(rec, frames=rec.frames.drop(columns=gt))
    scene = build_scene(mocap, {"cf": pd.read_csv(estimates["closed-form"])})
    assert scene.truth.source == "mocap" and scene.truth_shape is None
    bodies = [rec.mc_pose(b)[0] for b in ("base", "seg1", "seg2")]
    np.testing.assert_array_equal(scene.truth_bodies, np.stack(bodies, axis=1))
    track = scene.tracks[0]
    np.testing.assert_allclose(track.shape[:, 0], bodies[0], atol=1e-12, rtol=0)
    assert scene.imu_p is None and "no calibration" in scene.notes[0]
    # the tip error is the metrics' own, from the same placement
    tip_err = np.linalg.norm(track.tip - bodies[2], axis=1) / rec.robot.total_length * 100
    np.testing.assert_allclose(track.tip_err_pct, tip_err, atol=1e-9, rtol=0)
    assert schema.T in pd.read_csv(estimates["closed-form"]).columns


def test_view_names_the_estimate_file_of_another_recording(tmp_path, capsys):
    pytest.importorskip("rerun")
    other = tmp_path / "other.csv"
    rec = read_recording(ROOT / "datasets" / "seed-static-1min")
    est = pd.DataFrame({schema.T: rec.t[:10], "seg1_dx": 0.0})
    est.to_csv(other, index=False)
    assert main(["view", str(DATASET), str(other), "--save", str(tmp_path / "v.rrd")]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith(f"pcc: error: {other}: missing column") and not (tmp_path / "v.rrd").exists()
    )


def test_view_connects_to_a_running_viewer(tmp_path, estimates):
    """--connect through rerun's gRPC to rerun's own program, which saves what it receives."""
    pytest.importorskip("rerun")
    rerun_cli = pytest.importorskip("rerun_cli")
    program = Path(rerun_cli.__file__).parent / "rerun"
    with socket.socket() as s:  # a free port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    received, log = tmp_path / "received.rrd", tmp_path / "rerun.log"
    with open(log, "w") as out:
        cmd = [str(program), "--port", str(port), "--save", str(received)]
        viewer = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30
        while "Listening for gRPC" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        argv = ["view", str(DATASET), str(estimates["closed-form"])]
        assert main([*argv, "--connect", f"127.0.0.1:{port}"]) == 0
        size, deadline = -1, time.monotonic() + 10
        while received.stat().st_size != size and time.monotonic() < deadline:  # written out
            size = received.stat().st_size
            time.sleep(0.3)
    finally:
        viewer.terminate()
        viewer.wait(timeout=30)
    with warnings.catch_warnings():  # a file cut by the signal has no footer: rerun says so
        warnings.simplefilter("ignore")
        ent = _read_rrd(received)
    assert len(ent["/world/estimates/closed-form/shape"]["time"]) == 601
