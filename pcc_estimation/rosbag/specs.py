"""Stream specifications ``TOPIC[:FIELD][@ID_FIELD=ID[,ID...]]`` (``--imu``, ``--mocap``,
``--marker``) and the import's error type.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .. import schema
from ..recording import (
    MC_BODY,
    MC_MARKER,
    RecordingError,
    imu_columns,
)

Array = NDArray[np.float64]
Kind = Literal["imu", "body", "marker"]
Stamp = Literal["header", "receive"]

# TOPIC[:FIELD][@ID_FIELD=IDS]; ROS names cannot contain ':', '@' or '='.
_SPEC = re.compile(r"^(?P<topic>[^:@=\s]+)(?::(?P<field>[^@]*))?(?:@(?P<idf>[^=]+)=(?P<ids>.*))?$")


class RosbagError(RecordingError):
    """Bad input to a ROS bag import; ``str()`` is one line."""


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
        pos = schema.mc_position(self.name)
        return pos + schema.mc_quat(self.name) if self.kind == "body" else pos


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
