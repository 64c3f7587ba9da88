"""Read, validate and write ``pcc-recording/1`` folders (``shared/recording-format.md``).

A recording is a folder with ``meta.json`` (geometry, rate, calibration windows) and ``frames.csv``
(one row per frame). :func:`read_recording` turns it into a typed :class:`Recording`; every problem
in the input raises :class:`RecordingError` with one line naming the file, the row and the column,
unless ``skip_bad=True``, in which case bad rows are kept in place (so outputs stay aligned with the
input), marked invalid, counted and described in :attr:`Recording.bad_rows`.

Only the columns the project reads (:func:`read_column`: ``t``, the IMU, motion-capture, truth,
target and tendon columns of the format) must hold numbers; every other column is carried
through untouched, text included. A number the project reads must also be plausible: finite and
below :data:`ABSURD` in magnitude for its kind (``1e308`` is bad input, not a value to square).

The package: :mod:`.checks` (:class:`RecordingError`, the plausibility limits, the quaternion
faults, the columns read), :mod:`.meta` (``meta.json``: :class:`Meta` and its parts,
:func:`read_meta`), :mod:`.frames` (``frames.csv``: :class:`Recording`, :func:`read_recording`,
:func:`write_recording`), :mod:`.chunks` (``frames.csv`` read and validated in chunks of rows,
the same checks and messages: :class:`FrameChunks`), :mod:`.mocap_only` (motion capture
without IMUs, read only to synthesise IMUs from it: :func:`read_mocap_recording`). Every
public name is importable from ``pcc_estimation.recording``.
"""

from __future__ import annotations

from ..schema import FORMAT
from .checks import (
    ABSURD,
    MC_BODY,
    MC_MARKER,
    QUAT_FAULTS,
    RECORDING_FILES,
    RecordingError,
    absurd,
    check_body,
    imu_columns,
    quaternion_faults,
    quaternions_good_single,
    read_column,
)
from .chunks import CHUNK_ROWS, FrameChunks
from .frames import BadRow as BadRow
from .frames import Recording, read_recording, write_recording
from .meta import (
    BendWindow,
    CalibrationSpec,
    Meta,
    RobotSpec,
    SegmentSpec,
    TendonSpec,
    read_meta,
)
from .meta import _parse_meta as _parse_meta
from .mocap_only import MocapRecording, read_mocap_recording

__all__ = [
    "FORMAT",
    "RECORDING_FILES",
    "RecordingError",
    "TendonSpec",
    "SegmentSpec",
    "RobotSpec",
    "BendWindow",
    "CalibrationSpec",
    "Meta",
    "Recording",
    "FrameChunks",
    "CHUNK_ROWS",
    "read_meta",
    "read_recording",
    "write_recording",
    "MocapRecording",
    "read_mocap_recording",
    "imu_columns",
    "quaternion_faults",
    "quaternions_good_single",
    "QUAT_FAULTS",
    "read_column",
    "MC_BODY",
    "MC_MARKER",
    "check_body",
    "absurd",
    "ABSURD",
]
