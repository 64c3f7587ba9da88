"""ROS bags (ROS 1 ``.bag``, ROS 2 sqlite3 or mcap) into ``pcc-recording/1``, with ``rosbags``.

No ROS installation is needed: :class:`rosbags.highlevel.AnyReader` reads the message definitions
a bag carries, so custom message types work as they are. A bag without definitions (ROS 2 before
Iron) is read with rosbags' built-in types plus any ``.msg`` files given in ``msg_defs``.

Streams are named by :class:`StreamSpec`, parsed from ``TOPIC[:FIELD][@ID_FIELD=ID[,ID...]]``:

- IMUs (in IMU order): a quaternion field (``sensor_msgs/msg/Imu``: ``orientation``,
  ``geometry_msgs/msg/QuaternionStamped``: ``quaternion``, any message: the dotted ``FIELD``, or
  the only quaternion in it). ``@sensor_id=3,5`` picks messages by the value of an id field and
  makes one IMU per listed value, so several IMUs can share a topic.
- Motion-capture bodies ``base``, ``seg1``..``segn``: a pose (``PoseStamped``, ``TransformStamped``,
  ``Odometry``, or any field with ``position``/``translation`` and ``orientation``/``rotation``).
- Markers (position only): a point (``PointStamped``, or any field with ``x, y, z``).

Conversions at this boundary: ROS quaternions are ``(x, y, z, w)`` and become ``(w, x, y, z)``
(conventions.md, "Frames and rotations"); each is normalised. Poses are taken as they are as the
pose of the body in W: the frame they are expressed in (their ``header.frame_id``, kept in the
meta) must be the world, z up, as ROS's REP 103 has it; a y-up motion-capture frame needs a
transform first. Times are ``header.stamp`` (or the bag's receive time) in integer nanoseconds,
made relative before they become floats, so no precision is lost to the epoch.

Every stream is resampled onto one uniform grid at ``rate_hz`` over the time range all streams
share, with :func:`pcc_estimation.mocap.resample_track` (slerp for orientations, linear for
positions); ``t = 0`` is the first grid time, whose ROS time is kept in the meta under
``source.t0_ros`` (s) and ``source.t0_ros_ns``.
"""

from __future__ import annotations

import copy
import json
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .mocap import resample_track
from .output import check_output
from .recording import (
    ABSURD,
    FORMAT,
    MC_BODY,
    MC_MARKER,
    RECORDING_FILES,
    Meta,
    Recording,
    RecordingError,
    imu_columns,
    write_recording,
)

__all__ = [
    "RosbagError",
    "StreamSpec",
    "Track",
    "ImportResult",
    "parse_imu_specs",
    "parse_named_spec",
    "load_geometry",
    "GeometryStreams",
    "geometry_streams",
    "build_meta",
    "describe_topics",
    "format_ros_time",
    "read_tracks",
    "resample_tracks",
    "import_rosbag",
]

Array = NDArray[np.float64]
Kind = Literal["imu", "body", "marker"]
Stamp = Literal["header", "receive"]

# Same thresholds as the recording reader: shorter quaternions are "zero" (no orientation), a
# value this large is absurd (bad input).
_MIN_QUAT_NORM = 1e-6
_ABSURD = ABSURD["value"]
_FLOATS = {"float32", "float64"}
_INTS = {"int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "byte", "char"}
# TOPIC[:FIELD][@ID_FIELD=IDS]; ROS names cannot contain ':', '@' or '='.
_SPEC = re.compile(r"^(?P<topic>[^:@=\s]+)(?::(?P<field>[^@]*))?(?:@(?P<idf>[^=]+)=(?P<ids>.*))?$")


class RosbagError(RecordingError):
    """Bad input to a ROS bag import; ``str()`` is one line."""


# --------------------------------------------------------------------------------------------
# stream specifications
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StreamSpec:
    """Where one stream (an IMU, a motion-capture body or a marker) lives in a bag.

    Attributes
    ----------
    kind : {"imu", "body", "marker"}
    name : str
        ``imu1``.. for IMUs (columns ``imu{i}_q*``), the body (``base``, ``seg{i}``: columns
        ``mc_{body}_*``) or the marker name (columns ``mc_{name}_x, y, z``).
    topic : str
    field : str or None
        Dotted path of the quaternion, pose or point in the message (``""``: the message
        itself); None picks the only one of its kind.
    id_field : str or None
        Dotted path of a scalar field telling several streams on one topic apart.
    id_value : str or None
        The value of ``id_field`` that selects this stream, as written by the user.
    """

    kind: Kind
    name: str
    topic: str
    field: str | None = None
    id_field: str | None = None
    id_value: str | None = None

    @property
    def label(self) -> str:
        """Human name for messages, e.g. ``IMU 2 (/imus, sensor_id=5)``."""
        what = {"imu": f"IMU {self.name[3:]}", "body": f"body {self.name}"}.get(
            self.kind, f"marker {self.name}"
        )
        sel = f", {self.id_field}={self.id_value}" if self.id_field else ""
        return f"{what} ({self.topic}{sel})"

    def text(self) -> str:
        """The specification in the command-line syntax."""
        out = self.topic + (f":{self.field}" if self.field is not None else "")
        return out + (f"@{self.id_field}={self.id_value}" if self.id_field else "")

    @property
    def columns(self) -> list[str]:
        """The ``frames.csv`` columns this stream fills."""
        if self.kind == "imu":
            return imu_columns(int(self.name[3:]))
        pos = [f"mc_{self.name}_{a}" for a in "xyz"]
        return pos + [f"mc_{self.name}_q{a}" for a in "wxyz"] if self.kind == "body" else pos


def _split(text: str, what: str) -> tuple[str, str | None, str | None, list[str]]:
    m = _SPEC.match(text.strip())
    if m is None:
        raise RosbagError(f"{what} {text!r}: expected TOPIC[:FIELD][@ID_FIELD=ID[,ID...]]")
    fld = m["field"]
    ids = [] if m["idf"] is None else [v.strip() for v in m["ids"].split(",")]
    if m["idf"] is not None and (not m["idf"].strip() or not all(ids)):
        raise RosbagError(f"{what} {text!r}: @ID_FIELD=ID needs a field name and id values")
    return m["topic"], None if fld is None else fld.strip(), m["idf"] and m["idf"].strip(), ids


def parse_imu_specs(texts: Sequence[str]) -> tuple[StreamSpec, ...]:
    """IMU streams from ``TOPIC[:FIELD][@ID_FIELD=ID[,ID...]]`` texts, in IMU order.

    A list of ids makes one IMU per id, in the order given: ``/imus@sensor_id=3,5`` is IMU 1
    (``sensor_id == 3``) and IMU 2 (``sensor_id == 5``).
    """
    out: list[StreamSpec] = []
    for text in texts:
        topic, fld, idf, ids = _split(text, "IMU stream")
        for v in ids or [None]:
            out.append(StreamSpec("imu", f"imu{len(out) + 1}", topic, fld, idf, v))
    if not out:
        raise RosbagError("no IMU stream given (--imu TOPIC[:FIELD][@ID_FIELD=ID,...])")
    return tuple(out)


def parse_named_spec(text: str, kind: Kind) -> StreamSpec:
    """A motion-capture body (``kind="body"``) or marker stream from
    ``NAME=TOPIC[:FIELD][@ID_FIELD=ID]``; bodies are ``base``, ``seg1``, ...."""
    what = "motion-capture body" if kind == "body" else "marker"
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not rest:
        raise RosbagError(f"{what} {text!r}: expected NAME=TOPIC[:FIELD][@ID_FIELD=ID]")
    if kind == "body" and not MC_BODY.match(name):
        raise RosbagError(f"{what} {text!r}: the body must be base or seg1, seg2, ...")
    if kind == "marker" and (not MC_MARKER.match(name) or MC_BODY.match(name)):
        raise RosbagError(
            f"{what} {text!r}: the name must be a word other than base and segN "
            "(its columns are mc_NAME_x, y, z)"
        )
    topic, fld, idf, ids = _split(rest, what)
    if len(ids) > 1:
        raise RosbagError(f"{what} {text!r}: one id value per {what}")
    return StreamSpec(kind, name, topic, fld, idf, ids[0] if ids else None)


def _check_specs(specs: Sequence[StreamSpec], n: int | None) -> None:
    names: dict[str, StreamSpec] = {}
    for s in specs:
        if s.kind != "imu" and s.name in names:
            raise RosbagError(f"{s.kind} {s.name} is given twice")
        names[s.name] = s
        if s.kind == "body" and s.name != "base" and n is not None and int(s.name[3:]) > n:
            raise RosbagError(f"body {s.name}: the robot has {n} segment(s)")
    by_topic: dict[str, list[StreamSpec]] = {}
    for s in specs:
        by_topic.setdefault(s.topic, []).append(s)
    for topic, group in by_topic.items():
        idfs = {s.id_field for s in group}
        if len(idfs) > 1:
            raise RosbagError(
                f"topic {topic}: {group[0].label} and {group[1].label} use different id fields"
            )
        # One topic may feed a body and a marker, but two IMUs (or bodies) need an id each.
        seen: dict[tuple[str, str | None], StreamSpec] = {}
        for s in group:
            other = seen.get((s.kind, s.id_value))
            if other is not None and s.id_field is None:
                raise RosbagError(
                    f"topic {topic} is given for {other.label} and {s.label} without an "
                    "@ID_FIELD=ID to tell them apart"
                )
            if other is not None:
                raise RosbagError(
                    f"topic {topic}: {s.id_field}={s.id_value} is given for {other.label} "
                    f"and {s.label}"
                )
            seen[(s.kind, s.id_value)] = s


# --------------------------------------------------------------------------------------------
# geometry file and meta
# --------------------------------------------------------------------------------------------
def load_geometry(path: str | Path) -> dict[str, Any]:
    """Read a geometry file: YAML (``.yaml``/``.yml``, or any other name) or JSON (``.json``).

    The layout is that of ``meta.json`` (``shared/recording-format.md``; ``format`` may be left
    out), e.g. an existing recording's ``meta.json``, plus an optional ``rosbag`` section with the
    stream mapping (see :func:`geometry_streams`).

    Raises
    ------
    RosbagError
        Unreadable file or syntax error (one line, with the position).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise RosbagError(f"{path}: cannot read ({e.strerror or e})") from None
    if path.suffix.lower() == ".json":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            where = f"line {e.lineno}, column {e.colno}"
            raise RosbagError(f"{path}: not valid JSON ({where}: {e.msg})") from None
    else:
        try:
            from ruamel.yaml import YAML
            from ruamel.yaml.error import YAMLError
        except ImportError:  # rosbags depends on it; without it, JSON still works
            raise RosbagError(f"{path}: YAML needs ruamel.yaml; write the file as .json") from None
        try:
            d = YAML(typ="safe", pure=True).load(text)
        except YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
            problem = getattr(e, "problem", None) or str(e).splitlines()[0]
            raise RosbagError(f"{path}: not valid YAML ({where}{problem})") from None
    if not isinstance(d, dict):
        raise RosbagError(f"{path}: the top level must be a mapping (meta.json layout)")
    return d


@dataclass(frozen=True)
class GeometryStreams:
    """The ``rosbag`` section of a geometry file, in the command-line syntax."""

    imus: tuple[str, ...] = ()  # TOPIC[:FIELD][@ID_FIELD=ID,...], in IMU order
    mocap: tuple[str, ...] = ()  # BODY=TOPIC[:FIELD][@ID_FIELD=ID]
    markers: tuple[str, ...] = ()  # NAME=TOPIC[:FIELD][@ID_FIELD=ID]
    stamp: Stamp | None = None


def geometry_streams(geometry: Mapping[str, Any], source: str = "geometry") -> GeometryStreams:
    """The stream mapping of a geometry file's optional ``rosbag`` section::

    rosbag:
      imus: [/imu_base, "/imus:data.orientation@sensor_id=3,5"]
      mocap: {base: /vrpn/base/pose, seg3: /vrpn/tip/pose}
      markers: {tip: /tip_marker}
      stamp: header          # or receive
    """
    sec = geometry.get("rosbag") or {}
    if not isinstance(sec, dict):
        raise RosbagError(f"{source}: rosbag must be a mapping")
    unknown = set(sec) - {"imus", "mocap", "markers", "stamp"}
    if unknown:
        raise RosbagError(
            f"{source}: unknown key rosbag.{sorted(unknown)[0]} (imus, mocap, markers, stamp)"
        )
    imus = sec.get("imus") or []
    if isinstance(imus, str):
        imus = [imus]
    if not isinstance(imus, list) or not all(isinstance(x, str) for x in imus):
        raise RosbagError(f"{source}: rosbag.imus must be a list of TOPIC[:FIELD][@...] strings")

    def named(key: str) -> tuple[str, ...]:
        m = sec.get(key) or {}
        if not isinstance(m, dict) or not all(isinstance(v, str) for v in m.values()):
            raise RosbagError(f"{source}: rosbag.{key} must map names to TOPIC[:FIELD] strings")
        return tuple(f"{k}={v}" for k, v in m.items())

    stamp = sec.get("stamp")
    if stamp not in (None, "header", "receive"):
        raise RosbagError(f"{source}: rosbag.stamp must be header or receive, got {stamp!r}")
    return GeometryStreams(tuple(imus), named("mocap"), named("markers"), stamp)


def build_meta(
    geometry: Mapping[str, Any] | None,
    n_imus: int,
    *,
    rate_hz: float | None = None,
    lengths: Sequence[float] | None = None,
    imu_s: Sequence[float] | None = None,
    straight_until: float | None = None,
    mocap_until: float | None = None,
    name: str | None = None,
    source: str = "command line",
) -> Meta:
    """The recording's :class:`~pcc_estimation.recording.Meta` from a geometry file's contents
    (meta.json layout, see :func:`load_geometry`) and options, which take precedence.

    Parameters
    ----------
    geometry : mapping or None
        Contents of the geometry file (its ``rosbag`` section is dropped).
    n_imus : int
        Number of IMU streams; the robot must have as many segments.
    rate_hz : float, optional
        Frame rate of the grid, Hz.
    lengths : sequence of float, optional
        Segment lengths, m, shape (n,); replaces the file's lengths (its mountings are kept).
    imu_s : sequence of float, optional
        IMU arc fractions, shape (n,).
    straight_until, mocap_until : float, optional
        Calibration windows, s from the first grid time (``shared/recording-format.md``).
    name : str, optional
    source : str
        Name for messages (the geometry file).
    """
    d: dict[str, Any] = copy.deepcopy(dict(geometry or {}))
    where = "" if not geometry or source == "command line" else f" ({source})"
    d.pop("rosbag", None)
    d.setdefault("format", FORMAT)
    robot = d.setdefault("robot", {})
    if not isinstance(robot, dict):
        raise RosbagError(f"{source}: robot must be a mapping")
    segs = robot.get("segments")
    if lengths is not None:
        if isinstance(segs, list) and segs and len(segs) != len(lengths):
            raise RosbagError(
                f"--lengths gives {len(lengths)} segment(s), {source} has {len(segs)}"
            )
        if not isinstance(segs, list) or not segs:
            segs = [{} for _ in lengths]
        segs = [
            {**(s if isinstance(s, dict) else {}), "length": L}
            for s, L in zip(segs, lengths, strict=True)
        ]
        robot["segments"] = segs
    if imu_s is not None:
        if not isinstance(segs, list) or len(segs) != len(imu_s):
            have = len(segs) if isinstance(segs, list) else 0
            raise RosbagError(f"--imu-s gives {len(imu_s)} value(s) for {have} segment(s)")
        robot["segments"] = [{**s, "imu_s": v} for s, v in zip(segs, imu_s, strict=True)]
    segs = robot.get("segments")
    if not isinstance(segs, list) or not segs:
        raise RosbagError(
            f"no segment lengths: give --lengths L1 L2 ... or robot.segments in --geometry{where}"
        )
    if len(segs) != n_imus:
        raise RosbagError(
            f"{n_imus} IMU stream(s) for {len(segs)} segment(s){where}: segment i has IMU i"
        )
    if rate_hz is not None:
        d["rate_hz"] = rate_hz
    if "rate_hz" not in d:
        raise RosbagError(f"no frame rate: give --rate HZ or rate_hz in --geometry{where}")
    cal = d.setdefault("calibration", {})
    if not isinstance(cal, dict):
        raise RosbagError(f"{source}: calibration must be a mapping")
    if straight_until is not None:
        cal["straight_until"] = straight_until
    if mocap_until is not None:
        cal["mocap_until"] = mocap_until
    if "straight_until" not in cal:
        raise RosbagError(
            "no calibration window: give --straight-until S or calibration.straight_until in "
            f"--geometry{where}"
        )
    if name is not None:
        d["name"] = name
    return Meta.from_dict(d, source)


# --------------------------------------------------------------------------------------------
# message types
# --------------------------------------------------------------------------------------------
def _fields(store: Any, typename: str) -> list[tuple[str, tuple[Any, Any]]]:
    return list(store.fielddefs[typename][1])


def _is_float(node: tuple[Any, Any]) -> bool:
    return node[0] == Nodetype.BASE and node[1][0] in _FLOATS


def _is_quat(store: Any, typename: str) -> bool:
    f = dict(_fields(store, typename))
    return set(f) == set("xyzw") and all(_is_float(v) for v in f.values())


def _is_point(store: Any, typename: str) -> bool:
    f = dict(_fields(store, typename))
    return set(f) == set("xyz") and all(_is_float(v) for v in f.values())


def _pose_parts(store: Any, typename: str) -> tuple[str, str] | None:
    """(position field, orientation field) of a pose-like type (Pose, Transform, ...), or None."""
    f = dict(_fields(store, typename))
    pos = next((k for k in ("position", "translation") if k in f), None)
    rot = next((k for k in ("orientation", "rotation") if k in f), None)
    if pos is None or rot is None or f[pos][0] != Nodetype.NAME or f[rot][0] != Nodetype.NAME:
        return None
    if _is_point(store, f[pos][1]) and _is_quat(store, f[rot][1]):
        return pos, rot
    return None


def _matches(store: Any, kind: Kind, typename: str) -> bool:
    if kind == "imu":
        return _is_quat(store, typename)
    if kind == "body":
        return _pose_parts(store, typename) is not None
    return _is_point(store, typename)


_WANT = {
    "imu": "a quaternion (x, y, z, w)",
    "body": "a pose (position/translation and orientation/rotation)",
    "marker": "a point (x, y, z)",
}


def _field_list(store: Any, typename: str) -> str:
    return ", ".join(f"{k} ({_node_name(v)})" for k, v in _fields(store, typename))


def _node_name(node: tuple[Any, Any]) -> str:
    if node[0] == Nodetype.BASE:
        return str(node[1][0])
    if node[0] == Nodetype.NAME:
        return str(node[1])
    return f"{_node_name(node[1][0])}[]"


def _resolve(store: Any, msgtype: str, path: str, who: str) -> tuple[Any, Any]:
    """The (node type, description) of the field at dotted ``path`` of ``msgtype``."""
    node: tuple[Any, Any] = (Nodetype.NAME, msgtype)
    done: list[str] = []
    for part in path.split(".") if path else []:
        here = ".".join(done) or "the message"
        if node[0] != Nodetype.NAME:
            raise RosbagError(
                f"{who}: field {path!r} not found in {msgtype}: {here} is "
                f"{_node_name(node)}, it has no fields"
            )
        fields = dict(_fields(store, node[1]))
        if part not in fields:
            owner = node[1] if not done else f"{node[1]} ({'.'.join(done)})"
            raise RosbagError(
                f"{who}: field {path!r} not found in {msgtype}: {owner} has no field "
                f"{part!r}; its fields are {_field_list(store, node[1])}"
            )
        node = fields[part]
        done.append(part)
    return node


def _find(store: Any, kind: Kind, typename: str, prefix: str = "", depth: int = 0) -> list[str]:
    """Dotted paths of the fields of ``typename`` (or itself, ``""``) of the stream's kind."""
    if _matches(store, kind, typename):
        return [prefix]
    if depth > 8:  # message types nest a few levels; this only guards against a cycle
        return []
    out = []
    for k, v in _fields(store, typename):
        if v[0] == Nodetype.NAME:
            out += _find(store, kind, v[1], f"{prefix}.{k}" if prefix else k, depth + 1)
    return out


def _value_field(store: Any, spec: StreamSpec, msgtype: str) -> tuple[str, str]:
    """(dotted path, type name) of the stream's quaternion, pose or point field."""
    if spec.field is None:
        found = _find(store, spec.kind, msgtype)
        if not found:
            raise RosbagError(
                f"{spec.label}: {msgtype} has no field holding {_WANT[spec.kind]}; its fields "
                f"are {_field_list(store, msgtype)}"
            )
        if len(found) > 1:
            raise RosbagError(
                f"{spec.label}: {msgtype} has {len(found)} fields holding {_WANT[spec.kind]} "
                f"({', '.join(found)}): name one as {spec.topic}:FIELD"
            )
        path = found[0]
    else:
        path = spec.field
    node = _resolve(store, msgtype, path, spec.label)
    if node[0] != Nodetype.NAME or not _matches(store, spec.kind, node[1]):
        inner = _find(store, spec.kind, node[1], path) if node[0] == Nodetype.NAME else []
        hint = f" (it holds one at {', '.join(inner)})" if inner else ""
        raise RosbagError(
            f"{spec.label}: field {path or '(the message)'!r} of {msgtype} is "
            f"{_node_name(node)}, not {_WANT[spec.kind]}{hint}"
        )
    return path, node[1]


def _getter(path: str) -> Callable[[Any], Any]:
    return attrgetter(path) if path else (lambda m: m)


def _id_parser(store: Any, spec: StreamSpec, msgtype: str) -> Callable[[str], Any]:
    assert spec.id_field is not None
    node = _resolve(store, msgtype, spec.id_field, spec.label)
    if node[0] != Nodetype.BASE:
        raise RosbagError(
            f"{spec.label}: id field {spec.id_field!r} of {msgtype} is {_node_name(node)}, "
            "not a number or string"
        )
    base = node[1][0]
    if base in _INTS:
        return int
    if base in _FLOATS:
        return float
    if base == "bool":
        return lambda v: {"true": True, "1": True, "false": False, "0": False}[v.lower()]
    return str


def format_ros_time(ns: int) -> str:
    """A ROS time in ns as exact seconds, ``"1712345678.900000000 s"``."""
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} s"


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Track:
    """One stream as read from a bag, sorted by time.

    Attributes
    ----------
    spec : StreamSpec
    msgtype : str
        ROS message type, e.g. ``sensor_msgs/msg/Imu``.
    field : str
        Dotted path of the value read (``""``: the whole message).
    stamp_ns : ndarray of int64, shape (m,)
        ROS time of each sample, ns since the epoch, strictly increasing.
    stamp : {"header", "receive"}
        Where ``stamp_ns`` comes from: ``header.stamp`` or the bag's receive time.
    quat_wxyz : ndarray, shape (m, 4), or None
        Unit orientations, scalar first (IMUs: as reported, in the IMU's own reference; bodies:
        ``R_W_body``); NaN rows for skipped bad (IMU) or occluded (body) samples. None for
        markers.
    p : ndarray, shape (m, 3), or None
        Positions in W, m (bodies, markers); NaN rows where occluded. None for IMUs.
    frame_id : str or None
        ``header.frame_id`` of the first message, when there is a header.
    invalid : tuple of str
        One description per skipped bad or occluded sample.
    duplicates : int
        Messages dropped for repeating an earlier stamp (the first one is kept).
    """

    spec: StreamSpec
    msgtype: str
    field: str
    stamp_ns: NDArray[np.int64]
    stamp: Stamp
    quat_wxyz: Array | None
    p: Array | None
    frame_id: str | None = None
    invalid: tuple[str, ...] = ()
    duplicates: int = 0

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Samples with a usable value, shape (m,)."""
        ok = np.ones(len(self.stamp_ns), dtype=bool)
        for a in (self.quat_wxyz, self.p):
            if a is not None:
                ok &= np.isfinite(a).all(axis=1)
        return ok


@dataclass
class _Acc:
    """Samples of one stream while the bag is read."""

    spec: StreamSpec
    msgtype: str
    field: str
    get: Callable[[Any], Any]
    parts: tuple[str, str] | None  # pose-like: (position, orientation) attribute names
    stamp: Stamp
    ns: list[int] = field(default_factory=list)
    q: list[tuple[float, float, float, float]] = field(default_factory=list)
    p: list[tuple[float, float, float]] = field(default_factory=list)
    frame_id: str | None = None
    invalid: list[str] = field(default_factory=list)


@dataclass
class _Topic:
    msgtype: str
    header: Callable[[Any], Any] | None  # the message's std_msgs/Header, if it has one
    use_header: bool  # stamps from header.stamp (else the receive time)
    id_get: Callable[[Any], Any] | None
    id_field: str | None
    by_id: dict[Any, list[_Acc]]
    all: list[_Acc]
    count: int = 0
    unmapped: dict[Any, int] = field(default_factory=dict)


def _open_reader(bags: Sequence[Path], msg_defs: Mapping[str, str] | None) -> tuple[AnyReader, Any]:
    for b in bags:
        if not b.exists():
            raise RosbagError(f"{b}: no such file or folder")
    ros1 = all(b.suffix == ".bag" for b in bags)
    # Used for types the bag carries no definition of (ROS 2 bags before Iron).
    fallback = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
    for typename, text in (msg_defs or {}).items():
        try:
            fallback.register(get_types_from_msg(text, typename))
        except Exception as e:  # rosbags' parser raises its own exception types
            raise RosbagError(f"--msg-def {typename}: cannot parse ({_one_line(e)})") from None
    try:
        reader = AnyReader(list(bags), default_typestore=fallback)
        reader.open()
    except Exception as e:  # rosbags' and its storage libraries' own types: see _read_messages
        raise RosbagError(f"{_where(bags)}: cannot read as a ROS bag ({_one_line(e)})") from e
    return reader, fallback


def _where(bags: Sequence[Path]) -> str:
    return str(bags[0]) if len(bags) == 1 else f"{bags[0]} (+{len(bags) - 1})"


def _bag_of(conn: Any, bags: Sequence[Path]) -> str:
    """The bag (file or ROS 2 folder) a connection comes from, for messages."""
    path = getattr(conn.owner, "path", None)
    return str(path) if path is not None else _where(bags)


def _read_messages(
    reader: AnyReader, conns: Sequence[Any], bags: Sequence[Path]
) -> Iterator[tuple[Any, int, bytes]]:
    """``reader.messages(conns)``, every message of a damaged bag an error, never a silent end.

    A damaged bag fails inside rosbags in many ways (its ReaderError, apsw.CorruptError from
    sqlite, OverflowError, UnicodeDecodeError, AssertionError from a corrupt MCAP record...):
    whatever rosbags raises while reading is the bag's fault and becomes one line naming it.
    Corruption can also end a stream early without any error (an MCAP record whose length or
    channel was hit is skipped): each connection's messages are counted against the count the
    bag's own index or summary gives (``Connection.msgcount``).
    """
    read: dict[tuple[int, int], int] = {}
    messages = reader.messages(connections=conns)
    while True:
        try:
            item = next(messages)
        except StopIteration:
            break
        except Exception as e:  # only rosbags' code runs in next(): see the docstring
            raise RosbagError(
                f"{_where(bags)}: damaged bag, reading stopped after {sum(read.values())} "
                f"message(s) ({type(e).__name__}: {_one_line(e)})"
            ) from e
        key = (id(item[0].owner), item[0].id)
        read[key] = read.get(key, 0) + 1
        yield item
    for conn in conns:
        got = read.get((id(conn.owner), conn.id), 0)
        if got != conn.msgcount:
            raise RosbagError(
                f"{_bag_of(conn, bags)}: damaged or truncated bag: topic {conn.topic} has "
                f"{got} readable message(s) of the {conn.msgcount} its index lists"
            )


def _one_line(e: BaseException) -> str:
    s = str(e).strip()
    return s.splitlines()[0] if s else type(e).__name__


def _topic_list(reader: AnyReader) -> str:
    return ", ".join(
        f"{name} ({info.msgtype or 'several types'}, {info.msgcount})"
        for name, info in sorted(reader.topics.items())
    )


def describe_topics(bags: Sequence[str | Path]) -> str:
    """One line per topic of the bag(s): name, message type, message count."""
    reader, _ = _open_reader([Path(b) for b in bags], None)
    try:
        lines = [
            f"{name}  {info.msgtype or '(several types)'}  {info.msgcount} messages"
            for name, info in sorted(reader.topics.items())
        ]
    finally:
        reader.close()
    return "\n".join(lines)


def _plan(
    reader: AnyReader, fallback: Any, specs: Sequence[StreamSpec], stamp: Stamp
) -> tuple[dict[str, _Topic], list[_Acc], list[str]]:
    store = reader.typestore
    topics = reader.topics
    notes: list[str] = []
    plans: dict[str, _Topic] = {}
    accs: list[_Acc] = []
    for spec in specs:
        if spec.topic not in topics:
            raise RosbagError(
                f"{spec.label}: no topic {spec.topic} in the bag; it has {_topic_list(reader)}"
            )
        info = topics[spec.topic]
        if info.msgtype is None:
            types = sorted({c.msgtype for c in info.connections})
            raise RosbagError(f"topic {spec.topic} carries several types ({', '.join(types)})")
        msgtype = info.msgtype
        if msgtype not in store.fielddefs:
            missing = {k: v for k, v in fallback.fielddefs.items() if k not in store.fielddefs}
            store.register(missing)
        if msgtype not in store.fielddefs:
            raise RosbagError(
                f"{spec.label}: the bag has no definition of {msgtype} and rosbags does not "
                f"know it: pass --msg-def {msgtype}=FILE.msg"
            )
        path, typename = _value_field(store, spec, msgtype)
        parts = _pose_parts(store, typename) if spec.kind == "body" else None
        plan = plans.get(spec.topic)
        if plan is None:
            has_header = any(
                k == "header" and v[0] == Nodetype.NAME and v[1] == "std_msgs/msg/Header"
                for k, v in _fields(store, msgtype)
            )
            use_header = stamp == "header" and has_header
            if stamp == "header" and not has_header:
                notes.append(
                    f"{spec.topic}: {msgtype} has no header.stamp: using the bag's receive time"
                )
            id_get = None
            if spec.id_field is not None:
                _id_parser(store, spec, msgtype)
                id_get = attrgetter(spec.id_field)
            plan = _Topic(
                msgtype=msgtype,
                header=attrgetter("header") if has_header else None,
                use_header=use_header,
                id_get=id_get,
                id_field=spec.id_field,
                by_id={},
                all=[],
            )
            plans[spec.topic] = plan
        acc = _Acc(
            spec,
            msgtype,
            path,
            _getter(path),
            parts,
            "header" if plan.use_header else "receive",
        )
        if spec.id_field is not None:
            conv = _id_parser(store, spec, msgtype)
            try:
                key = conv(spec.id_value)  # type: ignore[arg-type]
            except (ValueError, KeyError):
                raise RosbagError(
                    f"{spec.label}: {spec.id_value!r} is not a value of {spec.id_field} "
                    f"({_node_name(_resolve(store, msgtype, spec.id_field, spec.label))})"
                ) from None
            plan.by_id.setdefault(key, []).append(acc)
        plan.all.append(acc)
        accs.append(acc)
    return plans, accs, notes


def _add(acc: _Acc, msg: Any, ns: int, k: int, sel: str, skip_bad: bool) -> None:
    """Append one message's value; bad IMU quaternions raise unless ``skip_bad``."""
    v = acc.get(msg)
    where = f"{acc.spec.topic} message {k}{sel} at {format_ros_time(ns)}"
    if acc.spec.kind == "marker":
        p = (float(v.x), float(v.y), float(v.z))
        if not all(math.isfinite(a) and abs(a) < _ABSURD for a in p):
            acc.invalid.append(f"{where}: non-finite or absurd position")
            p = (math.nan,) * 3
        acc.ns.append(ns)
        acc.p.append(p)
        return
    if acc.parts is not None:
        pos, rot = getattr(v, acc.parts[0]), getattr(v, acc.parts[1])
        p = (float(pos.x), float(pos.y), float(pos.z))
    else:
        rot, p = v, (0.0, 0.0, 0.0)
    # ROS order (x, y, z, w) -> the project's (w, x, y, z), here and nowhere else.
    q = (float(rot.w), float(rot.x), float(rot.y), float(rot.z))
    problem = None
    if not all(math.isfinite(a) and abs(a) < _ABSURD for a in q):
        problem = f"non-finite or absurd quaternion (x, y, z, w) = {q[1:] + q[:1]}"
    elif (norm := math.sqrt(sum(a * a for a in q))) < _MIN_QUAT_NORM:
        problem = "zero quaternion"
    elif acc.spec.kind == "body" and not all(math.isfinite(a) and abs(a) < _ABSURD for a in p):
        problem = "non-finite or absurd position"
    if problem is not None:
        if acc.spec.kind == "imu":
            cov = getattr(msg, "orientation_covariance", None)
            if acc.msgtype == "sensor_msgs/msg/Imu" and cov is not None and cov[0] == -1:
                problem += " (orientation_covariance[0] = -1: the driver sends no orientation)"
            if not skip_bad:
                raise RosbagError(f"{where}: {problem}; --skip-bad skips such messages")
        else:
            problem += " (occluded)"
        acc.invalid.append(f"{where}: {problem}")
        q, p = (math.nan,) * 4, (math.nan,) * 3
    else:
        q = tuple(a / norm for a in q)  # type: ignore[assignment]
    acc.ns.append(ns)
    acc.q.append(q)
    acc.p.append(p)


def read_tracks(
    bags: Sequence[str | Path],
    specs: Sequence[StreamSpec],
    *,
    stamp: Stamp = "header",
    skip_bad: bool = False,
    ignore_unmapped: bool = False,
    msg_defs: Mapping[str, str] | None = None,
) -> tuple[list[Track], list[str]]:
    """Read the named streams of one ROS 2 bag or one or more ROS 1 bags.

    Parameters
    ----------
    bags : sequence of path
        A ROS 2 bag folder (or its ``.db3``/``.mcap`` file), or ROS 1 ``.bag`` files.
    specs : sequence of StreamSpec
        IMUs (in order), bodies and markers.
    stamp : {"header", "receive"}
        Time of each message: its ``header.stamp`` (messages without a header use the receive
        time, with a note) or the time the bag received it.
    skip_bad : bool
        Keep a zero or non-finite IMU quaternion as an invalid sample (counted, described in
        ``Track.invalid``) instead of raising. Invalid body or marker samples are occlusions and
        always kept so.
    ignore_unmapped : bool
        Skip (and count in a note) messages whose id value no stream asks for instead of raising.
    msg_defs : mapping, optional
        Message type -> ``.msg`` text, for types the bag carries no definition of.

    Returns
    -------
    tracks : list of Track
        In the order of ``specs``.
    notes : list of str
        Things worth telling the user (fallbacks, skipped and dropped messages).

    Raises
    ------
    RosbagError
        One line: missing topic (with the topics the bag has), missing field (with the type's
        fields), unmapped id, bad quaternion (topic, message number and stamp), ....
    """
    paths = [Path(b) for b in bags]
    _check_specs(specs, n=None)
    reader, fallback = _open_reader(paths, msg_defs)
    try:
        plans, accs, notes = _plan(reader, fallback, specs, stamp)
        conns = [c for c in reader.connections if c.topic in plans]
        for conn, recv_ns, raw in _read_messages(reader, conns, paths):
            plan = plans[conn.topic]
            plan.count += 1
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as e:  # corrupt data: rosbags raises several types
                raise RosbagError(
                    f"{_bag_of(conn, paths)}: {conn.topic} message {plan.count}: cannot decode "
                    f"{conn.msgtype} ({_one_line(e)})"
                ) from e
            header = plan.header(msg) if plan.header is not None else None
            if plan.use_header:
                ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
            else:
                ns = int(recv_ns)
            sel = ""
            if plan.id_get is not None:
                key = plan.id_get(msg)
                key = key.item() if hasattr(key, "item") else key  # numpy scalar -> Python
                sel = f" ({plan.id_field} {key!r})"
                targets = plan.by_id.get(key)
                if targets is None:
                    plan.unmapped[key] = plan.unmapped.get(key, 0) + 1
                    if ignore_unmapped:
                        continue
                    mapped = ", ".join(
                        f"{k!r} -> {'+'.join(a.spec.name for a in accs)}"
                        for k, accs in plan.by_id.items()
                    )
                    raise RosbagError(
                        f"{conn.topic} message {plan.count} at {format_ros_time(ns)}: "
                        f"{plan.id_field} {key!r} is not mapped (mapped: {mapped}); add it to "
                        "the stream's @ID_FIELD=ID list or pass --ignore-unmapped"
                    )
            else:
                targets = plan.all
            for acc in targets:
                if acc.frame_id is None and header is not None:
                    acc.frame_id = str(header.frame_id)
                _add(acc, msg, ns, plan.count, sel, skip_bad)
    finally:
        reader.close()

    for topic, plan in plans.items():
        if plan.unmapped:
            skipped = ", ".join(f"{k!r} ({n})" for k, n in sorted(plan.unmapped.items()))
            notes.append(f"{topic}: skipped messages with unmapped {plan.id_field}: {skipped}")
    tracks = []
    for acc in accs:
        tracks.append(_finish(acc, plans[acc.spec.topic], notes))
    return tracks, notes


def _finish(acc: _Acc, plan: _Topic, notes: list[str]) -> Track:
    spec = acc.spec
    if not acc.ns:
        seen = ""
        if plan.id_get is not None:
            vals = sorted(set(plan.unmapped) | {k for k, a in plan.by_id.items() if a[0].ns})
            seen = f" ({plan.id_field} values on the topic: {', '.join(map(repr, vals)) or '-'})"
        raise RosbagError(f"{spec.label}: no messages{seen}")
    ns = np.array(acc.ns, dtype=np.int64)
    if acc.stamp == "header" and not ns.any():
        raise RosbagError(
            f"{spec.label}: header.stamp is 0 in every message (the publisher does not set it); "
            "use --stamp receive"
        )
    order = np.argsort(ns, kind="stable")
    ns = ns[order]
    # Two messages with one stamp cannot both be right; keep the first received.
    keep = np.concatenate(([True], np.diff(ns) > 0))
    dup = int((~keep).sum())
    sel = order[keep]
    if dup:
        notes.append(f"{spec.label}: dropped {dup} message(s) repeating an earlier stamp")
    q = np.array(acc.q, dtype=float).reshape(-1, 4)[sel] if acc.q else None
    p = np.array(acc.p, dtype=float).reshape(-1, 3)[sel] if spec.kind != "imu" else None
    return Track(
        spec=spec,
        msgtype=acc.msgtype,
        field=acc.field,
        stamp_ns=ns[keep],
        stamp=acc.stamp,
        quat_wxyz=q if spec.kind != "marker" else None,
        p=p,
        frame_id=acc.frame_id,
        invalid=tuple(acc.invalid),
        duplicates=dup,
    )


# --------------------------------------------------------------------------------------------
# resampling and the whole import
# --------------------------------------------------------------------------------------------
def resample_tracks(
    tracks: Sequence[Track], rate_hz: float, *, max_gap: float | None = None
) -> tuple[int, pd.DataFrame]:
    """All tracks on one uniform grid over the time range they share.

    Parameters
    ----------
    tracks : sequence of Track
    rate_hz : float
        Grid rate, Hz.
    max_gap : float, optional
        Samples further apart than this are not interpolated between, s (the frames between are
        blank).

    Returns
    -------
    t0_ns : int
        ROS time of the first grid time, ns: the latest first valid sample of all tracks.
    frames : pandas.DataFrame
        ``t`` (s from ``t0_ns``, ``k / rate_hz``) and each track's columns
        (:attr:`StreamSpec.columns`); NaN where a track has no value (see
        :func:`~pcc_estimation.mocap.resample_track`).
    """
    if not rate_hz > 0:
        raise RosbagError(f"rate must be positive, got {rate_hz}")
    ranges = []
    for tr in tracks:
        okv = np.flatnonzero(tr.valid)
        if len(okv) < 2:
            raise RosbagError(f"{tr.spec.label}: fewer than two usable messages")
        ranges.append((int(tr.stamp_ns[okv[0]]), int(tr.stamp_ns[okv[-1]])))
    start = max(a for a, _ in ranges)
    end = min(b for _, b in ranges)
    if end <= start:
        origin = min(a for a, _ in ranges)
        spans = "; ".join(
            f"{tr.spec.label} {(a - origin) / 1e9:.3f}..{(b - origin) / 1e9:.3f} s"
            for tr, (a, b) in zip(tracks, ranges, strict=True)
        )
        raise RosbagError(
            f"the streams have no time in common ({spans}, from {format_ros_time(origin)})"
        )
    # The epsilon (a billionth of a frame) keeps a range of exactly k frames from losing one to
    # rounding; it is far below the 1 ns resolution of the stamps.
    n = int(math.floor((end - start) * rate_hz / 1e9 + 1e-9)) + 1
    if n < 2:
        raise RosbagError(
            f"the streams share only {(end - start) / 1e9:.3g} s: less than two frames at "
            f"{rate_hz:g} Hz"
        )
    t = np.arange(n) / rate_hz
    cols: dict[str, Array] = {"t": t}
    for tr in tracks:
        # Integer nanoseconds relative to the grid start: exact before the conversion to float.
        ts = (tr.stamp_ns - start).astype(np.float64) / 1e9
        p, q = resample_track(ts, t, p=tr.p, quat_wxyz=tr.quat_wxyz, max_gap=max_gap)
        names = tr.spec.columns
        values = ([] if p is None else list(p.T)) + ([] if q is None else list(q.T))
        cols.update(zip(names, values, strict=True))
    return start, pd.DataFrame(cols)


@dataclass(frozen=True, eq=False)
class ImportResult:
    """What :func:`import_rosbag` did.

    Attributes
    ----------
    path : Path
        The recording folder written.
    meta : Meta
        As written (with ``extra["source"]``).
    frames : pandas.DataFrame
        As written.
    t0_ns : int
        ROS time of ``t = 0``, ns.
    tracks : list of Track
    notes : list of str
    blank : dict
        Stream name -> number of frames without a value (skipped bad or occluded samples, gaps).
    """

    path: Path
    meta: Meta
    frames: pd.DataFrame
    t0_ns: int
    tracks: list[Track]
    notes: list[str]
    blank: dict[str, int]


def import_rosbag(
    bags: Sequence[str | Path],
    out_dir: str | Path,
    meta: Meta,
    specs: Sequence[StreamSpec],
    *,
    stamp: Stamp = "header",
    skip_bad: bool = False,
    ignore_unmapped: bool = False,
    max_gap: float | None = None,
    msg_defs: Mapping[str, str] | None = None,
    force: bool = False,
) -> ImportResult:
    """Read streams from ROS bag(s), resample them at ``meta.rate_hz`` and write a recording.

    Parameters
    ----------
    bags, specs, stamp, skip_bad, ignore_unmapped, msg_defs
        As for :func:`read_tracks`; ``specs`` has one IMU per segment of ``meta``.
    out_dir : path
        Recording folder to write (``meta.json``, ``frames.csv``); an existing non-empty one is
        refused unless ``force``, and it may not be one of the bags.
    meta : Meta
        Geometry, rate and calibration windows (:func:`build_meta`); ``extra["source"]`` is set
        to the bag(s), ``t0_ros`` (s) and ``t0_ros_ns``, the stamp source and the streams.
    max_gap : float, optional
        See :func:`resample_tracks`.
    force : bool
        Replace the files of an existing recording in ``out_dir``.

    Returns
    -------
    ImportResult
        The recording loads with :func:`~pcc_estimation.recording.read_recording` (with
        ``skip_bad=True`` if some IMU frames are blank).
    """
    check_output(out_dir, force=force, writes=RECORDING_FILES, inputs=bags)  # before reading
    imus = [s for s in specs if s.kind == "imu"]
    if len(imus) != meta.robot.n:
        raise RosbagError(f"{len(imus)} IMU stream(s) for {meta.robot.n} segment(s)")
    _check_specs(specs, meta.robot.n)
    tracks, notes = read_tracks(
        bags,
        specs,
        stamp=stamp,
        skip_bad=skip_bad,
        ignore_unmapped=ignore_unmapped,
        msg_defs=msg_defs,
    )
    t0_ns, frames = resample_tracks(tracks, meta.rate_hz, max_gap=max_gap)
    if frames["t"].iloc[-1] < meta.calibration.straight_until:
        notes.append(
            f"calibration.straight_until ({meta.calibration.straight_until:g} s) is after the "
            f"last frame ({frames['t'].iloc[-1]:g} s)"
        )
    blank = {tr.spec.name: int(frames[tr.spec.columns[-1]].isna().sum()) for tr in tracks}
    frame_ids = {tr.frame_id for tr in tracks if tr.spec.kind != "imu" and tr.frame_id}
    if len(frame_ids) > 1:
        notes.append(
            f"motion-capture streams are in different frames ({', '.join(sorted(frame_ids))}); "
            "all are taken as W"
        )
    source = {
        "rosbag": [str(b) for b in bags],
        "t0_ros": t0_ns / 1e9,
        "t0_ros_ns": t0_ns,
        "stamp": stamp,
        "streams": {
            tr.spec.name: {
                "spec": tr.spec.text(),
                "type": tr.msgtype,
                "field": tr.field,
                "stamp": tr.stamp,
                **({"frame_id": tr.frame_id} if tr.frame_id is not None else {}),
                "messages": len(tr.stamp_ns),
                "invalid": len(tr.invalid),
            }
            for tr in tracks
        },
    }
    meta = Meta(
        rate_hz=meta.rate_hz,
        robot=meta.robot,
        calibration=meta.calibration,
        name=meta.name or Path(bags[0]).stem,
        units=meta.units,
        extra={**meta.extra, "source": source},
    )
    # Validate before writing, so a bad import leaves no folder behind.
    Recording.from_frames(meta, frames, skip_bad=True, source=str(Path(out_dir) / "frames.csv"))
    path = write_recording(out_dir, meta, frames, force=force)
    return ImportResult(path, meta, frames, t0_ns, tracks, notes, blank)
