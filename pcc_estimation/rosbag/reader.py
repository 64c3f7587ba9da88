"""Reading the named streams of a bag into :class:`Track`: opening, planning the topics, the
messages and the checks against damaged bags.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..recording import (
    ABSURD,
)
from ..schema import MIN_QUAT_NORM
from .messages import (
    _fields,
    _getter,
    _id_parser,
    _node_name,
    _pose_parts,
    _resolve,
    _value_field,
    format_ros_time,
)
from .specs import Array, RosbagError, Stamp, StreamSpec, _check_specs

# Same thresholds as the recording reader: a value this large is absurd (bad input).
_ABSURD = ABSURD["value"]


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
    elif (norm := math.sqrt(sum(a * a for a in q))) < MIN_QUAT_NORM:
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
            _take(reader, plans[conn.topic], conn, recv_ns, raw, paths, skip_bad, ignore_unmapped)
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


def _take(
    reader: AnyReader,
    plan: _Topic,
    conn: Any,
    recv_ns: int,
    raw: bytes,
    paths: Sequence[Path],
    skip_bad: bool,
    ignore_unmapped: bool,
) -> None:
    """Decode one message of a planned topic and append its value to the streams it feeds."""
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
                return
            mapped = ", ".join(
                f"{k!r} -> {'+'.join(a.spec.name for a in accs)}" for k, accs in plan.by_id.items()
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
