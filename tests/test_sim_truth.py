"""Simulated live and control runs record their truth beside each frame, found by its stamp.

A live recording keeps only the frames that arrived, so the truth of a row must be the truth of
the board's frame it holds: here frames are lost on the way (the first one too, so the stream
time is shifted from the simulation's), and every row's ``gt_`` values must still be the
simulator's of that frame, and evaluating the recording the same as evaluating its frames
against the simulator's own truth.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from pcc_estimation import evaluation as ev
from pcc_estimation.drivers.emulators import EmulatedImuBoard, Fault
from pcc_estimation.drivers.imu import DeviceError, ImuStream
from pcc_estimation.drivers.imu_protocol import ImuFrame
from pcc_estimation.estimators import make_estimator
from pcc_estimation.live import FrameTruth, run_live
from pcc_estimation.recording import Recording, read_recording
from pcc_estimation.simulate import SCENARIOS, simulate_recording

RATE = 50.0  # Hz
CAL = 1.0  # s of straight window
DURATION = 2.0  # s of stream time
LOST = (0, 7, 8, 30, 61)  # board frames lost on the way: dropped, and corrupted (8)


def _gt(frames: pd.DataFrame) -> list[str]:
    return [c for c in frames.columns if c.startswith("gt_")]


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A live run of a simulated recording through the emulated board, frames lost."""
    sc = replace(
        SCENARIOS["seed-dynamic"],
        duration=DURATION + 1.0,
        rate_hz=RATE,
        straight_until=CAL,
        tendons=False,
        raw=False,
    )
    sim = simulate_recording(sc)
    faults = [Fault(k, "corrupt" if k == 8 else "drop") for k in LOST]
    board = EmulatedImuBoard(sim.quat_wxyz, rate_hz=RATE, faults=faults)
    folder = tmp_path_factory.mktemp("live") / "rec"
    truth = FrameTruth.of_frames(sim.frames, board.period_us)
    try:
        with ImuStream(board.port, n_imus=sim.n, stall_timeout=2.0) as stream:
            board.start()
            run_live(
                stream,
                make_estimator("closed-form"),
                sim.robot,
                RATE,
                DURATION,
                folder,
                calibration_s=CAL,
                report=None,
                truth=truth,
                warn=lambda _: None,
            )
    finally:
        board.stop()
    return sim, folder


def test_each_row_has_the_truth_of_its_frame(live_run):
    sim, folder = live_run
    rec = read_recording(folder)
    k = rec.frames["mcu_seq"].to_numpy(int)
    assert not set(LOST) & set(k) and k[0] == 1 and rec.t[0] == 0.0
    cols = _gt(sim.frames)
    assert cols == _gt(rec.frames) and len(cols) >= 3 * sim.n
    np.testing.assert_array_equal(
        rec.frames[cols].to_numpy(), sim.frames[cols].to_numpy()[k], strict=True
    )
    # by position the rows would be wrong: the lost frames shift them
    by_row = sim.frames[cols].to_numpy()[: len(rec)]
    assert not np.array_equal(rec.frames[cols].to_numpy(), by_row)


def test_the_recording_evaluates_as_against_the_simulators_truth(live_run):
    sim, folder = live_run
    rec = read_recording(folder)
    est = pd.read_csv(folder / "estimates.csv")
    got = ev.summarize(ev.frame_errors(rec, est), rec)
    assert np.isfinite(got["tip_err_pct"]) and got["frames_evaluated"] > 40
    # the same recorded frames, their truth taken from the simulation by board frame
    cols = _gt(sim.frames)
    k = rec.frames["mcu_seq"].to_numpy(int)
    frames = rec.frames.drop(columns=cols).join(sim.frames[cols].iloc[k].reset_index(drop=True))
    reference = Recording.from_frames(rec.meta, frames)
    want = ev.summarize(ev.frame_errors(reference, est), reference)
    assert got == want


def test_a_stamp_the_board_does_not_give_is_refused():
    truth = FrameTruth(["gt_seg1_dx"], 20_000, lambda k: np.array([float(k)]))
    quat = np.array([[1.0, 0.0, 0.0, 0.0]])
    calib = np.zeros((1, 4), dtype=int)
    assert truth(ImuFrame(3, 60_000, quat, calib)) == {"gt_seg1_dx": 3.0}
    # the board time wraps (uint32 us) and is unrolled; seq wraps at 2^16
    k = 2**32 // 20_000 + 1
    wrapped = truth(ImuFrame(k & 0xFFFF, (k * 20_000) & 0xFFFFFFFF, quat, calib))
    assert wrapped == {"gt_seg1_dx": float(k)}
    with pytest.raises(DeviceError, match="not a stamp of the emulated board"):
        truth(ImuFrame((k + 1) & 0xFFFF, ((k + 1) * 20_000 + 7) & 0xFFFFFFFF, quat, calib))
    with pytest.raises(DeviceError, match=r"frame 9 \(board time 0 us\)"):  # a reset board
        FrameTruth(["gt_seg1_dx"], 20_000, lambda k: np.zeros(1))(ImuFrame(9, 0, quat, calib))


def test_control_on_devices_records_the_plants_truth(tmp_path):
    """``pcc control --sim``'s run: each row has the plant's truth of its frame (the run's
    own, :class:`~pcc_estimation.devices.ControlRun`) and the set-point in force at its time."""
    from pcc_estimation.devices import control_on_devices
    from pcc_estimation.plant import PlantParams
    from pcc_estimation.recording import RobotSpec, SegmentSpec

    folder = tmp_path / "ctl"
    q_target = np.radians([[20.0, 0.0]])
    run = control_on_devices(
        RobotSpec((SegmentSpec(0.375),)),
        [(CAL, q_target)],
        PlantParams(jump_deg=10.0, jump_at=1.5),
        make_estimator("closed-form"),
        open_loop=True,
        duration=DURATION,
        record=folder,
        rate_hz=10.0,
        calibration_s=CAL,
        report=None,
    )
    rec = read_recording(folder)
    k = rec.frames["mcu_seq"].to_numpy(int)
    np.testing.assert_array_equal(rec.gt_q(), run.q_true[k], strict=True)
    np.testing.assert_array_equal(rec.gt_drift(), run.drift[k], strict=True)
    assert np.degrees(run.drift[k[-1], 0]) > 10.0  # the jump, after the plant's own window
    target = rec.frames[["target_seg1_dx", "target_seg1_dy"]].to_numpy()
    np.testing.assert_array_equal(target, np.where(rec.t[:, None] >= CAL, q_target, 0.0))
    est = pd.read_csv(folder / "estimates.csv")
    assert np.isfinite(ev.summarize(ev.frame_errors(rec, est), rec)["tip_err_pct"])


def test_frames_read_together_are_behind_once():
    """Frames the loop reads together waited for it: all but the newest are behind, and a late
    one is behind, each frame counted once (they were counted twice, queued and late: 1606 of
    1001 frames behind at 100 Hz). The interval (0.5 s) is far above the loop's own time per
    frame, so only the five frames read a second late count."""
    from pcc_estimation.drivers.imu_protocol import ImuFrame
    from pcc_estimation.estimators import make_estimator
    from pcc_estimation.live import run_live
    from pcc_estimation.recording import RobotSpec, SegmentSpec

    period_us = 500_000
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))

    class Stream:
        port = "fake"
        k = 0

        def read(self):
            # one frame per read, but frames 10-14 arrive in one read, a second late
            count = 5 if self.k == 10 else 1
            now = time.monotonic() - (1.0 if count > 1 else 0.0)
            out = [
                ImuFrame(j, j * period_us, ident, np.full((2, 4), 3), host_time=now)
                for j in range(self.k, self.k + count)
            ]
            self.k += count
            return out

    robot = RobotSpec((SegmentSpec(0.375), SegmentSpec(0.375)))
    est = make_estimator("baseline")
    stats = run_live(Stream(), est, robot, 2.0, 10.0, calibration_s=2.0, report=None)
    assert stats.behind == 5
