"""Shared test fixtures and the tolerances every test uses (one place, tight)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

#: Reference values must be reproduced to this (absolute, per entry).
TOL_VECTORS = 1e-9
#: Analytic vs numerical derivatives (central differences, step 1e-6).
TOL_JACOBIAN = 1e-7
# The frame factor vectorised over the IMUs against IMU by IMU: the chain's products associate
# differently (rounding only).
TOL_FRAME_FACTOR = 1e-12
#: Noise-free estimation must be exact to this, rad.
TOL_EXACT = 1e-9
#: Importers: a value whose stamp lies on the frame grid is reproduced to this (float rounding
#: only), and interpolation between stamps matches scipy's Slerp / numpy's interp to this.
TOL_IMPORT = 1e-12
#: ... and after the round trip through frames.csv (12 significant digits).
TOL_CSV = 1e-11
#: The shipped example lab log against the simulation it was written from: its fields are
#: rounded (quaternions to 1e-9, positions to 1e-4 mm, encoder volts to 1e-7 V = 2e-8 m).
TOL_EXAMPLE_LOG = 1e-7
#: A single-frame (scalar) form of the model against its batch form: rounding only.
TOL_TWINS = 1e-14
#: Estimates after a restructuring equal the stored golden ones to this (rad, m; issue 13).
TOL_GOLDEN = 1e-9
#: A live run's estimates against ``pcc reprocess`` of its recording (CSV round trip of both).
TOL_LIVE_REPROCESS = 1e-9
#: IMUs made from motion capture (``pcc simulate --from-mocap``): an estimator's mean tip error
#: on them, against the motion capture, within this of its error on the simulated original's
#: IMUs, % of the length (issue 15).
TOL_FROM_MOCAP_PCT = 0.2
#: ... and the rigid bodies' marker offsets removed to this, deg (motion capture's 0.05 deg
#: noise averaged over the straight window, which a found one may end a frame late).
TOL_MARKER_OFFSET_DEG = 0.2
#: --from-mocap's repaired labelling flip against the true orientation, deg: the flip is
#: estimated from the jumps between frames, so it carries their motion and noise.
TOL_FROM_MOCAP_REPAIR_DEG = 1.0
#: ... and segment lengths measured from the chords of the straight window to this, m (0.2 mm
#: position noise).
TOL_CHORD_LENGTH_M = 5e-4
#: Tip error a torsion-free arm may lose to the adaptive torsion level, % of the length (issue 15).
TOL_TORSION_FREE_PCT = 0.01
#: The adapted torsion level against the true torsion's std, relative (a 30 s running estimate).
TOL_TORSION_LEVEL = 0.35

#: A copy of ``shared/testvectors/pcc_vectors.json`` ships with the tests so a plain clone can
#: run them; ``test_kinematics`` checks the copy against the shared original when it is beside us.
VECTORS = Path(__file__).parent / "data" / "pcc_vectors.json"
SHARED_VECTORS = Path(__file__).resolve().parents[2] / "shared" / "testvectors" / "pcc_vectors.json"


@pytest.fixture(scope="session")
def vectors() -> dict:
    """The reference values of ``shared/testvectors/pcc_vectors.json``."""
    return json.loads(VECTORS.read_text())


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator (each test gets the same stream)."""
    return np.random.default_rng(20261213)


#: A Motive export read back: its six decimals in the export's length unit, per metre of that
#: unit (m), and in its quaternion or Euler angles (deg).
TOL_MOTIVE_PER_UNIT = 1e-6
TOL_MOTIVE_DEG = 2e-3
#: A repaired flip against the truth: one 120 Hz sample's motion of the simulated arm, deg.
TOL_FLIP_REPAIR_DEG = 0.5
#: Board twists self-calibrated from ordinary motion against the truth (differences between
#: neighbours without tendons; absolute with them), deg (issue 15).
TOL_SELF_TWIST_DEG = 1.0
#: ... and the tip error after it above that after a declared calibration (bends), % of length.
TOL_SELF_TIP_PCT = 0.1

#: A value sent through a ``pcc-imu-frame/1`` comes back within this many of its LSBs (half an
#: LSB of rounding, plus float rounding of the scale).
TOL_FRAME_LSB = 0.5 + 1e-9
#: A value read back from a rerun .rrd against the estimate it was logged from: rerun stores
#: positions as float32 (a 0.75 m arm: ~6e-8 m of rounding); scalars are float64.
TOL_RRD_POSITION_M = 1e-6
TOL_RRD_SCALAR = 1e-12
#: The smoother's batch mode on overlapping chunks against the one-piece solve: the largest
#: difference of q and drift in units of the one-piece std (the overlap's readings decide the
#: chunk's start, not exactly the same as the whole past; issue 17).
TOL_CHUNK_STD = 0.25
#: The smoother's batch (whole recording or chunks) solved as a numpy window against the same
#: graph on gtsam (other elimination, Cholesky of the normal equations; measured 1e-14).
TOL_BANDED = 1e-10
# The smoother's numpy window against gtsam on the same factors (tests/test_smoother_window.py):
# the optimum per variable, rad (both solved to convergence: rounding of two solvers); the
# newest frame's covariance, relative; and the live windows' estimates apart in their own std
# (measured at most 0.18 at 100 Hz, 0.11 at 20 Hz).
TOL_WINDOW_OPTIMUM = 1e-9
TOL_WINDOW_COV = 1e-6
TOL_WINDOW_VS_ISAM2_STD = 0.25
