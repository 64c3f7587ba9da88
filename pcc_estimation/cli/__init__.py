"""The ``pcc`` command line: :mod:`.main` assembles the parser from one module per verb (each
with its ``add_parser`` and ``run``) and holds the one error policy; :mod:`.common` what the
verbs share. The device wiring of ``pcc live`` and ``pcc control`` is in
:mod:`pcc_estimation.devices`.

The names below stay importable from ``pcc_estimation.cli`` (the console script, scripts and
the tests use them).
"""

from __future__ import annotations

from ..blas import single_blas_thread

# Before numpy loads (it reads the variables then): one BLAS thread (pcc_estimation.blas).
single_blas_thread()

# The names of the module this package was (pcc_estimation/cli.py), kept importable.
# ruff: noqa: F401, E402
from ..devices import DEFAULT_MAX_BEND_DEG
from ..devices import limited as _limited
from ..devices import tendon_limits as _tendon_limits
from .bench import run as cmd_bench
from .calibrate import run as cmd_calibrate
from .common import (
    DEFAULT_SCENARIO,
    SIM_BUS_STATE_ENV,
    STREAMED_FILES,
    CliError,
    _check_output,
    _describe_mounting,
    _estimator,
    _load,
    _meta_params,
    _parse_kv,
    _route_params,
)
from .compare import COMPARE_COLUMNS, _unique_labels
from .compare import run as cmd_compare
from .control import run as cmd_control
from .evaluate import run as cmd_evaluate
from .import_mocap import run as cmd_import_mocap
from .import_rosbag import run as cmd_import_rosbag
from .import_table import run as cmd_import_table
from .live import run as cmd_live
from .main import build_parser, main
from .reprocess import run as cmd_reprocess
from .simulate import run as cmd_simulate

__all__ = ["main", "build_parser"]
