"""ROS bag import: bags written here with rosbags (ROS 1, ROS 2 sqlite3 and mcap), a custom message
carrying two IMUs on one topic, exact values on the grid, slerp off it, and one-line errors."""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation, Slerp

from pcc_estimation import rosbag as rb
from pcc_estimation.cli import main
from pcc_estimation.recording import RecordingError, read_recording

from .conftest import TOL_CSV, TOL_IMPORT

KINDS = ["ros1", "ros2-sqlite3", "ros2-mcap"]
RATE = 20.0
STEP = 50_000_000  # ns, one frame at RATE
T0 = 1_712_345_678_900_000_000  # ns, ROS time of the first message
# A custom message: two IMUs on one topic, told apart by sensor_id, the quaternion one level down.
CUSTOM = {
    "pcc_msgs/msg/ImuData": "geometry_msgs/Quaternion orientation\nfloat32 temperature\n",
    "pcc_msgs/msg/ImuSample": "std_msgs/Header header\nuint8 sensor_id\npcc_msgs/ImuData data\n",
}


@dataclass
class Stream:
    """What one topic carries: stamps and receive times (ns) and values as written."""

    msgtype: str
    stamps: np.ndarray  # int64 ns
    recv: np.ndarray  # int64 ns
    q_xyzw: np.ndarray | None = None  # ROS order, any norm and sign
    p: np.ndarray | None = None
    ids: np.ndarray | None = None


def _typestore(kind: str):
    ts = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    for name, text in CUSTOM.items():
        ts.register(get_types_from_msg(text, name))
    return ts


def _message(ts, s: Stream, j: int):
    T = ts.types
    sec, nsec = divmod(int(s.stamps[j]), 1_000_000_000)
    hdr = {"stamp": T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), "frame_id": "world"}
    if "seq" in dict(ts.fielddefs["std_msgs/msg/Header"][1]):
        hdr["seq"] = j
    header = T["std_msgs/msg/Header"](**hdr)
    if s.q_xyzw is not None:
        x, y, z, w = (float(v) for v in s.q_xyzw[j])
        q = T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)
    if s.p is not None:
        px, py, pz = (float(v) for v in s.p[j])
    vec = T["geometry_msgs/msg/Vector3"]
    if s.msgtype == "sensor_msgs/msg/Imu":
        cov = np.zeros(9)
        if s.q_xyzw is not None and not np.any(s.q_xyzw[j]):
            cov[0] = -1.0  # how drivers say "no orientation"
        zero = vec(x=0.0, y=0.0, z=0.0)
        return T[s.msgtype](
            header=header,
            orientation=q,
            orientation_covariance=cov,
            angular_velocity=zero,
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=zero,
            linear_acceleration_covariance=np.zeros(9),
        )
    if s.msgtype == "pcc_msgs/msg/ImuSample":
        data = T["pcc_msgs/msg/ImuData"](orientation=q, temperature=25.0)
        return T[s.msgtype](header=header, sensor_id=int(s.ids[j]), data=data)
    if s.msgtype == "geometry_msgs/msg/PoseStamped":
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=px, y=py, z=pz), orientation=q
        )
        return T[s.msgtype](header=header, pose=pose)
    if s.msgtype == "geometry_msgs/msg/TransformStamped":
        tf = T["geometry_msgs/msg/Transform"](translation=vec(x=px, y=py, z=pz), rotation=q)
        return T[s.msgtype](header=header, child_frame_id="tip", transform=tf)
    if s.msgtype == "geometry_msgs/msg/PointStamped":
        return T[s.msgtype](header=header, point=T["geometry_msgs/msg/Point"](x=px, y=py, z=pz))
    if s.msgtype == "geometry_msgs/msg/Quaternion":
        return q
    raise AssertionError(s.msgtype)


def _write_bag(path: Path, kind: str, streams: dict[str, Stream]) -> Path:
    """Write the streams into a bag, in receive-time order, as a recorder would."""
    ts = _typestore(kind)
    if kind == "ros1":
        path = path.with_suffix(".bag")
        writer, ser = Writer1(path), ts.serialize_ros1
    else:
        plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
        writer, ser = Writer2(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    with writer as w:
        conns = {t: w.add_connection(t, s.msgtype, typestore=ts) for t, s in streams.items()}
        items = [(int(s.recv[j]), t, j) for t, s in streams.items() for j in range(len(s.stamps))]
        for recv, t, j in sorted(items):
            w.write(conns[t], recv, ser(_message(ts, streams[t], j), streams[t].msgtype))
    return path


def _random_quats(rng, m: int) -> np.ndarray:
    """Orientations near identity (so estimators get a sensible robot), ROS order, with random
    sign and norm: the importer must normalise and may flip them."""
    q = Rotation.from_rotvec(rng.normal(scale=0.3, size=(m, 3))).as_quat()
    return q * rng.choice([-1.0, 1.0], size=(m, 1)) * rng.uniform(0.5, 2.0, size=(m, 1))


def _on_grid(rng, frames: range, step: int = STEP) -> tuple[np.ndarray, np.ndarray]:
    stamps = T0 + np.array(list(frames), dtype=np.int64) * step
    return stamps, stamps + rng.integers(1_000_000, 30_000_000, size=len(stamps))


def _scenario(rng) -> dict[str, Stream]:
    """Three IMUs (one sensor_msgs/Imu topic, two on one custom topic), two bodies, a marker,
    all stamped on the 20 Hz grid (mocap base at 40 Hz), with staggered starts and ends."""
    out: dict[str, Stream] = {}
    st, rc = _on_grid(rng, range(0, 61))
    out["/imu_base"] = Stream("sensor_msgs/msg/Imu", st, rc, _random_quats(rng, len(st)))
    # sensor 5 on frames 2..64, sensor 3 on frames 1..62, interleaved on one topic
    s5, r5 = _on_grid(rng, range(2, 65))
    s3, r3 = _on_grid(rng, range(1, 63))
    out["/imus"] = Stream(
        "pcc_msgs/msg/ImuSample",
        np.concatenate([s5, s3]),
        np.concatenate([r5, r3]),
        _random_quats(rng, len(s5) + len(s3)),
        ids=np.array([5] * len(s5) + [3] * len(s3)),
    )
    sb, rbase = _on_grid(rng, range(6, 131), step=STEP // 2)  # 40 Hz from frame 3
    out["/mocap/base"] = Stream(
        "geometry_msgs/msg/PoseStamped", sb, rbase, _random_quats(rng, len(sb)),
        rng.normal(size=(len(sb), 3)),
    )  # fmt: skip
    stp, rtp = _on_grid(rng, range(0, 61))
    out["/mocap/tip"] = Stream(
        "geometry_msgs/msg/TransformStamped", stp, rtp, _random_quats(rng, len(stp)),
        rng.normal(size=(len(stp), 3)),
    )  # fmt: skip
    smk, rmk = _on_grid(rng, range(0, 61))
    out["/marker/tip"] = Stream(
        "geometry_msgs/msg/PointStamped", smk, rmk, p=rng.normal(size=(len(smk), 3))
    )
    sq, rq = _on_grid(rng, range(0, 61))
    out["/bare_quat"] = Stream("geometry_msgs/msg/Quaternion", sq, rq, _random_quats(rng, len(sq)))
    sl, rl = _on_grid(rng, range(400, 420))  # 20 s on: after everything else
    out["/late/pose"] = Stream(
        "geometry_msgs/msg/PoseStamped", sl, rl, _random_quats(rng, len(sl)),
        rng.normal(size=(len(sl), 3)),
    )  # fmt: skip
    return out


IMUS = ["/imu_base", "/imus:data.orientation@sensor_id=5,3"]  # IMU 2 is sensor 5, IMU 3 sensor 3
FIRST, LAST = 3, 60  # the frames every stream has (mocap base starts at 3, IMU 1 ends at 60)


def _specs(imus=IMUS, mocap=("base=/mocap/base", "seg3=/mocap/tip"), markers=("tip=/marker/tip",)):
    return [
        *rb.parse_imu_specs(imus),
        *(rb.parse_named_spec(t, "body") for t in mocap),
        *(rb.parse_named_spec(t, "marker") for t in markers),
    ]


def _meta(n: int = 3):
    return rb.build_meta(None, n, rate_hz=RATE, lengths=[0.25] * n, straight_until=1.0)


def _wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    q = q_xyzw[..., [3, 0, 1, 2]]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _assert_same_rotation(q: np.ndarray, expected: np.ndarray, atol: float) -> None:
    """Row by row, q equals expected or -expected (both describe one rotation)."""
    err = np.minimum(np.abs(q - expected).max(axis=1), np.abs(q + expected).max(axis=1))
    assert err.max() <= atol, f"worst row {int(err.argmax())}: {err.max():.3g}"


def _expected(s: Stream, stamps: np.ndarray, sel=None) -> tuple[np.ndarray, np.ndarray | None]:
    """The written values at the given stamps (which must all be written stamps)."""
    mask = np.ones(len(s.stamps), dtype=bool) if sel is None else sel
    index = {int(t): j for j, t in zip(np.flatnonzero(mask), s.stamps[mask], strict=True)}
    rows = [index[int(t)] for t in stamps]
    q = None if s.q_xyzw is None else _wxyz(s.q_xyzw[rows])
    p = None if s.p is None else s.p[rows]
    return q, p


def _cols(df: pd.DataFrame, prefix: str, axes: str) -> np.ndarray:
    return df[[f"{prefix}{a}" for a in axes]].to_numpy()


# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_on_grid_stamps_are_reproduced_exactly(tmp_path, rng, kind):
    sc = _scenario(rng)
    bag = _write_bag(tmp_path / "run", kind, sc)
    res = rb.import_rosbag([bag], tmp_path / "rec", _meta(), _specs())
    df = res.frames
    grid = T0 + np.arange(FIRST, LAST + 1, dtype=np.int64) * STEP
    assert len(df) == LAST - FIRST + 1
    assert res.t0_ns == grid[0] == res.meta.extra["source"]["t0_ros_ns"]
    np.testing.assert_allclose(df["t"], (grid - res.t0_ns) / 1e9, rtol=0, atol=TOL_IMPORT)
    np.testing.assert_array_equal(df["t"], np.arange(len(df)) / RATE)

    imus = sc["/imus"]
    expect = {
        "imu1": _expected(sc["/imu_base"], grid),
        "imu2": _expected(imus, grid, imus.ids == 5),
        "imu3": _expected(imus, grid, imus.ids == 3),
        "mc_base_": _expected(sc["/mocap/base"], grid),
        "mc_seg3_": _expected(sc["/mocap/tip"], grid),
        "mc_tip_": _expected(sc["/marker/tip"], grid),
    }
    for i in (1, 2, 3):
        _assert_same_rotation(_cols(df, f"imu{i}_q", "wxyz"), expect[f"imu{i}"][0], TOL_IMPORT)
    for body in ("mc_base_", "mc_seg3_"):
        q, p = expect[body]
        _assert_same_rotation(_cols(df, f"{body}q", "wxyz"), q, TOL_IMPORT)
        np.testing.assert_allclose(_cols(df, body, "xyz"), p, rtol=0, atol=TOL_IMPORT)
    np.testing.assert_allclose(
        _cols(df, "mc_tip_", "xyz"), expect["mc_tip_"][1], rtol=0, atol=TOL_IMPORT
    )
    assert "mc_tip_qw" not in df.columns
    assert not df.isna().any().any()

    # what was written loads, with the same values to CSV precision and the source in the meta
    rec = read_recording(tmp_path / "rec")
    assert rec.n == 3 and len(rec) == len(df)
    for i in (1, 2, 3):
        _assert_same_rotation(rec.quat_wxyz[:, i - 1], expect[f"imu{i}"][0], TOL_CSV)
    p, q = rec.mc_pose("seg3")
    np.testing.assert_allclose(p, expect["mc_seg3_"][1], rtol=0, atol=TOL_CSV)
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    src = meta["source"]
    assert src["t0_ros_ns"] == int(grid[0]) and src["t0_ros"] == pytest.approx(grid[0] / 1e9)
    assert src["streams"]["imu2"]["spec"] == "/imus:data.orientation@sensor_id=5"
    assert src["streams"]["imu3"]["type"] == "pcc_msgs/msg/ImuSample"
    assert src["streams"]["seg3"]["field"] == "transform"
    assert src["streams"]["base"]["frame_id"] == "world"


def test_field_found_when_not_named(tmp_path, rng):
    """Each type's only quaternion / pose / point is found without naming it."""
    sc = _scenario(rng)
    bag = _write_bag(tmp_path / "run", "ros2-mcap", sc)
    specs = _specs(imus=["/imu_base", "/imus@sensor_id=5,3"], markers=("tip=/mocap/base",))
    tracks, _ = rb.read_tracks([bag], specs)
    fields = {tr.spec.name: tr.field for tr in tracks}
    assert fields == {
        "imu1": "orientation",
        "imu2": "data.orientation",
        "imu3": "data.orientation",
        "base": "pose",
        "seg3": "transform",
        "tip": "pose.position",
    }


def test_off_grid_stamps_are_slerped_like_scipy(tmp_path, rng):
    m = 90
    stamps = np.sort(T0 + rng.choice(3_000_000_000, size=m, replace=False).astype(np.int64))
    q_imu = _random_quats(rng, m)
    sb = np.sort(T0 + rng.choice(3_000_000_000, size=m, replace=False).astype(np.int64))
    q_b, p_b = _random_quats(rng, m), rng.normal(size=(m, 3))
    streams = {
        "/imu_base": Stream("sensor_msgs/msg/Imu", stamps, stamps + 1000, q_imu),
        "/mocap/base": Stream("geometry_msgs/msg/PoseStamped", sb, sb + 1000, q_b, p_b),
    }
    bag = _write_bag(tmp_path / "run", "ros2-sqlite3", streams)
    specs = _specs(imus=["/imu_base"], mocap=("base=/mocap/base",), markers=())
    res = rb.import_rosbag([bag], tmp_path / "rec", _meta(1), specs)
    t0 = max(stamps[0], sb[0])
    assert res.t0_ns == t0
    end = min(stamps[-1], sb[-1])
    assert len(res.frames) == (end - t0) * RATE // 1_000_000_000 + 1
    t = res.frames["t"].to_numpy()
    for st, q, prefix in ((stamps, q_imu, "imu1_q"), (sb, q_b, "mc_base_q")):
        ts = (st - t0) / 1e9
        expected = Slerp(ts, Rotation.from_quat(q))(t).as_quat(scalar_first=True)
        _assert_same_rotation(_cols(res.frames, prefix, "wxyz"), expected, TOL_IMPORT)
    expected_p = np.column_stack([np.interp(t, (sb - t0) / 1e9, p_b[:, a]) for a in range(3)])
    np.testing.assert_allclose(
        _cols(res.frames, "mc_base_", "xyz"), expected_p, rtol=0, atol=TOL_IMPORT
    )
    read_recording(tmp_path / "rec")


def test_gaps_longer_than_max_gap_are_blank(tmp_path, rng):
    st, rc = _on_grid(rng, [*range(0, 20), *range(40, 60)])  # a 1.05 s gap between 19 and 40
    imu = Stream("sensor_msgs/msg/Imu", st, rc, _random_quats(rng, 40))
    bag = _write_bag(tmp_path / "run", "ros1", {"/imu_base": imu})
    specs = _specs(imus=["/imu_base"], mocap=(), markers=())
    gap = rb.import_rosbag([bag], tmp_path / "a", _meta(1), specs, max_gap=0.5)
    blank = gap.frames["imu1_qw"].isna().to_numpy()
    np.testing.assert_array_equal(np.flatnonzero(blank), np.arange(20, 40))
    assert gap.blank == {"imu1": 20}
    bridged = rb.import_rosbag([bag], tmp_path / "b", _meta(1), specs, max_gap=None)
    assert not bridged.frames.isna().any().any()


def test_receive_time_and_headerless_messages(tmp_path, rng):
    sc = _scenario(rng)
    bag = _write_bag(tmp_path / "run", "ros1", sc)
    specs = _specs(imus=["/imu_base", "/bare_quat"], mocap=(), markers=())
    tracks, notes = rb.read_tracks([bag], specs)
    assert [tr.stamp for tr in tracks] == ["header", "receive"]
    np.testing.assert_array_equal(tracks[0].stamp_ns, sc["/imu_base"].stamps)
    np.testing.assert_array_equal(tracks[1].stamp_ns, np.sort(sc["/bare_quat"].recv))
    assert any("/bare_quat: geometry_msgs/msg/Quaternion has no header.stamp" in n for n in notes)
    tracks, _ = rb.read_tracks([bag], specs, stamp="receive")
    np.testing.assert_array_equal(tracks[0].stamp_ns, np.sort(sc["/imu_base"].recv))


@pytest.mark.parametrize("value", ["zero", "nan", "1e308"])
def test_bad_quaternion_is_one_line_or_skipped(tmp_path, rng, value):
    sc = _scenario(rng)
    j = 17  # frame 17 of IMU 1: on the grid, inside the common range
    bad = {"zero": [0.0, 0.0, 0.0, 0.0], "nan": [np.nan, 0, 0, 1], "1e308": [1e308, 0, 0, 1]}
    sc["/imu_base"].q_xyzw[j] = bad[value]
    bag = _write_bag(tmp_path / "run", "ros2-mcap", sc)
    stamp = int(sc["/imu_base"].stamps[j])
    sec, nsec = divmod(stamp, 1_000_000_000)
    with pytest.raises(rb.RosbagError) as e:
        rb.import_rosbag([bag], tmp_path / "rec", _meta(), _specs())
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"/imu_base message {j + 1} at {sec}.{nsec:09d} s: ")
    assert ("zero quaternion" if value == "zero" else "non-finite or absurd quaternion") in msg
    assert ("orientation_covariance[0] = -1" in msg) == (value == "zero")
    assert msg.endswith("--skip-bad skips such messages")
    assert not (tmp_path / "rec").exists()

    res = rb.import_rosbag([bag], tmp_path / "rec", _meta(), _specs(), skip_bad=True)
    assert len(res.tracks[0].invalid) == 1 and res.blank["imu1"] == 1
    row = j - FIRST
    blank = res.frames["imu1_qw"].isna().to_numpy()
    np.testing.assert_array_equal(np.flatnonzero(blank), [row])  # its neighbours stay exact
    grid = T0 + np.arange(FIRST, LAST + 1, dtype=np.int64) * STEP
    keep = ~blank
    q_exp, _ = _expected(sc["/imu_base"], grid[keep])
    _assert_same_rotation(_cols(res.frames, "imu1_q", "wxyz")[keep], q_exp, TOL_IMPORT)
    with pytest.raises(RecordingError, match=rf"row {row + 1} .*column imu1_qw"):
        read_recording(tmp_path / "rec")
    assert len(read_recording(tmp_path / "rec", skip_bad=True).bad_rows) == 1


@pytest.mark.parametrize(
    ("imus", "mocap", "markers", "pattern"),
    [
        (
            ["/nope"],
            (),
            (),
            r"^IMU 1 \(/nope\): no topic /nope in the bag; it has /bare_quat "
            r"\(geometry_msgs/msg/Quaternion, 61\), .*/imu_base \(sensor_msgs/msg/Imu, 61\)",
        ),
        (
            ["/imus:data.orientaton@sensor_id=5,3"],
            (),
            (),
            r"field 'data.orientaton' not found in pcc_msgs/msg/ImuSample: pcc_msgs/msg/ImuData "
            r"\(data\) has no field 'orientaton'; its fields are orientation "
            r"\(geometry_msgs/msg/Quaternion\), temperature \(float32\)$",
        ),
        (
            ["/imus@sensor=5,3"],
            (),
            (),
            r"pcc_msgs/msg/ImuSample has no field 'sensor'; its fields are header "
            r"\(std_msgs/msg/Header\), sensor_id \(uint8\), data \(pcc_msgs/msg/ImuData\)$",
        ),
        (
            ["/imus:data.temperature@sensor_id=5,3"],
            (),
            (),
            r"field 'data.temperature' of pcc_msgs/msg/ImuSample is float32, not a quaternion",
        ),
        (
            ["/imus@sensor_id=5"],
            (),
            (),
            r"^/imus message \d+ at \d+\.\d{9} s: sensor_id 3 is not mapped \(mapped: 5 -> imu1\)",
        ),
        (
            ["/imus@sensor_id=5,x"],
            (),
            (),
            r"IMU 2 \(/imus, sensor_id=x\): 'x' is not a value of sensor_id \(uint8\)",
        ),
        (
            ["/imu_base"],
            (),
            ("acc=/imu_base",),
            r"sensor_msgs/msg/Imu has 2 fields holding a point \(x, y, z\) \(angular_velocity, "
            r"linear_acceleration\): name one as /imu_base:FIELD",
        ),
        (
            ["/imu_base"],
            ("base=/late/pose",),
            (),
            r"^the streams have no time in common \(IMU 1 \(/imu_base\) 0.000..3.000 s; "
            r"body base \(/late/pose\) 20.000..20.950 s, from \d+\.\d{9} s\)$",
        ),
        (
            ["/imu_base", "/imu_base"],
            (),
            (),
            r"topic /imu_base is given for IMU 1 \(/imu_base\) and IMU 2 .* without an @ID_FIELD",
        ),
        (
            ["/imus@sensor_id=5,5"],
            (),
            (),
            r"topic /imus: sensor_id=5 is given for IMU 1 \(/imus, sensor_id=5\) and IMU 2",
        ),
    ],
)
def test_errors_are_one_line(tmp_path, rng, imus, mocap, markers, pattern):
    bag = _write_bag(tmp_path / "run", "ros1", _scenario(rng))
    specs = _specs(imus=imus, mocap=mocap, markers=markers)
    n = sum(s.kind == "imu" for s in specs)
    with pytest.raises(rb.RosbagError, match=pattern) as e:
        rb.import_rosbag([bag], tmp_path / "rec", _meta(n), specs)
    assert "\n" not in str(e.value)


def test_unmapped_ids_can_be_ignored(tmp_path, rng):
    sc = _scenario(rng)
    bag = _write_bag(tmp_path / "run", "ros1", sc)
    specs = _specs(imus=["/imus@sensor_id=3"], mocap=(), markers=())
    res = rb.import_rosbag([bag], tmp_path / "rec", _meta(1), specs, ignore_unmapped=True)
    assert any("skipped messages with unmapped sensor_id: 5 (63)" in n for n in res.notes)
    grid = T0 + np.arange(1, 63, dtype=np.int64) * STEP
    q, _ = _expected(sc["/imus"], grid, sc["/imus"].ids == 3)
    _assert_same_rotation(_cols(res.frames, "imu1_q", "wxyz"), q, TOL_IMPORT)


def test_bag_without_definitions_needs_msg_def(tmp_path, rng):
    """ROS 2 bags before Iron carry no message definitions: built-in types still work, custom ones
    need their .msg text."""
    bag = _write_bag(tmp_path / "run", "ros2-sqlite3", _scenario(rng))
    with sqlite3.connect(next(bag.glob("*.db3"))) as db:
        db.execute("DELETE FROM message_definitions")
    res = rb.import_rosbag(
        [bag], tmp_path / "a", _meta(1), _specs(imus=["/imu_base"], mocap=(), markers=())
    )
    assert len(res.frames) == 61
    with pytest.raises(
        rb.RosbagError, match=r"no definition of pcc_msgs/msg/ImuSample .*--msg-def"
    ):
        rb.import_rosbag([bag], tmp_path / "b", _meta(), _specs())
    res = rb.import_rosbag([bag], tmp_path / "b", _meta(), _specs(), msg_defs=CUSTOM)
    assert res.tracks[1].msgtype == "pcc_msgs/msg/ImuSample" and len(res.frames) == 58


def test_geometry_file_yaml_json_and_options(tmp_path):
    yaml = tmp_path / "robot.yaml"
    yaml.write_text(
        "rate_hz: 20\n"
        "robot:\n"
        "  base_orientation_wxyz: [0, 1, 0, 0]\n"
        "  segments:\n"
        "    - {length: 0.3, imu_mount_wxyz: [0.9238795325112867, 0, 0, 0.3826834323650898]}\n"
        "    - {length: 0.3, imu_s: 0.5}\n"
        "calibration: {straight_until: 1.5, bends: [{from: 2, to: 4, plane_deg: 90}]}\n"
        "estimators: {reference: {max_iter: 50}}\n"
        "rosbag: {imus: [/a, '/b@id=1'], mocap: {seg2: /tip}, stamp: receive}\n"
    )
    geo = rb.load_geometry(yaml)
    streams = rb.geometry_streams(geo, str(yaml))
    assert streams == rb.GeometryStreams(("/a", "/b@id=1"), ("seg2=/tip",), (), "receive")
    meta = rb.build_meta(geo, 2, source=str(yaml))
    assert meta.rate_hz == 20 and meta.robot.lengths.tolist() == [0.3, 0.3]
    assert meta.robot.segments[1].imu_s == 0.5 and meta.calibration.bends[0].plane_deg == 90
    assert meta.extra == {"estimators": {"reference": {"max_iter": 50}}}
    as_json = tmp_path / "robot.json"
    as_json.write_text(json.dumps(geo))
    assert rb.build_meta(rb.load_geometry(as_json), 2) == meta
    # options override the file, keeping its mountings
    over = rb.build_meta(geo, 2, rate_hz=50, lengths=[0.2, 0.4], straight_until=3.0)
    assert over.rate_hz == 50 and over.robot.lengths.tolist() == [0.2, 0.4]
    assert over.robot.segments[0].imu_mount_wxyz == meta.robot.segments[0].imu_mount_wxyz
    assert over.calibration.straight_until == 3.0
    with pytest.raises(rb.RosbagError, match=r"^3 IMU stream\(s\) for 2 segment\(s\)"):
        rb.build_meta(geo, 3, source=str(yaml))
    with pytest.raises(rb.RosbagError, match="no frame rate: give --rate HZ"):
        rb.build_meta(None, 1, lengths=[0.3], straight_until=1)
    bad = tmp_path / "bad.yaml"
    bad.write_text("rate_hz: [20\n")
    with pytest.raises(rb.RosbagError, match=r"bad.yaml: not valid YAML \(line \d+, column \d+"):
        rb.load_geometry(bad)


def test_cli_import_then_reprocess(tmp_path, rng, capsys):
    bag = _write_bag(tmp_path / "run", "ros1", _scenario(rng))
    geometry = tmp_path / "robot.yaml"
    geometry.write_text(
        "rate_hz: 20\n"
        "robot: {segments: [{length: 0.25}, {length: 0.25}, {length: 0.25}]}\n"
        "calibration: {straight_until: 1.0}\n"
        "rosbag:\n"
        "  imus: [/imu_base, '/imus:data.orientation@sensor_id=5,3']\n"
        "  mocap: {base: /mocap/base, seg3: /mocap/tip}\n"
    )
    out = tmp_path / "rec"
    argv = ["import", "rosbag", str(bag), "--out", str(out), "--geometry", str(geometry)]
    assert main([*argv, "--marker", "tip=/marker/tip"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"wrote {out}: 58 frames at 20 Hz (2.850 s from ROS time ")
    assert "body base, body seg3, marker tip" in printed.splitlines()[0]
    rec = read_recording(out)
    assert rec.has("mc_tip_x", "mc_seg3_qw") and rec.meta.extra["source"]["stamp"] == "header"
    est = tmp_path / "est.csv"
    assert main(["reprocess", str(out), "--estimator", "closed-form", "--out", str(est)]) == 0
    df = pd.read_csv(est)
    assert len(df) == len(rec) and np.isfinite(df["seg3_dx"]).all()

    assert main(["import", "rosbag", str(bag), "--list"]) == 0
    listing = capsys.readouterr().out
    assert "/imus  pcc_msgs/msg/ImuSample  125 messages" in listing

    # the recording written above is never overwritten ...
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"pcc: error: {out}: exists and is not empty; choose a new folder or pass --force"
    ]
    # ... unless asked to
    assert main([*argv, "--force"]) == 0
    capsys.readouterr()

    argv[argv.index("--out") + 1] = str(tmp_path / "rec2")
    assert main([*argv, "--imu", "/nope", "--imu", "/imus@sensor_id=5,3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pcc: error: IMU 1 (/nope): no topic /nope")
    assert not (tmp_path / "rec2").exists()  # a failed import leaves no folder
