"""Live estimation: IMU stream -> calibration -> estimator, recorded as it runs.

The loop reads frames from an :class:`~pcc_estimation.drivers.imu.ImuStream`, calibrates from
the first ``calibration_s`` seconds (the robot must be straight and still), then estimates every
frame. The recording (``frames.csv`` + ``meta.json``) and the estimates (``estimates.csv``, the
estimate format) are written and flushed frame by frame. Calibration frames are estimated too,
once the calibration is known, so the live estimates equal ``pcc reprocess`` of the recording
with the same estimator, frame for frame.

Reporting (rate, latency, drift) never blocks the loop: it is throttled to once per
``report_every`` seconds, and the loop says when it falls behind (a frame older than one frame
interval when its estimate is ready, or several frames read at once).

One bad report never stops a run. A zero, non-finite or absurd quaternion (the one check,
:func:`~pcc_estimation.recording.quaternion_faults`, that the recording reader applies too) is
recorded as received, counted for its IMU and warned about once per IMU; that frame's estimate
is NaN and marked invalid while the estimator keeps its state, so ``pcc reprocess --skip-bad`` of
the recording gives the same rows. The calibration window leaves such frames out (as
``--skip-bad`` does). A board reset (counter and clock back to zero) is warned about and
bridged by one frame interval, so time stays strictly increasing. Memory stays flat however
long the run: latency statistics are bounded (:class:`LatencyStats`), nothing else is kept per
frame.

Modules: :mod:`.loop` (the run: :func:`run_live`, :class:`LiveConfig`, :class:`LiveRun`),
:mod:`.frames` (stream clock, raw-mode filters), :mod:`.stats`, :mod:`.report` (status lines and
warnings), :mod:`.shape_loop` (closed-loop control on the estimates), :mod:`.truth` (a
simulated run's truth, recorded beside each frame).
"""

from .frames import RawOrientations, StreamClock
from .loop import LiveConfig, LiveRun, run_live
from .shape_loop import ShapeLoop
from .stats import LatencyStats, LiveStats
from .truth import FrameTruth

__all__ = [
    "FrameTruth",
    "LatencyStats",
    "LiveConfig",
    "LiveRun",
    "LiveStats",
    "RawOrientations",
    "ShapeLoop",
    "StreamClock",
    "run_live",
]
