"""Fault injection on files: nothing is overwritten, damaged input is one line naming it.

Every case goes through ``pcc``'s ``main`` in-process (one through a real subprocess) on real
files: existing outputs, outputs that are inputs, corrupted and truncated bags written with
rosbags, malformed Motive exports, absurd cells, wrong encodings and wrong meta.json types.
Each asserts the exit status and that stderr is one line naming the file (row, column, topic).
"""

from __future__ import annotations

import hashlib
import json
import random
import shutil
import struct
import subprocess
import sys
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pcc_estimation.cli import _unique_labels, main
from pcc_estimation.output import OutputError, atomic_to_csv, check_output
from pcc_estimation.recording import read_recording, write_recording
from pcc_estimation.simulate import SCENARIOS, simulate, simulate_recording

from .test_mocap import _write_motive
from .test_rosbag import Stream, _on_grid, _random_quats, _write_bag


def _pcc(argv: list[str], capsys) -> tuple[int, list[str], str]:
    """Exit status, stderr lines and stdout of ``pcc argv``."""
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, err.strip().splitlines(), out


def _one_line(err: list[str], *needles: str) -> str:
    assert len(err) == 1, err
    assert err[0].startswith("pcc: error: "), err
    for needle in needles:
        assert needle in err[0], (needle, err[0])
    return err[0]


def _digest(path: Path) -> dict[str, str]:
    """Content of every file under ``path`` (or of the file), to show nothing changed."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """A small simulated recording (2 segments, 6 s at 20 Hz) with motion capture."""
    meta, frames = simulate(replace(SCENARIOS["seed-static"], duration=6.0, hold=2.0))
    return write_recording(tmp_path_factory.mktemp("src") / "rec", meta, frames)


@pytest.fixture
def rec(source, tmp_path) -> Path:
    """A private copy of :func:`source`."""
    return Path(shutil.copytree(source, tmp_path / "rec"))


# --------------------------------------------------------------------------------------------
# nothing is overwritten
# --------------------------------------------------------------------------------------------
def _writing_verbs(rec: Path, tmp: Path) -> dict[str, tuple[list[str], Path]]:
    """Every writing verb with an existing, non-empty target: argv and the target."""
    folder = tmp / "taken"
    folder.mkdir()
    (folder / "results.csv").write_text("precious\n")
    file = tmp / "taken.csv"
    file.write_text("precious\n")
    meta_file = tmp / "cal" / "meta.json"
    meta_file.parent.mkdir()
    meta_file.write_text("{}\n")
    est = tmp / "est.csv"
    return {
        "simulate": (["simulate", "--out", folder, "--duration", "6", "--hold", "2"], folder),
        "reprocess": (["reprocess", rec, "--estimator", "baseline", "--out", file], file),
        "evaluate": (["evaluate", rec, est, "--figures", folder], folder),
        "compare": (["compare", rec, "--estimators", "baseline", "--out", folder], folder),
        "calibrate": (["calibrate", rec, "--write-meta", meta_file.parent], meta_file),
        "import-mocap": (
            ["import-mocap", tmp / "take.csv", "--recording", rec, "--map", "seg2=Tip"]
            + ["--offset", "0", "--out", folder],
            folder,
        ),
        "import rosbag": (
            ["import", "rosbag", tmp / "run.bag", "--imu", "/imu", "--lengths", "0.3"]
            + ["--rate", "20", "--straight-until", "1", "--out", folder],
            folder,
        ),
        "live": (["live", "--sim", "--duration", "1", "--record", folder], folder),
        "control": (["control", "--sim", "--target", "10", "0", "--record", folder], folder),
    }


def test_every_writing_verb_refuses_an_existing_output(rec, tmp_path, capsys):
    """Refused before any work (live and control start no device): one line, nothing changed."""
    assert (
        _pcc(["reprocess", rec, "--estimator", "baseline", "--out", tmp_path / "est.csv"], capsys)[
            0
        ]
        == 0
    )
    for verb, (argv, target) in _writing_verbs(rec, tmp_path).items():
        before = _digest(target)
        rc, err, _ = _pcc(argv, capsys)
        assert rc == 2, verb
        _one_line(err, str(target), "--force")
        assert _digest(target) == before, verb


def test_force_replaces_and_keeps_other_files(rec, tmp_path, capsys):
    out = tmp_path / "sim"
    argv = ["simulate", "--out", out, "--duration", "6", "--hold", "2", "--seed", "4"]
    assert _pcc(argv, capsys)[0] == 0
    (out / "notes.txt").write_text("mine\n")
    first = _digest(out / "frames.csv")
    argv[-1] = "5"
    rc, err, _ = _pcc(argv, capsys)
    assert rc == 2 and _digest(out / "frames.csv") == first
    assert _pcc([*argv, "--force"], capsys)[0] == 0
    assert _digest(out / "frames.csv") != first  # seed 5 now
    assert (out / "notes.txt").read_text() == "mine\n"
    assert read_recording(out).meta.extra["simulation"]["scenario"]["seed"] == 5
    est = tmp_path / "est.csv"
    reprocess = ["reprocess", rec, "--estimator", "baseline", "--out", est]
    assert _pcc(reprocess, capsys)[0] == 0
    assert _pcc(reprocess, capsys)[0] == 2
    assert _pcc([*reprocess, "--force"], capsys)[0] == 0


def test_streamed_files_start_anew_with_force(tmp_path):
    """The check never deletes: with --force the recorder replaces the streamed files when the
    new recording starts; other files in the folder stay."""
    from pcc_estimation.recorder import Recorder
    from pcc_estimation.recording import CalibrationSpec, Meta, RobotSpec, SegmentSpec

    folder = tmp_path / "live"
    folder.mkdir()
    for name in ("frames.csv", "estimates.csv", "meta.json", "notes.txt"):
        (folder / name).write_text("old\n")
    with pytest.raises(OutputError, match="not empty"):
        check_output(folder, force=False)
    check_output(folder, force=True)
    assert (folder / "frames.csv").read_text() == "old\n"
    meta = Meta(20.0, RobotSpec((SegmentSpec(0.3),)), CalibrationSpec(straight_until=1.0))
    columns = ["t", "imu1_qw", "imu1_qx", "imu1_qy", "imu1_qz"]
    with pytest.raises(FileExistsError):
        Recorder(folder, meta, columns)
    Recorder(folder, meta, columns, replace=True).close()
    assert (folder / "frames.csv").read_text().splitlines() == [",".join(columns)]
    assert (folder / "notes.txt").read_text() == "old\n"


def test_refusal_through_a_real_process(rec):
    proc = subprocess.run(
        [sys.executable, "-m", "pcc_estimation.cli", "simulate", "--out", str(rec)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"pcc: error: {rec}: exists and is not empty; choose a new folder or pass --force"
    ]


def test_an_output_is_never_its_own_input(rec, tmp_path, capsys):
    csv = tmp_path / "take.csv"
    _write_motive(csv, read_recording(rec), offset=0.0)
    link = tmp_path / "link"
    link.symlink_to(rec, target_is_directory=True)
    before = _digest(rec)
    mocap = ["import-mocap", csv, "--recording", rec, "--map", "seg2=Tip", "--offset", "0"]
    bag = tmp_path / "bag"
    cases = [
        [*mocap, "--out", rec],
        [*mocap, "--out", link],  # the same folder by another name
        ["calibrate", rec, "--write-meta", rec],
        ["reprocess", rec, "--estimator", "baseline", "--out", rec / "frames.csv"],
        ["import", "rosbag", bag, "--imu", "/imu", "--out", bag],
    ]
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("x\n")
    for argv in cases:
        rc, err, _ = _pcc([*argv, "--force"], capsys)
        assert rc == 2, argv
        _one_line(err, "is an input of this command", "--force cannot allow this")
    assert _digest(rec) == before


def test_compare_gives_same_named_recordings_distinct_outputs(source, tmp_path, capsys):
    a = shutil.copytree(source, tmp_path / "a" / "rec")
    b = shutil.copytree(source, tmp_path / "b" / "rec")
    out = tmp_path / "cmp"
    rc, _, _ = _pcc(["compare", a, b, "--estimators", "baseline", "--out", out, "--quiet"], capsys)
    assert rc == 0
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary["recording"]) == ["a-rec", "b-rec"]
    assert (out / "a-rec.baseline.csv").exists() and (out / "b-rec.baseline.csv").exists()
    labels = _unique_labels([a, b, a, tmp_path / "x" / "a" / "rec", tmp_path / "c" / "rec"])
    top = f"{tmp_path.name}-a-rec"  # a/rec and x/a/rec differ one level further up
    assert labels == [top, "b-rec", f"{top}-2", "x-a-rec", "c-rec"]


def test_a_failed_write_leaves_the_old_files(rec, tmp_path):
    class Boom:
        def __str__(self) -> str:
            raise RuntimeError("disk full")

    before = _digest(rec)
    recording = read_recording(rec)
    frames = recording.frames.astype(object)
    frames.iloc[len(frames) // 2, 0] = Boom()  # fails half-way through frames.csv
    with pytest.raises(RuntimeError, match="disk full"):
        write_recording(rec, recording.meta, frames, force=True)
    assert _digest(rec) == before
    assert sorted(p.name for p in rec.iterdir()) == ["frames.csv", "meta.json"]  # no temp left
    est = tmp_path / "est.csv"
    est.write_text("old\n")
    with pytest.raises(RuntimeError, match="disk full"):
        atomic_to_csv(frames, est, index=False)
    assert est.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == [
        "est.csv",
        "rec",
    ]


# --------------------------------------------------------------------------------------------
# damaged bags
# --------------------------------------------------------------------------------------------
BAG_KINDS = ["ros1", "ros2-sqlite3", "ros2-mcap"]
BAG_MESSAGES = 200


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    """One IMU topic of 200 messages, in each kind of bag."""
    rng = np.random.default_rng(12)
    stamps, recv = _on_grid(rng, range(BAG_MESSAGES))
    streams = {
        "/imu": Stream("sensor_msgs/msg/Imu", stamps, recv, _random_quats(rng, BAG_MESSAGES))
    }
    base = tmp_path_factory.mktemp("bags")
    return {kind: _write_bag(base / kind, kind, streams) for kind in BAG_KINDS}


def _damaged_copy(bag: Path, tmp: Path, damage) -> tuple[Path, Path]:
    """A copy of the bag (file or ROS 2 folder) with its data file damaged."""
    if bag.is_dir():
        copy = Path(shutil.copytree(bag, tmp / bag.name))
        data = next(p for p in copy.iterdir() if p.suffix in (".db3", ".mcap"))
    else:
        copy = data = Path(shutil.copy(bag, tmp / bag.name))
    data.write_bytes(damage(bytearray(data.read_bytes())))
    return copy, data


def _corrupt(start: float, count: int, seed: int):
    def damage(b: bytearray) -> bytes:
        r = random.Random(seed)
        m = int(start * (len(b) - count))
        b[m : m + count] = bytes(r.randrange(256) for _ in range(count))
        return bytes(b)

    return damage


def _truncate(fraction: float):
    return lambda b: bytes(b[: int(fraction * len(b))])


def _import(bag: Path, out: Path, capsys) -> tuple[int, list[str], str]:
    argv = ["import", "rosbag", bag, "--imu", "/imu", "--lengths", "0.3", "--rate", "20"]
    return _pcc([*argv, "--straight-until", "1", "--out", out], capsys)


@pytest.mark.parametrize("kind", BAG_KINDS)
@pytest.mark.parametrize(
    "damage",
    [_corrupt(0.5, 200, 0), _truncate(0.5)],
    ids=["200-bytes-in-the-middle", "truncated-to-half"],
)
def test_a_damaged_bag_is_an_error_naming_it(bags, kind, damage, tmp_path, capsys):
    bag, _ = _damaged_copy(bags[kind], tmp_path, damage)
    rc, err, _ = _import(bag, tmp_path / "out", capsys)
    assert rc == 2
    _one_line(err, str(bag))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", BAG_KINDS)
def test_a_damaged_bag_never_imports_part_of_itself(bags, kind, tmp_path, capsys):
    """Whatever the damage: one line naming the bag, or every message (a payload byte changed
    without a checksum to tell is not detectable)."""
    r = random.Random(kind)
    failed = 0
    for k in range(12):
        damage = (
            _truncate(r.uniform(0.05, 0.98))
            if k % 3 == 0
            else _corrupt(r.random(), r.choice([1, 200]), r.randrange(1 << 30))
        )
        work = tmp_path / str(k)
        work.mkdir()
        bag, _ = _damaged_copy(bags[kind], work, damage)
        rc, err, out = _import(bag, work / "out", capsys)
        if rc == 0:
            assert f": {BAG_MESSAGES} frames at 20 Hz" in out.splitlines()[0], (k, out)
        else:
            failed += 1
            assert rc == 2, (k, err)
            assert len(err) == 1 and err[0].startswith("pcc: error: "), (k, err)
            assert str(bag) in err[0] or "/imu message" in err[0], (k, err)
    assert failed >= 4  # every truncation at least


def test_the_mcap_counts_are_checked_against_its_summary(bags, tmp_path):
    """An MCAP hit in a record's header loses the rest of its chunk silently inside rosbags:
    the count in the file's summary tells."""
    from pcc_estimation import rosbag as rb

    bag, data = _damaged_copy(bags["ros2-mcap"], tmp_path, _corrupt(0.5, 200, 0))
    specs = rb.parse_imu_specs(["/imu"])
    with pytest.raises(rb.RosbagError, match=rf"^{bag}: damaged or truncated bag: topic /imu has"):
        rb.read_tracks([bag], specs)
    assert data.exists()


def _mcap_with_checksums(b: bytearray) -> list[tuple[int, int]]:
    """Write each chunk's CRC into an (uncompressed) MCAP, as the ROS 2 recorder's plugin does
    and rosbags' writer does not; returns each chunk's data range."""
    pos, chunks = 8, []  # after the magic
    while pos < len(b) - 8:
        op = b[pos]
        (size,) = struct.unpack_from("<Q", b, pos + 1)
        body = pos + 9
        if op == 0x06:  # chunk: start, end, uncompressed size, crc, compression, records
            assert struct.unpack_from("<I", b, body + 28) == (0,)  # no compression
            (length,) = struct.unpack_from("<Q", b, body + 32)
            start = body + 40
            struct.pack_into("<I", b, body + 24, zlib.crc32(b[start : start + length]))
            chunks.append((start, start + length))
        pos = body + size
    return chunks


def test_a_flipped_byte_in_a_checksummed_mcap_is_an_error(bags, tmp_path, capsys):
    def checksummed(b: bytearray) -> bytes:
        _mcap_with_checksums(b)
        return bytes(b)

    def damaged(b: bytearray) -> bytes:
        (start, end), *_ = _mcap_with_checksums(b)
        b[(start + end) // 2] ^= 0xFF  # in a message's payload: only the checksum can tell
        return bytes(b)

    good, _ = _damaged_copy(bags["ros2-mcap"], tmp_path / "good", checksummed)
    assert _import(good, tmp_path / "out1", capsys)[0] == 0  # the checksums themselves are right
    bag, _ = _damaged_copy(bags["ros2-mcap"], tmp_path, damaged)
    rc, err, _ = _import(bag, tmp_path / "out", capsys)
    assert rc == 2
    _one_line(err, f"{bag}: damaged bag", "Chunk checksum mismatch")


# --------------------------------------------------------------------------------------------
# motion capture
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mocap_rec(tmp_path_factory) -> tuple[Path, Path]:
    """A recording without mc_ columns and a Motive export of its tip (offset 0.7 s)."""
    sc = replace(SCENARIOS["seed-dynamic"], duration=12.0, rate_hz=20.0, raw=False, noise_deg=0.1)
    r = simulate_recording(sc)
    base = tmp_path_factory.mktemp("mocap")
    folder = write_recording(
        base / "rec", r.meta, r.frames.drop(columns=[c for c in r.frames if c.startswith("mc_")])
    )
    csv = base / "take.csv"
    _write_motive(csv, r, offset=0.7)
    return folder, csv


def _shift_time(lines: list[str], by: float) -> list[str]:
    out = lines[:7]
    for row in lines[7:]:
        cells = row.split(",")
        out.append(",".join([cells[0], f"{float(cells[1]) + by:.6f}", *cells[2:]]))
    return out


def _header(lines: list[str], i: int, cells: str) -> list[str]:
    return lines[:i] + [cells] + lines[i + 1 :]


MOTIVE_CASES = {
    # name: (edit of the export's lines, --map, extra options, what the one line must say)
    "name-row-short": (lambda ls: _header(ls, 3, ",Name,Tip"), "seg2=Tip", (), "without a name"),
    "category-row-short": (
        lambda ls: _header(ls, 5, ",,Rotation"),
        "seg2=Tip",
        (),
        "lacks quaternion rotation or position",
    ),
    "markers-only": (
        lambda ls: ls[:2] + [x.replace("Rigid Body", "Marker") for x in ls[2:7]] + ls[7:],
        "seg2=Tip",
        (),
        "no rigid body in the export, only 1 Marker ('Tip')",
    ),
    "no-data-rows": (lambda ls: ls[:7], "seg2=Tip", (), "no data rows"),
    "all-blank": (
        lambda ls: ls[:7] + [",".join(x.split(",")[:2] + [""] * 7) for x in ls[7:]],
        "seg2=Tip",
        ("--offset", "0.7"),
        "covers none of the 241 frames",
    ),
    "disjoint-times": (
        lambda ls: _shift_time(ls, 1000.0),
        "seg2=Tip",
        ("--offset", "0.7"),
        "covers none of the 241 frames",
    ),
    "disjoint-times-offset-search": (
        lambda ls: _shift_time(ls, 1000.0),
        "seg2=Tip",
        (),
        "cannot estimate the time offset",
    ),
    "unknown-body-name": (lambda ls: ls, "seg2=Nope", (), "no rigid body 'Nope'"),
    "no-such-segment": (
        lambda ls: ls,
        "seg9=Tip",
        (),
        "--map seg9=Tip: body seg9: the robot has 2",
    ),
    "not-a-body": (
        lambda ls: ls,
        "../../x=Tip",
        ("--offset", "0"),
        "--map ../../x=Tip: the body must be",
    ),
}


@pytest.mark.parametrize("case", list(MOTIVE_CASES))
def test_bad_motion_capture_is_one_line(mocap_rec, case, tmp_path, capsys):
    folder, good = mocap_rec
    edit, mapping, extra, says = MOTIVE_CASES[case]
    csv = tmp_path / "take.csv"
    csv.write_text("\n".join(edit(good.read_text().splitlines())) + "\n")
    out = tmp_path / "out"
    argv = ["import-mocap", csv, "--recording", folder, "--map", mapping, *extra, "--out", out]
    rc, err, _ = _pcc(argv, capsys)
    assert rc == 2
    line = _one_line(err, says)
    if "--map" not in says:
        assert str(csv) in line
    assert not out.exists()


def test_partial_motion_capture_is_counted(mocap_rec, tmp_path, capsys):
    folder, good = mocap_rec
    lines = good.read_text().splitlines()
    csv = tmp_path / "take.csv"
    csv.write_text("\n".join(lines[: 7 + 120 * 6]) + "\n")  # the first 6 s of Motive time
    argv = ["import-mocap", csv, "--recording", folder, "--map", "seg2=Tip", "--offset", "0.7"]
    rc, _, out = _pcc([*argv, "--out", tmp_path / "out"], capsys)
    assert rc == 0
    covered = read_recording(tmp_path / "out").frames["mc_seg2_x"].notna().sum()
    assert 100 < covered < 241
    assert f"frames covered: seg2 {covered} of 241" in out


# --------------------------------------------------------------------------------------------
# frames.csv and meta.json
# --------------------------------------------------------------------------------------------
def _set_cell(rec: Path, row: int, column: str, text: str) -> None:
    df = pd.read_csv(rec / "frames.csv", dtype=str, keep_default_na=False)
    df.loc[row - 1, column] = text
    df.to_csv(rec / "frames.csv", index=False)


@pytest.mark.parametrize("column", ["imu1_qx", "t", "imu2_qw", "mc_seg1_x"])
def test_an_absurd_cell_is_bad_input_by_row_and_column(rec, column, tmp_path, capsys):
    _set_cell(rec, 51, column, "1e308")
    est = tmp_path / "est.csv"
    argv = ["reprocess", rec, "--estimator", "closed-form", "--out", est, "--quiet"]
    rc, err, _ = _pcc(argv, capsys)
    assert rc == 2
    # an IMU report is judged whole, as the live loop judges it (recording.quaternion_faults)
    what = "absurd quaternion (norm > 1e6)" if column.startswith("imu") else "absurd value 1e+308"
    _one_line(err, f"{rec / 'frames.csv'}: row 51 (line 52), column {column}: {what}")
    rc, err, _ = _pcc([*argv, "--skip-bad"], capsys)
    assert rc == 0
    assert len(err) == 1 and err[0].startswith(f"pcc: skipped 1 bad row(s) of 121 in {rec}")
    df = pd.read_csv(est)
    assert df.loc[50, ["seg1_dx", "seg2_dx"]].isna().all()
    assert np.isfinite(df.drop(index=50)[["seg1_dx", "seg2_dx"]]).all().all()  # no NaN spread


def test_text_columns_are_carried_through(rec, tmp_path, capsys):
    df = pd.read_csv(rec / "frames.csv", dtype=str, keep_default_na=False)
    notes = [f"pose {k}, arm {'up' if k % 2 else 'down'}" for k in range(len(df))]
    df.insert(3, "operator_note", notes)
    df.to_csv(rec / "frames.csv", index=False)
    assert read_recording(rec).frames["operator_note"].tolist() == notes
    csv = tmp_path / "take.csv"
    _write_motive(csv, read_recording(rec), offset=0.0)
    out = tmp_path / "out"
    argv = ["import-mocap", csv, "--recording", rec, "--map", "seg2=Tip", "--offset", "0"]
    assert _pcc([*argv, "--out", out], capsys)[0] == 0
    again = pd.read_csv(out / "frames.csv", dtype=str, keep_default_na=False)
    assert again["operator_note"].tolist() == notes


@pytest.mark.parametrize(
    ("name", "content", "says"),
    [
        ("frames.csv", "utf-16", "not UTF-8 text (byte 0xff at offset 0 (UTF-16?"),
        ("frames.csv", "binary", "frames.csv: "),
        ("meta.json", "utf-16", "not UTF-8 text (byte 0xff at offset 0 (UTF-16?"),
        ("meta.json", "binary", "meta.json: "),
    ],
)
def test_wrong_encodings_name_the_file(rec, name, content, says, tmp_path, capsys):
    path = rec / name
    if content == "utf-16":
        path.write_bytes(path.read_text().encode("utf-16"))
    else:
        path.write_bytes(bytes(np.random.default_rng(3).integers(0, 256, 4000, dtype=np.uint8)))
    rc, err, _ = _pcc(["calibrate", rec], capsys)
    assert rc == 2
    _one_line(err, f"{path}: ", says)


META_CASES = [
    # (where, key, value, what the one line says)
    ((), "name", ["arm"], "name must be a string"),
    ((), "rate_hz", "20", "rate_hz must be a finite number, got '20'"),
    ((), "rate_hz", 10**400, "rate_hz must be a finite number"),
    ((), "rate_hz", 1e300, "rate_hz = 1e+300 is absurd"),
    ((), "robot", [], "missing object robot"),
    ((), "units", "m", "units must be an object of strings"),
    ((), "calibration", [1], "missing calibration.straight_until"),
    (("robot",), "segments", {"length": 1}, "robot.segments must be a non-empty list"),
    (("robot",), "base_orientation_wxyz", [[1], 0, 0, 0], "base_orientation_wxyz must be a finite"),
    (("robot", "segments", 0), "length", True, "robot.segments[0].length must be a finite number"),
    (("robot", "segments", 0), "imu_s", None, "robot.segments[0].imu_s must be a finite number"),
    (("robot", "segments", 0), "imu_mount_wxyz", "1000", "imu_mount_wxyz must be a list of 4"),
    (("robot", "segments", 0), "tendons", 5, "robot.segments[0].tendons must be a list"),
    (("robot", "segments", 0), "tendons", [{"column": 3}], "must be an object with a column name"),
    (
        ("robot", "segments", 1),
        "tendons",
        [{"column": "x", "angle_deg": 0, "radius": 0.03, "from_segment": "1"}],
        "from_segment must be an integer in 1..2",
    ),
    (
        ("robot", "segments", 1),
        "tendons",
        [{"column": "x", "angle_deg": 0, "radius": 0.03, "from_segment": 3}],
        "from_segment must be an integer in 1..2, got 3",
    ),
    (
        ("robot", "segments", 0),
        "tendons",
        [{"column": "x", "angle_deg": 0, "radius": -0.01}],
        "radius must be >= 0 (0: a length sensor)",
    ),
    (
        ("robot", "segments", 0),
        "tendons",
        [{"column": "x", "angle_deg": 0, "radius": 0.03, "gain": 0}],
        "gain must be positive",
    ),
    (
        ("robot", "segments", 0),
        "tendons",
        [{"column": "x", "angle_deg": 0, "radius": 0.03, "gain": "2"}],
        "gain must be a finite number",
    ),
    (("calibration",), "straight_until", "1", "straight_until must be a finite number"),
    (("calibration",), "bends", 5, "calibration.bends must be a list"),
    (("calibration",), "bends", [3], "calibration.bends[0] must be an object"),
    (("calibration",), "bends", [{"from": 1, "to": "2", "plane_deg": 0}], "bends[0].to must be"),
    (("calibration",), "mocap_until", [1], "calibration.mocap_until must be a finite number"),
]


@pytest.mark.parametrize(("where", "key", "value", "says"), META_CASES)
def test_meta_values_of_the_wrong_type_are_one_line(rec, where, key, value, says, capsys):
    meta = json.loads((rec / "meta.json").read_text())
    node = meta
    for k in where:
        node = node[k]
    node[key] = value
    (rec / "meta.json").write_text(json.dumps(meta))
    rc, err, _ = _pcc(["reprocess", rec, "--estimator", "baseline", "--out", rec / "e.csv"], capsys)
    assert rc == 2
    _one_line(err, f"{rec / 'meta.json'}: ", says)


@pytest.mark.parametrize("method", ["bends", "mocap"])
def test_a_calibration_the_meta_lacks_names_meta_json(rec, method, capsys):
    meta = json.loads((rec / "meta.json").read_text())
    meta["calibration"].update(bends=[], mocap_until=None)
    (rec / "meta.json").write_text(json.dumps(meta))
    rc, err, _ = _pcc(["calibrate", rec, "--calibration", method], capsys)
    assert rc == 2
    _one_line(err, f"{rec / 'meta.json'}: declares no calibration.")


def test_force_keeps_the_old_recording_until_the_new_one_starts(tmp_path, capsys):
    """--force replaces a live recording only once the new one starts: a command that fails
    before (a bad parameter, a target out of range) leaves every frame of the old one."""
    rec = tmp_path / "X"
    assert main(["live", "--sim", "--duration", "4", "--record", str(rec), "--quiet"]) == 0
    before = len(read_recording(rec))
    capsys.readouterr()
    assert main(["live", "--sim", "--record", str(rec), "--force", "--param", "bogus=1"]) == 2
    argv = ["control", "--sim", "--record", str(rec), "--force", "--target", "500", "0"]
    assert main(argv) == 2
    assert len(read_recording(rec)) == before
    argv = ["live", "--sim", "--duration", "3", "--record", str(rec), "--force", "--quiet"]
    assert main(argv) == 0
    assert len(read_recording(rec)) < before


@pytest.mark.parametrize("where", ["estimates", "geometry", "msg-def"])
def test_binary_side_files_are_one_line(rec, tmp_path, capsys, where):
    """Binary input in the files beside a recording or a bag is one line naming the file."""
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(bytes(range(256)) * 2)
    bag = tmp_path / "fake.bag"
    bag.write_bytes(b"")
    argv = {
        "estimates": ["evaluate", rec, binary],
        "geometry": ["import", "rosbag", bag, "--out", tmp_path / "o", "--imu", "/i"]
        + ["--geometry", binary],
        "msg-def": ["import", "rosbag", bag, "--out", tmp_path / "o", "--imu", "/a", "--imu"]
        + ["/b", "--lengths", ".3", ".3", "--rate", "100", "--straight-until", "1"]
        + ["--msg-def", f"a/b={binary}"],
    }[where]
    rc, err, _ = _pcc(argv, capsys)
    assert rc == 2
    line = _one_line(err, str(binary))
    assert "not a text" in line or "not UTF-8" in line or "cannot read estimates" in line, line
