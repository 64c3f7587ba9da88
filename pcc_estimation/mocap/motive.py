"""OptiTrack Motive CSV exports (Motive 1.x, 2.x and 3.x): rigid bodies in W, in metres.

What Motive writes (OptiTrack's "Data Export: CSV" pages for Motive 2.x and 3.x, and exports of
each version):

- A metadata row of key, value pairs: ``Format Version`` (the export format: 1.1x-1.21 from
  Motive 1.x, 1.21-1.23 from 2.x, 1.24 and later from 3.x), ``Take Name``, ``Capture Frame
  Rate``, ``Export Frame Rate``, ``Capture Start Time``, ``Total Frames in Take``,
  ``Total Exported Frames``, ``Rotation Type`` (``Quaternion`` or an Euler order such as
  ``XYZ``), since Motive 2 also ``Length Units`` (``Meters``, ``Centimeters`` or
  ``Millimeters``, the export dialog's choice) and ``Coordinate Space``. Then a blank row.
- Header rows, one cell per data column: the type (``Rigid Body``, ``Rigid Body Marker``,
  ``Marker``, ``Bone``, ...), the name, the ID, in Motive 3 sometimes ``Parent``, the category
  (``Rotation``, ``Position``, ``Mean Marker Error``, ``Marker Quality``) and the axis row
  ``Frame, Time (Seconds), X, Y, Z, W, X, Y, Z, ...`` (Motive 1.x: ``Frame, Time``; Motive 3 can
  add a ``TimeCode`` column). Motive 2 and 3 label the rows in the second cell (``,Type,...``,
  ``,Name,...``, ``,ID,...``); Motive 1.x leaves the labels blank (``,,Rigid Body,...``), so
  the rows are told by what they hold here.
- One row per frame. An occluded body has blank cells, and a row may stop early.

Conversions at this boundary:

- Positions (and the mean marker error) are scaled from ``Length Units`` to metres. An export
  without the key (Motive 1.x) is in metres, Motive 1.x's only unit.
- Quaternions are ``X, Y, Z, W`` there and become ``(w, x, y, z)``.
- Euler angles are degrees, applied in the order ``Rotation Type`` names about the *rotating*
  axes (intrinsic): NaturalPoint's knowledge-base article "Changes in Motive's Reported Euler
  Angles" (help.naturalpoint.com/kb/articles/changes-in-motive-s-reported-euler-angles): since
  Motive 1.6 "the relative Euler angle order of XYZ means the rigid body is first rotated about
  the X axis, then the new Y axis and finally the new Z axis", right-handed, and the export's
  order is selectable; before 1.6 exports were always global (extrinsic) YZX. ``XYZ`` is
  therefore ``R = Rx(x) Ry(y) Rz(z)``, scipy's ``Rotation.from_euler("XYZ", ...)`` (upper case:
  intrinsic). The angle columns are taken by their axis labels, whatever their order.
- Motive's world is Y-up by default; ``up_axis="y"`` turns it into the project's Z-up world
  (``x, -z, y``).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from itertools import permutations
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..recording import RecordingError
from .tracks import RigidBody

__all__ = ["LENGTH_UNITS", "MotiveExport", "read_motive_export", "read_motive_csv"]

Array = NDArray[np.float64]
# Motive Y-up -> project Z-up: p_W = _Y_UP @ p_motive
_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: Motive's ``Length Units`` and their size, m.
LENGTH_UNITS = {"Meters": 1.0, "Centimeters": 0.01, "Millimeters": 0.001}
_EULER_ORDERS = {"".join(o) for o in permutations("XYZ")}
# What a type row holds: told apart from a name row in Motive 1.x's unlabelled header.
_TYPES = {
    "Rigid Body",
    "Rigid Body Marker",
    "Marker",
    "Bone",
    "Bone Marker",
    "Skeleton",
    "Skeleton Marker",
    "Trained Markerset",
    "Trained Markerset Marker",
    "Force Plate",
}
_LABELS = ("Type", "Name", "ID", "Parent")
_HEADER_SEARCH = 16  # header rows are the first few; a data file is not searched further


@dataclass(frozen=True, eq=False)
class MotiveExport:
    """A Motive CSV export (:func:`read_motive_export`).

    Attributes
    ----------
    bodies : dict of str to RigidBody
        Rigid bodies by name, in the export's order; positions in m.
    metadata : dict of str to str
        The metadata row's key, value pairs (empty without one).
    length_units : str
        The unit the export's lengths were in (a key of :data:`LENGTH_UNITS`).
    rotation_type : str
        ``"Quaternion"`` or the Euler order (``"XYZ"``, ...).
    layout : str
        ``"labelled"`` (Motive 2 and 3: ``,Type,...``) or ``"unlabelled"`` (Motive 1.x).
    """

    bodies: dict[str, RigidBody]
    metadata: dict[str, str]
    length_units: str
    rotation_type: str
    layout: str

    def describe(self) -> str:
        """One line: what was read and how it was converted."""
        version = self.metadata.get("Format Version", "?")
        return (
            f"{len(self.bodies)} rigid bod{'y' if len(self.bodies) == 1 else 'ies'} "
            f"({', '.join(self.bodies)}), export format {version} ({self.layout} header), "
            f"lengths in {self.length_units}, rotations as {self.rotation_type}"
        )


def read_motive_csv(
    path: str | Path, up_axis: str = "y", length_units: str | None = None
) -> dict[str, RigidBody]:
    """Rigid bodies of a Motive CSV export, by name (:func:`read_motive_export`)."""
    return read_motive_export(path, up_axis, length_units).bodies


def read_motive_export(
    path: str | Path, up_axis: str = "y", length_units: str | None = None
) -> MotiveExport:
    """Read a Motive CSV export of any version (module docstring).

    Parameters
    ----------
    path : str or Path
        The export.
    up_axis : {"y", "z"}
        Motive's up axis when it was exported.
    length_units : str, optional
        The unit of an export whose header does not say (a key of :data:`LENGTH_UNITS`);
        default Meters. One that contradicts the header is refused.

    Returns
    -------
    MotiveExport

    Raises
    ------
    RecordingError
        One line naming the file (row, column) and what is wrong.
    """
    path = Path(path)
    if up_axis not in ("y", "z"):
        raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
    rows = _read_rows(path)
    meta = _metadata(rows)
    units = _units(meta, length_units, path)
    header = _header(rows, path)
    data = [r for r in rows[header.axis_row + 1 :] if any(c.strip() for c in r)]
    if not data:
        raise RecordingError(f"{path}: no data rows after the header")
    columns = _body_columns(header, path)
    rotation = _rotation_type(meta, columns, path)
    needed = sorted({header.time_col, *(c for cols in columns.values() for c in cols.values())})
    table = _numbers(data, needed, header.axis_row, path)
    t = table[:, needed.index(header.time_col)]
    _check_times(t, header.axis_row, header.time_col, path)
    conv = _Y_UP if up_axis == "y" else np.eye(3)
    scale = LENGTH_UNITS[units]
    bodies = {
        name: _rigid_body(name, cols, table, needed, t, conv, scale, rotation, path)
        for name, cols in columns.items()
    }
    return MotiveExport(bodies, meta, units, rotation, header.layout)


def _read_rows(path: Path) -> list[list[str]]:
    """Every row of the export as text; unreadable files are a :class:`RecordingError`."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return list(csv.reader(fh))
    except OSError as e:
        raise RecordingError(f"{path}: cannot read ({e})") from None
    except UnicodeDecodeError as e:
        raise RecordingError(f"{path}: not UTF-8 text (byte at offset {e.start})") from None
    except csv.Error as e:
        raise RecordingError(f"{path}: malformed CSV ({e})") from None


def _metadata(rows: list[list[str]]) -> dict[str, str]:
    """The first row's key, value pairs when it is Motive's metadata row, else empty."""
    if not rows or not rows[0] or rows[0][0].strip() != "Format Version":
        return {}
    cells = [c.strip() for c in rows[0]]
    return {cells[i]: cells[i + 1] if i + 1 < len(cells) else "" for i in range(0, len(cells), 2)}


def _units(meta: dict[str, str], given: str | None, path: Path) -> str:
    """The export's length unit: the header's, else ``given``, else Meters."""
    if given is not None and given not in LENGTH_UNITS:
        raise ValueError(f"length_units must be one of {sorted(LENGTH_UNITS)}, got {given!r}")
    said = meta.get("Length Units")
    if said is None:
        return given or "Meters"
    unit = next((u for u in LENGTH_UNITS if u.lower() == said.lower()), None)
    if unit is None:
        raise RecordingError(
            f"{path}: row 1: unknown Length Units {said!r} (Motive writes "
            f"{', '.join(LENGTH_UNITS)})"
        )
    if given is not None and given != unit:
        raise RecordingError(
            f"{path}: row 1: the export says Length Units {unit}, not the {given} asked for"
        )
    return unit


@dataclass(frozen=True)
class _Header:
    axis_row: int
    time_col: int
    layout: str
    types: list[str]
    names: list[str]
    cats: list[str]
    axes: list[str]


def _label(row: list[str]) -> str | None:
    """``Type``/``Name``/``ID``/``Parent`` when the row is labelled so (first or second cell)."""
    for cell in row[:2]:
        if cell.strip() in _LABELS:
            return cell.strip()
    return None


def _header(rows: list[list[str]], path: Path) -> _Header:
    """The header rows, each padded to the axis row's width (a row that stops early is blank to
    the end). Labelled rows are found by their label, Motive 1.x's unlabelled ones by content:
    the type row holds only type names, the name row follows it, the category row is the one
    above the axis row."""
    axis_row = next(
        (i for i, r in enumerate(rows[:_HEADER_SEARCH]) if r and r[0].strip().lower() == "frame"),
        None,
    )
    if axis_row is None:
        raise RecordingError(
            f"{path}: not a Motive CSV export (no 'Frame, Time' row in the first "
            f"{_HEADER_SEARCH} rows)"
        )
    axis = [c.strip() for c in rows[axis_row]]
    width = len(axis)

    def padded(i: int) -> list[str]:
        return [c.strip() for c in rows[i][:width]] + [""] * (width - len(rows[i]))

    time_col = next((c for c, a in enumerate(axis) if a.lower().startswith("time")), None)
    if time_col is None:
        raise RecordingError(
            f"{path}: row {axis_row + 1}: no 'Time' column beside 'Frame' in the axis row"
        )
    above = range(1 if _metadata(rows) else 0, axis_row - 1)
    labelled = {_label(rows[i]): i for i in above if _label(rows[i])}
    if "Type" in labelled:
        layout = "labelled"
        type_row = labelled["Type"]
        name_row = labelled.get("Name")
    else:
        layout = "unlabelled"
        type_row = next((i for i in above if _is_type_row(rows[i])), None)
        name_row = None if type_row is None else type_row + 1
    if type_row is None:
        raise RecordingError(
            f"{path}: not a Motive CSV export (no type row naming Rigid Body, Marker, ... "
            f"columns above the 'Frame' row {axis_row + 1})"
        )
    if name_row is None or name_row >= axis_row - 1:
        raise RecordingError(f"{path}: no name row below the type row {type_row + 1}")
    return _Header(
        axis_row,
        time_col,
        layout,
        padded(type_row),
        padded(name_row),
        padded(axis_row - 1),
        axis,
    )


def _is_type_row(row: list[str]) -> bool:
    cells = {c.strip() for c in row[2:]} - {""}
    return bool(cells) and cells <= _TYPES


def _body_columns(h: _Header, path: Path) -> dict[str, dict[str, int]]:
    """Rigid body name -> ``{"Rotation_X": column, ...}``, in the export's order."""
    bodies: dict[str, dict[str, int]] = {}
    for c in range(len(h.axes)):
        if h.types[c] != "Rigid Body" or c == h.time_col:
            continue
        if not h.names[c]:
            raise RecordingError(
                f"{path}: column {c + 1} is a rigid body column without a name in the name row"
            )
        bodies.setdefault(h.names[c], {})[f"{h.cats[c]}_{h.axes[c]}"] = c
    if not bodies:
        raise RecordingError(f"{path}: no rigid body in the export, {_what_it_has(h)}")
    return bodies


def _what_it_has(h: _Header) -> str:
    """What an export without rigid bodies holds instead, for the one-line error."""
    kinds: dict[str, list[str]] = {}
    for c in range(len(h.axes)):
        if h.types[c] and c != h.time_col:
            names = kinds.setdefault(h.types[c], [])
            if h.names[c] not in names:
                names.append(h.names[c])
    if not kinds:
        return "no data columns at all after Frame and Time"
    parts = []
    for kind, names in kinds.items():
        shown = ", ".join(repr(n) for n in names[:3]) + (", ..." if len(names) > 3 else "")
        parts.append(f"{len(names)} {kind} ({shown})")
    return (
        f"only {'; '.join(parts)}; export with Rigid Bodies enabled in Motive's CSV export options"
    )


def _rotation_type(meta: dict[str, str], columns: dict[str, dict[str, int]], path: Path) -> str:
    """``Quaternion`` or an Euler order: the header's ``Rotation Type``, else from the columns
    (a ``W`` column: quaternions; Euler angles without the order are refused)."""
    said = meta.get("Rotation Type")
    if said is None:
        if all("Rotation_W" in cols for cols in columns.values()):
            return "Quaternion"
        raise RecordingError(
            f"{path}: rotations without a W column and no Rotation Type in the header: the "
            "Euler order is unknown (export with Rotation Type: Quaternion)"
        )
    if said == "Quaternion" or said.upper() in _EULER_ORDERS:
        return said if said == "Quaternion" else said.upper()
    raise RecordingError(
        f"{path}: row 1: unknown Rotation Type {said!r} (Quaternion or an order such as XYZ)"
    )


def _numbers(data: list[list[str]], cols: list[int], axis_row: int, path: Path) -> Array:
    """The ``cols`` of the data rows as floats, shape (rows, len(cols)); blank cells
    (occlusions) and cells a short row lacks are NaN."""
    table = np.full((len(data), len(cols)), np.nan)
    for r, row in enumerate(data):
        for k, c in enumerate(cols):
            cell = row[c].strip() if c < len(row) else ""
            if cell:
                try:
                    table[r, k] = float(cell)
                except ValueError:
                    raise RecordingError(
                        f"{path}: row {axis_row + r + 2}, column {c + 1}: not a number ({cell!r})"
                    ) from None
    return table


def _check_times(t: Array, axis_row: int, col: int, path: Path) -> None:
    """Frame times must be there and strictly increasing (resampling needs it)."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise RecordingError(f"{path}: row {axis_row + bad[0] + 2}, column {col + 1}: no time")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        r = back[0] + 1
        raise RecordingError(
            f"{path}: row {axis_row + r + 2}, column {col + 1}: time {t[r]:g} s does not "
            f"increase (previous row {t[r - 1]:g} s)"
        )


def _rigid_body(
    name: str,
    cols: dict[str, int],
    table: Array,
    needed: list[int],
    t: Array,
    conv: Array,
    scale: float,
    rotation: str,
    path: Path,
) -> RigidBody:
    """One body's track in W, m (``conv``: Motive's axes to W); NaN rows where occluded."""
    axes = "XYZW" if rotation == "Quaternion" else rotation
    need = [f"Rotation_{a}" for a in axes] + [f"Position_{a}" for a in "XYZ"]
    if not all(k in cols for k in need):
        what = "quaternion" if rotation == "Quaternion" else f"{rotation} Euler angle"
        raise RecordingError(
            f"{path}: rigid body {name!r} lacks {what} rotation or position columns "
            f"(the Rotation Type is {rotation})"
        )

    def column(key: str) -> Array:
        return table[:, needed.index(cols[key])]

    rot = np.stack([column(f"Rotation_{a}") for a in axes], axis=1)
    p = np.stack([column(f"Position_{a}") for a in "XYZ"], axis=1) * scale @ conv.T
    ok = np.isfinite(rot).all(axis=1) & np.isfinite(p).all(axis=1)
    quat = np.full((len(t), 4), np.nan)
    if ok.any():
        from scipy.spatial.transform import Rotation  # here: scipy.spatial takes 0.5 s

        if rotation == "Quaternion":
            R = Rotation.from_quat(rot[ok]).as_matrix()
        else:
            R = Rotation.from_euler(rotation, rot[ok], degrees=True).as_matrix()
        quat[ok] = Rotation.from_matrix(conv @ R @ conv.T).as_quat(
            canonical=True, scalar_first=True
        )
    p[~ok] = np.nan
    err = None
    if "Mean Marker Error_" in cols:
        err = column("Mean Marker Error_") * scale
    return RigidBody(name, t, p, quat, str(path), err)
