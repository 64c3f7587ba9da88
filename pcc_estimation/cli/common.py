"""What the verbs of ``pcc`` share: parameter parsing and routing, loading a recording with its
notes, the output check, the shared options and the help texts."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..argtypes import id_list
from ..calibration import CALIBRATION_METHODS, GAUGE_FIRST
from ..errors import PccError
from ..estimators import (
    ESTIMATORS,
    ParameterError,
    check_estimator_params,
    make_estimator,
    parameter_help,
    parameter_names,
)
from ..recording import Recording, RecordingError, read_recording

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "DEFAULT_SCENARIO",
    "SIM_BUS_STATE_ENV",
    "STREAMED_FILES",
    "CliError",
    "add_calibration_method",
    "add_common",
    "add_force",
    "motor_ids",
]

DEFAULT_SCENARIO = "seed-static"

#: The files pcc live and pcc control stream into a recording (started anew with --force).
STREAMED_FILES = ("frames.csv", "estimates.csv")

#: Environment variable naming a file where the emulated Dynamixel bus of ``--sim`` keeps every
#: motor's torque state (``EmulatedDynamixelBus``'s ``state_file``), for tests and scripts.
SIM_BUS_STATE_ENV = "PCC_SIM_BUS_STATE"

#: ``type=`` of ``--motor-ids``: Dynamixel protocol 2.0 IDs are 0..252 (253 and up are reserved
#: or broadcast).
motor_ids = id_list(0, 252)


class CliError(PccError):
    """A user-facing error: printed as one line, exit status 2."""


# --------------------------------------------------------------------------------------------
# estimator parameters
# --------------------------------------------------------------------------------------------
def _parse_kv(pairs: list[str] | None) -> dict[str, str]:
    """``--param KEY=VALUE`` options as a dict (a KEY given twice is an error)."""
    out: dict[str, str] = {}
    for p in pairs or []:
        k, sep, v = p.partition("=")
        if not sep or not k.strip():
            raise CliError(f"--param expects KEY=VALUE, got {p!r}")
        if k.strip() in out:
            raise CliError(f"--param {k.strip()} given twice")
        out[k.strip()] = v.strip()
    return out


def _route_params(names: list[str], params: dict[str, str]) -> dict[str, dict[str, str]]:
    """Each ``--param KEY=VALUE`` for every estimator of ``names`` that has KEY; a KEY that
    none has is an error listing the valid ones."""
    routed: dict[str, dict[str, str]] = {n: {} for n in names}
    for key, value in params.items():
        owners = [n for n in names if key in parameter_names(n)]
        if not owners:
            valid = sorted({k for n in names for k in parameter_names(n)})
            raise CliError(
                f"--param {key}: {', '.join(names)} ha{'s' if len(names) == 1 else 've'} "
                f"no parameter {key!r} (valid: {', '.join(valid)})"
            )
        for n in owners:
            routed[n][key] = value
    return routed


def _meta_params(name: str, rec: Recording) -> dict[str, Any]:
    """Estimator ``name``'s parameters in the recording's ``meta.json`` (``"estimators":
    {name: {key: value}}``), checked: a bad section, estimator name or value is one line
    naming meta.json, the estimator and the key."""
    section = rec.meta.extra.get("estimators")
    if section is None:
        return {}
    src = Path(rec.source)
    path = src.parent / "meta.json" if src.name == "frames.csv" else "meta.json"
    if not isinstance(section, dict):
        raise CliError(
            f"{path}: estimators must be an object {{estimator: {{parameter: value}}}}, "
            f"got {json.dumps(section)}"
        )
    unknown = [k for k in section if k not in ESTIMATORS]
    if unknown:
        raise CliError(
            f"{path}: estimators: unknown estimator {unknown[0]!r} "
            f"(choose from {', '.join(ESTIMATORS)})"
        )
    values = section.get(name, {})
    if not isinstance(values, dict):
        raise CliError(
            f"{path}: estimators.{name} must be an object {{parameter: value}}, "
            f"got {json.dumps(values)}"
        )
    return check_estimator_params(name, values, f"{path}: estimators.{name}", strict=True)


def _estimator(name: str, params: dict[str, Any], rec: Recording | None = None):
    """Build an estimator; parameters from ``meta.json`` ("estimators": {name: {...}}) first,
    then the command line's ``--param``, each checked against its declared range."""
    try:
        merged = _meta_params(name, rec) if rec is not None else {}
        merged.update(check_estimator_params(name, params))
        return make_estimator(name, **merged)
    except ParameterError as e:
        raise CliError(str(e)) from None


# --------------------------------------------------------------------------------------------
# recordings in, outputs out
# --------------------------------------------------------------------------------------------
def _load(path: str, skip_bad: bool) -> Recording:
    """Read a recording; its notes and skipped rows reported on stderr, one line each."""
    rec = read_recording(path, skip_bad=skip_bad)
    for note in rec.notes:
        print(f"pcc: note: {note}", file=sys.stderr)
    if rec.bad_rows:
        first = "; ".join(str(b) for b in rec.bad_rows[:3])
        more = f" (+{len(rec.bad_rows) - 3} more)" if len(rec.bad_rows) > 3 else ""
        print(
            f"pcc: skipped {len(rec.bad_rows)} bad row(s) of {len(rec)} in {rec.source}: "
            f"{first}{more}",
            file=sys.stderr,
        )
    return rec


def _read_estimates(path: str | Path, rec: Recording) -> pd.DataFrame:
    """An estimate CSV of ``rec`` (pcc reprocess, compare, live --record), checked against it;
    an unreadable file or one of another recording is one line naming the file."""
    import pandas as pd

    from ..evaluation import check_estimates

    try:
        est = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise CliError(f"{path}: cannot read estimates ({e})") from None
    except UnicodeDecodeError:
        raise CliError(f"{path}: not a text CSV file (estimates expected)") from None
    check_estimates(est, rec, source=str(path))
    return est


def _check_output(args: argparse.Namespace, target: str | Path, **kw: Any) -> Path:
    """The one output check of every writing verb (:func:`~pcc_estimation.output.check_output`
    with the command's ``--force``), before any work is done."""
    from ..output import check_output

    return check_output(target, force=args.force, **kw)


def _builtin_recording() -> Recording:
    """The recording ``pcc compare`` runs on when given none: scenario ``DEFAULT_SCENARIO``."""
    from ..simulate import SCENARIOS, simulate_recording

    return simulate_recording(SCENARIOS[DEFAULT_SCENARIO])


# --------------------------------------------------------------------------------------------
# options and help texts several verbs share
# --------------------------------------------------------------------------------------------
def add_calibration_method(sp: argparse.ArgumentParser) -> None:
    """``--calibration METHOD`` of the verbs that calibrate a recording."""
    sp.add_argument(
        "--calibration",
        choices=CALIBRATION_METHODS,
        default="auto",
        help="what the board mountings come from: auto: what meta.json declares - "
        "calibration.mocap_until if given, else calibration.bends if given, else the mountings "
        "as declared; straight: the declared mountings and the straight window only; "
        "bends/mocap: that estimate; self: the board twists from the recording's own motion "
        "(no bends or motion capture needed; relative to imu1's, which is held as declared)",
    )


def add_force(sp: argparse.ArgumentParser) -> None:
    """``--force`` of every verb that writes."""
    sp.add_argument(
        "--force",
        action="store_true",
        help="replace an existing output (never an input of the command); without it, an "
        "existing non-empty output folder or file is refused",
    )


def add_common(
    sp: argparse.ArgumentParser, skipped: str = "their estimates are NaN", progress: bool = True
) -> None:
    """``--skip-bad`` and ``--quiet`` of the verbs that read a recording.

    Parameters
    ----------
    sp : argparse.ArgumentParser
    skipped : str
        What becomes of the skipped rows in this verb's output ("" for nothing to say).
    progress : bool
        The verb reports progress (which ``--quiet`` silences).
    """
    what = f"; {skipped}" if skipped else ""
    sp.add_argument(
        "--skip-bad",
        action="store_true",
        help=f"skip bad rows of the recording (count and report them{what}) instead of stopping "
        "at the first",
    )
    sp.add_argument(
        "--quiet",
        action="store_true",
        help="no progress on stderr (a bar on a terminal, else a line every few seconds)"
        if progress
        else "accepted for scripts that pass it to every verb: this one reports no progress",
    )


def _estimator_help() -> str:
    """Every estimator's assumptions, and those they all make (an epilog)."""
    lines = []
    for name, cls in ESTIMATORS.items():
        lines.append(f"  {name}: " + cls.assumptions)
    lines.append(
        "  all: the straight window is straight and drift-free; board mountings as meta.json "
        "declares them, or estimated from calibration.bends / calibration.mocap_until (pcc "
        "calibrate, --calibration); segment lengths from the tendons, wire encoders and length "
        "sensors meta.json declares, routed or not (zeroed on the straight window; gains as "
        "declared or fitted; use_tendons=0: as declared), else as declared; every IMU of a "
        "frame read at its time t (a shared-bus read skew is not modelled)."
    )
    return "estimators and their assumptions:\n" + "\n".join(
        textwrap.fill(line, 96, subsequent_indent="      ") for line in lines
    )


def _parameters_help() -> str:
    """Every estimator's parameters with default, range and unit (from their declarations)."""
    head = 'estimator parameters (--param KEY=VALUE, or meta.json "estimators": {NAME: {...}}):'
    return "\n".join([head, *parameter_help()])


def _report_twist_mismatch(rec, cal) -> None:
    """Warn, once per IMU, where the readings persistently disagree with PCC plus a slow drift
    under this calibration (an undeclared board twist: every drift-aware estimator would book
    it as drift), with its size and what to do. A self-calibration has just fitted it: no
    check."""
    import numpy as np

    from ..calibration import MISMATCH_MIN_DEG, twist_mismatch

    if cal.mounting is not None and cal.mounting.method == "self":
        return
    try:
        check = twist_mismatch(rec, cal)
    except RecordingError:  # too little motion after the straight window to tell
        return
    for i in np.flatnonzero(check.flagged):
        rel, std = np.degrees(check.relative_twist[i]), np.degrees(check.std[i])
        print(
            f"pcc: warning: imu{i + 1}: the readings disagree with PCC plus drift: an apparent "
            f"twist of {rel:+.1f} +/- {std:.1f} deg about the backbone relative to imu{i} "
            f"(> {MISMATCH_MIN_DEG:g} deg; an undeclared board twist, which the estimators book "
            "as drift); declare calibration.bends, record calibration.mocap_until, or "
            "calibrate from this motion (--calibration self)",
            file=sys.stderr,
        )


def _describe_mounting(cal) -> list[str]:
    """Lines describing an estimated mounting (``Calibration.mounting``)."""
    import numpy as np

    from ..model.so3 import matrix_to_quat_wxyz

    m = cal.mounting
    if m is None:
        return ["  mountings: as declared in meta.json"]
    if m.method == "self":
        lines = [f"  mountings estimated from the motion (self-calibration; gauge: {m.gauge}):"]
    else:
        window = _window_key(m.method)
        lines = [f"  mountings estimated from calibration.{window}:"]
    for i in range(cal.n):
        std = (
            "(held: the gauge)"
            if m.method == "self" and i == 0 and m.gauge == GAUGE_FIRST
            else f"+/- {np.degrees(m.twist_std[i]):.3f} deg"
        )
        line = (
            f"    imu{i + 1}: twist {np.degrees(m.twist[i]):+.3f} {std} about the backbone, "
            f"{m.frames[i]} frames, residual {m.residual_deg[i]:.3f} deg RMS"
        )
        if m.method == "mocap":
            quat = matrix_to_quat_wxyz(m.R_mount[i])
            quat = quat if quat[0] >= 0 else -quat
            std = np.round(np.degrees(m.rotation_std[i]), 3).tolist()
            line += f", mount_wxyz {np.round(quat, 6).tolist()} (std xyz {std} deg)"
        lines.append(line)
    return lines


def _describe_tendons(cal, columns: list[str]) -> list[str]:
    """Lines describing the tendons' calibration: zeros, gains (declared, assumed or fitted,
    with the fit's std)."""
    import numpy as np

    tc = cal.tendons
    if tc is None:
        return []
    fit = cal.gains
    lines = ["  tendons (zero: straight-window reading minus its declared path length):"]
    for j, c in enumerate(columns):
        a, i = tc.layout.spans[j]
        path = f"segment {i + 1}" if a == i else f"segments {a + 1}-{i + 1}"
        src = tc.gain_source[j]
        if src in ("bends", "mocap"):
            gain = f"gain {tc.gain[j]:.4f} +/- {tc.gain_std[j]:.4f} (fitted, {src})"
        else:
            gain = f"gain {tc.gain[j]:g} ({src})"
            if fit is not None and np.isfinite(fit.gain[j]) and src == "assumed":
                g, s = fit.gain[j], fit.std[j]
                verdict = "consistent with it" if abs(g - 1.0) <= 3.0 * s else "not used"
                gain += f", fit {g:.4f} +/- {s:.4f} {verdict}"
        lines.append(
            f"    {c}: {path}, zero {1e3 * tc.offset[j]:+.2f} mm "
            f"(spread {1e3 * tc.spread[j]:.2f}), {gain}"
        )
    if fit is not None:
        lines.append(
            f"    gain fit: {fit.frames} frames of calibration.{_window_key(fit.method)}, "
            f"residual {fit.residual_mm:.3f} mm RMS"
        )
    return lines


def _window_key(method: str) -> str:
    """The meta's calibration key of an estimate's window (``bends`` or ``mocap``)."""
    return "bends" if method == "bends" else "mocap_until"


def _report_tendon_notes(cal) -> None:
    """What the tendons cannot measure, once per run, on stderr."""
    if cal.tendons is not None:
        for note in cal.tendons.notes:
            print(f"pcc: note: {note}", file=sys.stderr)
