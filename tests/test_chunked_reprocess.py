"""``pcc reprocess`` in chunks (issue 17): the estimate of a recording read, estimated and written
a few frames at a time equals, byte for byte, the one-piece run (read whole, ``run`` once,
written once), for every estimator; the chunked reader skips and reports the same rows and
stops at the same first problem as the whole-file reader."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pcc_estimation.calibration import calibrate
from pcc_estimation.cli import main
from pcc_estimation.estimators import ESTIMATORS, make_estimator
from pcc_estimation.output import atomic_to_csv
from pcc_estimation.recording import FrameChunks, RecordingError, read_recording

# Seven frames a chunk: boundaries everywhere, inside the straight window (2 s, 40 frames)
# and the bend and motion-capture windows included.
CHUNK = "7"


def _simulate(out: Path, *extra: str) -> Path:
    argv = ["simulate", "--out", str(out), "--duration", "6", "--hold", "1.5", "--seed", "3"]
    assert main(argv + list(extra)) == 0
    return out


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, Path]:
    """Small recordings (6 s, 20 Hz, tendons): plain, calibrated from bends (gains fitted),
    from motion capture, and with tendons routed from the base and extension."""
    root = tmp_path_factory.mktemp("chunked")
    return {
        "plain": _simulate(root / "plain"),
        "bends": _simulate(
            root / "bends",
            "--calibration-bends",
            "0",
            "90",
            "--bend-duration",
            "1.5",
            "--encoder-gains",
            "0.9",
            "1.1",
        ),
        "mocap": _simulate(root / "mocap", "--mocap-until", "3"),
        # a motion-capture window to the last frame: every chunk held until calibration
        "mocap-all": _simulate(root / "mocap-all", "--mocap-until", "6"),
        "routed": _simulate(
            root / "routed", "--tendon-routing", "base", "--extension", "0", "0.05"
        ),
    }


def _one_piece(rec_dir: Path, name: str, out: Path, skip_bad: bool = False) -> bytes:
    """The estimate as before chunks: the recording read whole, one run, one write."""
    rec = read_recording(rec_dir, skip_bad=skip_bad)
    est = make_estimator(name)
    atomic_to_csv(est.run(rec, calibrate(rec)), out, index=False)
    return out.read_bytes()


def _chunked(rec_dir: Path, name: str, out: Path, *extra: str) -> bytes:
    argv = ["reprocess", str(rec_dir), "--estimator", name, "--out", str(out), "--quiet"]
    assert main(argv + ["--chunk-frames", CHUNK, *extra]) == 0
    return out.read_bytes()


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_every_estimator_in_chunks_equals_one_piece(recordings, tmp_path, name):
    rec = recordings["plain"]
    whole = _one_piece(rec, name, tmp_path / "whole.csv")
    assert _chunked(rec, name, tmp_path / "chunked.csv") == whole


@pytest.mark.parametrize(
    ("kind", "name"),
    [
        ("bends", "closed-form"),
        ("bends", "ekf"),
        ("mocap", "closed-form"),
        ("mocap", "reference"),
        ("routed", "closed-form"),
        ("routed", "ekf"),
        ("routed", "baseline"),
        ("mocap-all", "closed-form"),
    ],
)
def test_calibration_windows_and_lengths_in_chunks(recordings, tmp_path, kind, name):
    """Bend and motion-capture windows (mountings and gains from rows of several chunks) and
    segment lengths from tendons (the static estimators' last length carried over)."""
    rec = recordings[kind]
    whole = _one_piece(rec, name, tmp_path / "whole.csv")
    assert _chunked(rec, name, tmp_path / "chunked.csv") == whole


@pytest.mark.parametrize(
    ("kind", "name"), [("plain", "ekf"), ("bends", "closed-form"), ("mocap", "closed-form")]
)
def test_long_calibration_windows_in_two_passes(recordings, tmp_path, monkeypatch, kind, name):
    """Windows longer than reprocess holds: their rows alone kept for calibration, and the
    recording read again to be estimated, with the same bytes (and skipped rows, once)."""
    from pcc_estimation.cli import reprocess

    monkeypatch.setattr(reprocess, "_HOLD_FRAMES", 10)
    src = recordings[kind]
    rec = _corrupt(src, tmp_path / "bad", _bad_rows(src))
    whole = _one_piece(rec, name, tmp_path / "whole.csv", skip_bad=True)
    assert _chunked(rec, name, tmp_path / "chunked.csv", "--skip-bad") == whole


def _corrupt(src: Path, dst: Path, edits: dict[int, dict[str, str]], cut: bool = False) -> Path:
    """A copy of recording ``src`` with cells replaced: ``{row: {column: text}}`` (1-based
    data rows), and the last line cut in half (``cut``)."""
    shutil.copytree(src, dst)
    lines = (dst / "frames.csv").read_text().splitlines()
    header = lines[0].split(",")
    for row, cells in edits.items():
        fields = lines[row].split(",")
        for col, text in cells.items():
            fields[header.index(col)] = text
        lines[row] = ",".join(fields)
    text = "\n".join(lines) + "\n"
    if cut:
        text = text[: -len(lines[-1]) // 2]
    (dst / "frames.csv").write_text(text)
    return dst


def _t(src: Path, row: int) -> str:
    return (src / "frames.csv").read_text().splitlines()[row].split(",")[0]


# Bad rows at chunk boundaries (rows 7 | 8, 14 | 15), inside the calibration window and after.
def _bad_rows(src: Path) -> dict[int, dict[str, str]]:
    return {
        7: {"imu1_qw": "abc"},
        8: {"imu2_qw": "0", "imu2_qx": "0", "imu2_qy": "0", "imu2_qz": "0"},
        15: {"t": _t(src, 14)},  # not after the previous frame, across a boundary
        21: {"t": ""},
        22: {"tendon2_length": "1e300"},
        49: {"imu1_qy": ""},
        56: {"imu2_qz": "7"},
        100: {"mc_seg1_x": "x"},
    }


@pytest.mark.parametrize("name", ["closed-form", "ekf", "reference"])
def test_skipped_rows_at_chunk_boundaries(recordings, tmp_path, capsys, name):
    src = recordings["plain"]
    rec = _corrupt(src, tmp_path / "bad", _bad_rows(src), cut=True)
    whole = _one_piece(rec, name, tmp_path / "whole.csv", skip_bad=True)
    assert _chunked(rec, name, tmp_path / "chunked.csv", "--skip-bad") == whole
    err = capsys.readouterr().err
    one = read_recording(rec, skip_bad=True)
    assert f"pcc: skipped {len(one.bad_rows)} bad row(s) of {len(one)} in " in err
    assert "; ".join(str(b) for b in one.bad_rows[:3]) in err
    assert "last line incomplete" in err


def test_chunks_are_the_whole_recording(recordings, tmp_path):
    """The chunks, one after the other, are the whole-file reader's recording."""
    src = recordings["plain"]
    rec = _corrupt(src, tmp_path / "bad", _bad_rows(src))
    one = read_recording(rec, skip_bad=True)
    chunks = FrameChunks(rec, skip_bad=True, rows=7)
    parts = list(chunks)
    assert [len(p) for p in parts[:-1]] == [7] * (len(parts) - 1)
    assert chunks.bad_rows == list(one.bad_rows) and chunks.frames == len(one)
    np.testing.assert_array_equal(np.concatenate([p.t for p in parts]), one.t)
    np.testing.assert_array_equal(np.concatenate([p.valid for p in parts]), one.valid)
    np.testing.assert_array_equal(np.concatenate([p.quat_wxyz for p in parts]), one.quat_wxyz)


# The whole-file reader checks every cell, then the time, then each IMU's quaternions, then the
# time order: a chunk's later problem can be the one it reports first.
FIRST_PROBLEMS = {
    "cell after a quaternion": {3: {"imu1_qw": "0", "imu1_qx": "0"}, 40: {"imu2_qx": "zz"}},
    "quaternion after the time order": {15: {"t": "T14"}, 30: {"imu2_qw": "nan"}},
    "imu1 after imu2": {9: {"imu2_qy": ""}, 33: {"imu1_qz": "9"}},
    "time order across a boundary": {8: {"t": "T7"}},
    "absurd value": {9: {"tendon1_length": "1e300"}},
    "cell only": {110: {"mc_base_qw": "?"}},
}


@pytest.mark.parametrize("case", list(FIRST_PROBLEMS))
def test_first_problem_as_the_whole_file_reader(recordings, tmp_path, capsys, case):
    src = recordings["plain"]
    edits = {
        r: {c: (_t(src, int(v[1:])) if v.startswith("T") else v) for c, v in cells.items()}
        for r, cells in FIRST_PROBLEMS[case].items()
    }
    rec = _corrupt(src, tmp_path / "bad", edits)
    with pytest.raises(RecordingError) as whole:
        read_recording(rec)
    with pytest.raises(RecordingError) as chunked:
        list(FrameChunks(rec, rows=7))
    assert str(chunked.value) == str(whole.value)
    out = tmp_path / "est.csv"
    argv = ["reprocess", str(rec), "--estimator", "closed-form", "--out", str(out)]
    assert main(argv + ["--chunk-frames", CHUNK, "--quiet"]) == 2
    assert str(whole.value) in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.glob(".est.csv.*")) == []


def test_file_problems_as_the_whole_file_reader(recordings, tmp_path):
    """A malformed line, a wrong rate and no valid frame to calibrate from: the same message,
    and no output left behind by a run that fails after its first chunks."""
    src = recordings["plain"]
    cases = {}
    bad = _corrupt(src, tmp_path / "malformed", {})
    lines = (bad / "frames.csv").read_text().splitlines()
    lines[60] += ",1"
    (bad / "frames.csv").write_text("\n".join(lines) + "\n")
    cases["malformed"] = bad
    rate = _corrupt(src, tmp_path / "rate", {})
    meta = json.loads((rate / "meta.json").read_text())
    meta["rate_hz"] = 40.0
    (rate / "meta.json").write_text(json.dumps(meta))
    cases["rate"] = rate
    for name, rec in cases.items():
        with pytest.raises(RecordingError) as whole:
            read_recording(rec)
        with pytest.raises(RecordingError) as chunked:
            list(FrameChunks(rec, rows=7))
        assert str(chunked.value) == str(whole.value), name
        out = tmp_path / f"{name}.csv"
        argv = ["reprocess", str(rec), "--estimator", "ekf", "--out", str(out), "--quiet"]
        assert main(argv + ["--chunk-frames", CHUNK]) == 2
        assert not out.exists() and list(tmp_path.glob(f".{name}.csv.*")) == []


def test_existing_output_needs_force_and_stays_on_failure(recordings, tmp_path):
    src = recordings["plain"]
    out = tmp_path / "est.csv"
    out.write_text("old\n")
    argv = ["reprocess", str(src), "--estimator", "closed-form", "--out", str(out), "--quiet"]
    assert main(argv + ["--chunk-frames", CHUNK]) == 2
    rate = _corrupt(src, tmp_path / "rate", {})
    meta = json.loads((rate / "meta.json").read_text())
    meta["rate_hz"] = 40.0
    (rate / "meta.json").write_text(json.dumps(meta))
    argv[1] = str(rate)
    assert main(argv + ["--chunk-frames", CHUNK, "--force"]) == 2
    assert out.read_text() == "old\n"


def test_batch_smoother_reads_the_recording_whole(recordings, tmp_path):
    rec_dir = recordings["plain"]
    rec = read_recording(rec_dir)
    whole = tmp_path / "whole.csv"
    atomic_to_csv(make_estimator("smoother", batch=True).run(rec), whole, index=False)
    chunked = _chunked(rec_dir, "smoother", tmp_path / "chunked.csv", "--param", "batch=1")
    assert chunked == whole.read_bytes()


def test_resume_refuses_a_new_calibration_and_the_batch_smoother(recordings):
    rec = read_recording(recordings["plain"])
    cal = calibrate(rec)
    est = make_estimator("closed-form")
    est.reset(cal)
    with pytest.raises(ValueError, match="last reset"):
        est.run(rec, cal, resume=True)
    batch = make_estimator("smoother", batch=True)
    batch.reset(cal)
    assert not batch.resumable
    with pytest.raises(ValueError, match="in pieces"):
        batch.run(rec, resume=True)


@pytest.mark.parametrize("frames", [2, 3, 200, 201])
def test_median_interval_from_counts(recordings, frames):
    """The rate check's median from counted intervals is np.median's float, jitter and
    repeated intervals, odd and even counts, chunk after chunk."""
    rng = np.random.default_rng(17)
    steps = np.where(rng.random(frames) < 0.5, 0.05, rng.uniform(0.03, 0.07, frames))
    t = np.cumsum(np.round(steps, 3))
    chunks = FrameChunks(recordings["plain"])
    for part in np.array_split(t, 7):
        chunks._count_intervals(part)
    if frames >= 3:
        assert chunks._median_interval() == float(np.median(np.diff(t)))
    assert chunks._valid == frames
