"""The ``pcc`` command line.

Every sub-command exits non-zero with one line ``pcc: error: ...`` on bad input (``--debug`` shows
the traceback instead).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import __version__
from .argtypes import (
    OneLineParser,
    finite_float,
    id_list,
    int_at_least,
    nonneg_float,
    number,
    positive_float,
)
from .calibration import CALIBRATION_METHODS
from .errors import PccError
from .estimators import (
    ESTIMATORS,
    ParameterError,
    check_estimator_params,
    make_estimator,
    parameter_help,
    parameter_names,
)
from .kinematics import matrix_to_quat_wxyz
from .recording import RECORDING_FILES, Recording, RecordingError, read_recording

__all__ = ["main", "build_parser"]

DEFAULT_SCENARIO = "seed-static"
#: Columns of the summary that ``pcc compare`` prints (summary.csv has them all).
COMPARE_COLUMNS = [
    "recording",
    "estimator",
    "tip_err_pct",
    "tip_err_pct_p95",
    "tip_err_pct_max",
    "dR",
    "q_err_deg",
    "drift_err_deg",
    "frames_skipped",
    "us_per_frame",
]


class CliError(PccError):
    """A user-facing error: printed as one line, exit status 2."""


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def _parse_kv(pairs: list[str] | None) -> dict[str, str]:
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


def _load(path: str, skip_bad: bool) -> Recording:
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


#: The files pcc live and pcc control stream into a recording (started anew with --force).
STREAMED_FILES = ("frames.csv", "estimates.csv")


def _check_output(args: argparse.Namespace, target: str | Path, **kw: Any) -> Path:
    """The one output check of every writing verb (:func:`~pcc_estimation.output.check_output`
    with the command's ``--force``), before any work is done."""
    from .output import check_output

    return check_output(target, force=args.force, **kw)


def _builtin_recording() -> Recording:
    from .simulate import SCENARIOS, simulate_recording

    return simulate_recording(SCENARIOS[DEFAULT_SCENARIO])


def _estimator_help() -> str:
    lines = []
    for name, cls in ESTIMATORS.items():
        lines.append(f"  {name}: " + cls.assumptions)
    lines.append(
        "  all: the straight window is straight and drift-free; board mountings as meta.json "
        "declares them, or estimated from calibration.bends / calibration.mocap_until (pcc "
        "calibrate, --calibration); segment lengths from the tendon encoders where meta.json "
        "declares a segment's tendons (zeroed on the straight window; use_tendons=0: as "
        "declared), else as declared; every IMU of a frame read at its time t (a shared-bus "
        "read skew is not modelled)."
    )
    return "estimators and their assumptions:\n" + "\n".join(
        textwrap.fill(line, 96, subsequent_indent="      ") for line in lines
    )


def _parameters_help() -> str:
    """Every estimator's parameters with default, range and unit (from their declarations)."""
    head = 'estimator parameters (--param KEY=VALUE, or meta.json "estimators": {NAME: {...}}):'
    return "\n".join([head, *parameter_help()])


# --------------------------------------------------------------------------------------------
# sub-commands
# --------------------------------------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    from .simulate import scenario_from_args, write_simulation

    _check_output(args, args.out, writes=RECORDING_FILES)
    scenario = scenario_from_args(args)
    path = write_simulation(scenario, args.out, force=args.force)
    rec = read_recording(path)
    print(
        f"wrote {path} ({len(rec)} frames, {rec.n} segments, {rec.t[-1] - rec.t[0]:.1f} s "
        f"at {rec.meta.rate_hz:g} Hz, scenario {scenario.name!r}, seed {scenario.seed})"
    )
    return 0


def cmd_reprocess(args: argparse.Namespace) -> int:
    from .calibration import calibrate
    from .output import atomic_to_csv, recording_inputs

    out = _check_output(args, args.out, kind="file", inputs=recording_inputs(args.recording))
    rec = _load(args.recording, args.skip_bad)
    est = _estimator(args.estimator, _parse_kv(args.param), rec)
    cal = calibrate(rec, use_mocap_base=args.mocap_base, method=args.calibration)
    if cal.mounting is not None:
        for line in _describe_mounting(cal):
            print(line)
    progress = sys.stderr.isatty() and not args.quiet
    t0 = time.perf_counter()
    df = est.run(rec, cal, progress=progress)
    dt = time.perf_counter() - t0
    atomic_to_csv(df, out, index=False)
    _report_diagnostics(df, rec)
    print(
        f"wrote {out}: {args.estimator} on {len(rec)} frames in {dt:.3f} s "
        f"({1e6 * dt / max(len(rec), 1):.1f} us/frame)"
    )
    return 0


def _report_diagnostics(df: pd.DataFrame, rec: Recording) -> None:
    """One line per kind of warning the estimator left in its diagnostic columns."""
    msgs = []
    conv = [c for c in df.columns if c.endswith("_converged")]
    if conv:
        bad = int((df[conv] == 0).to_numpy().sum())
        if bad:
            msgs.append(f"{bad} segment solve(s) hit the iteration cap (see seg*_converged)")
    held = [c for c in df.columns if c.endswith("_held")]
    if held:
        n_held = int((df[held] == 1).to_numpy().sum())
        if n_held:
            msgs.append(
                f"drift unobservable and held in {n_held} IMU-frame(s) (see imu*_observability)"
            )
    amb = [c for c in df.columns if c.endswith("_ambiguous")]
    if amb:
        n_amb = int((df[amb] == 1).to_numpy().sum())
        if n_amb:
            msgs.append(f"two drift roots close together in {n_amb} IMU-frame(s) (imu*_root_gap)")
    for m in msgs:
        print(f"pcc: note: {m}", file=sys.stderr)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from . import evaluation as ev
    from .output import recording_inputs

    if args.figures:
        _check_output(
            args,
            args.figures,
            writes=ev.EVALUATE_FIGURES,
            inputs=[*recording_inputs(args.recording), args.estimates],
        )
    rec = _load(args.recording, args.skip_bad)
    try:
        est = pd.read_csv(args.estimates)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise CliError(f"{args.estimates}: cannot read estimates ({e})") from None
    ev.check_estimates(est, rec, source=str(args.estimates))
    errors = ev.frame_errors(rec, est)
    summary = ev.summarize(errors, rec, since=args.since)
    print(ev.format_summary(summary, title=f"{args.estimates} against {rec.source}"))
    if args.figures:
        fig_dir = Path(args.figures)
        fig_dir.mkdir(parents=True, exist_ok=True)
        name = Path(args.estimates).stem
        tip, q, drift = (fig_dir / f for f in ev.EVALUATE_FIGURES)
        paths = [
            ev.plot_tip_error({name: errors}, tip),
            ev.plot_q(rec, {name: est}, q),
            ev.plot_drift(rec, {name: est}, drift),
        ]
        print("figures: " + ", ".join(str(p) for p in paths))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from . import evaluation as ev
    from .output import atomic_to_csv, recording_inputs
    from .recording import write_recording

    names = args.estimators.split(",") if args.estimators else list(ESTIMATORS)
    for n in names:
        if n not in ESTIMATORS:
            raise CliError(f"unknown estimator {n!r} (choose from {', '.join(ESTIMATORS)})")
    params = _route_params(names, _parse_kv(args.param))
    labels = _unique_labels(args.recordings) if args.recordings else [DEFAULT_SCENARIO]
    out = _check_output(
        args,
        args.out,
        writes=[f"{label}.{n}.csv" for label in labels for n in names] + ["summary.csv"],
        inputs=[p for r in args.recordings for p in recording_inputs(r)],
    )
    out.mkdir(parents=True, exist_ok=True)
    if args.recordings:
        pairs = zip(labels, args.recordings, strict=True)
        recs = [(label, _load(path, args.skip_bad)) for label, path in pairs]
    else:
        rec = _builtin_recording()
        builtin = write_recording(out / DEFAULT_SCENARIO, rec.meta, rec.frames, force=args.force)
        print(f"built-in recording: simulated scenario {DEFAULT_SCENARIO!r}, written to {builtin}")
        recs = [(DEFAULT_SCENARIO, rec)]
    rows = []
    for _, rec in recs:  # bad parameters fail here, before any work is sent out
        for n in names:
            _estimator(n, params[n], rec)
    if args.workers or args.scheduler:
        from .sweep import run_tasks

        tasks = [(rec, n, params[n]) for _, rec in recs for n in names]
        runs = iter(run_tasks(_compare_task, tasks, args.scheduler, args.workers))
    else:
        progress = sys.stderr.isatty() and not args.quiet
        runs = (_compare_task((rec, n, params[n]), progress) for _, rec in recs for n in names)
    for label, rec in recs:
        ests: dict[str, pd.DataFrame] = {}
        errs: dict[str, pd.DataFrame] = {}
        for name in names:
            df, seconds = next(runs)
            ests[name] = df
            atomic_to_csv(df, out / f"{label}.{name}.csv", index=False)
            try:
                errs[name] = ev.frame_errors(rec, df)
            except RecordingError:  # no truth in this recording: no error figures
                errs = {}
            rows.append(
                {"recording": label, "estimator": name, "rec": rec, "est": df, "seconds": seconds}
            )
        if errs:
            ev.plot_tip_error(errs, out / f"{label}.tip_error.png", title=label)
            ev.plot_drift(rec, ests, out / f"{label}.drift.png")
            ev.plot_q(rec, ests, out / f"{label}.q.png")
            times = _shape_instants(rec)
            ev.plot_shapes(rec, ests, times, out / f"{label}.shapes.png")
    table = ev.evaluation_table(rows)
    shown = [c for c in COMPARE_COLUMNS if c in table.columns]
    print(ev.format_table(table, columns=shown))
    atomic_to_csv(table, out / "summary.csv", index=False)
    print(f"estimates, summary.csv and figures in {out.resolve()}")
    return 0


def _unique_labels(paths: list[str]) -> list[str]:
    """Output labels of the recordings of ``pcc compare``: each folder's name, lengthened by its
    parents' names (``a-rec``, ``b-rec``) where names repeat, numbered where paths repeat."""
    parts = [Path(p).resolve().parts[1:] or ("root",) for p in paths]
    depth = [1] * len(paths)
    while True:
        labels = ["-".join(pp[-d:]) for pp, d in zip(parts, depth, strict=True)]
        # lengthen a label only where another path has it (the same path given twice cannot be
        # told apart by its parents: it is numbered below)
        grow = [
            i
            for i, (lb, pp) in enumerate(zip(labels, parts, strict=True))
            if depth[i] < len(pp)
            and any(o == lb and q != pp for o, q in zip(labels, parts, strict=True))
        ]
        if not grow:
            break
        for i in grow:
            depth[i] += 1
    seen: dict[str, int] = {}
    out = []
    for lb in labels:
        seen[lb] = seen.get(lb, 0) + 1
        out.append(lb if seen[lb] == 1 else f"{lb}-{seen[lb]}")
    return out


def _compare_task(
    task: tuple[Recording, str, dict[str, Any]], progress: bool = False
) -> tuple[pd.DataFrame, float]:
    """One estimator on one recording: its estimates and run time, s (also a Dask task)."""
    from .calibration import calibrate

    rec, name, params = task
    est = _estimator(name, params, rec)
    cal = calibrate(rec)
    t0 = time.perf_counter()
    df = est.run(rec, cal, progress=progress)
    return df, time.perf_counter() - t0


def _shape_instants(rec: Recording) -> list[float]:
    """Three instants after calibration, spread over the recording, for shape figures."""
    t_after = rec.t[rec.valid & (rec.t > rec.meta.calibration.straight_until)]
    if len(t_after) == 0:
        return [float(rec.t[-1])]
    return [float(np.quantile(t_after, f)) for f in (0.2, 0.55, 0.95)]


def _describe_mounting(cal) -> list[str]:
    """Lines describing an estimated mounting (``Calibration.mounting``)."""
    m = cal.mounting
    if m is None:
        return ["  mountings: as declared in meta.json"]
    window = "bends" if m.method == "bends" else "mocap_until"
    lines = [f"  mountings estimated from calibration.{window}:"]
    for i in range(cal.n):
        line = (
            f"    imu{i + 1}: twist {np.degrees(m.twist[i]):+.3f} +/- "
            f"{np.degrees(m.twist_std[i]):.3f} deg about the backbone, "
            f"{m.frames[i]} frames, residual {m.residual_deg[i]:.3f} deg RMS"
        )
        if m.method == "mocap":
            quat = matrix_to_quat_wxyz(m.R_mount[i])
            quat = quat if quat[0] >= 0 else -quat
            std = np.round(np.degrees(m.rotation_std[i]), 3).tolist()
            line += f", mount_wxyz {np.round(quat, 6).tolist()} (std xyz {std} deg)"
        lines.append(line)
    return lines


def cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibration import calibrate, with_mountings
    from .kinematics import log_so3
    from .output import atomic_write_text, recording_inputs

    out = None
    if args.write_meta:
        out = Path(args.write_meta)
        if out.suffix != ".json":  # a folder (a recording's, or one to hold meta.json)
            out = out / "meta.json"
        _check_output(args, out, kind="file", inputs=recording_inputs(args.recording))
    rec = _load(args.recording, args.skip_bad)
    cal = calibrate(rec, use_mocap_base=args.mocap_base, method=args.calibration)
    until = rec.meta.calibration.straight_until
    print(f"{rec.source}: {cal.frames} straight frames (t <= {until} s)")
    for i in range(cal.n):
        yaw = np.degrees(log_so3(cal.A[i])[2])
        print(
            f"  imu{i + 1}: alignment A = Exp({np.round(log_so3(cal.A[i]), 5).tolist()}) "
            f"(heading offset {yaw:+.2f} deg), window spread {cal.spread_deg[i]:.3f} deg RMS"
        )
    for line in _describe_mounting(cal):
        print(line)
    if cal.tendons is not None:
        cols = rec.tendon_columns
        zeros = ", ".join(
            f"{c} {1e3 * o:+.2f} mm (spread {1e3 * sp:.2f})"
            for c, o, sp in zip(cols, cal.tendons.offset, cal.tendons.spread, strict=True)
        )
        print(f"  tendon zeros (straight-window reading minus declared length): {zeros}")
    if out is not None:
        meta = rec.meta
        if cal.mounting is not None:
            m = cal.mounting
            record = {
                "method": m.method,
                "from": str(args.recording),
                "twist_deg": np.degrees(m.twist).round(6).tolist(),
                "twist_std_deg": np.degrees(m.twist_std).round(6).tolist(),
                "residual_deg": np.round(m.residual_deg, 6).tolist(),
                "frames": m.frames.tolist(),
            }
            spec = meta.calibration
            record["bends"] = [
                {"from": b.start, "to": b.end, "plane_deg": b.plane_deg} for b in spec.bends
            ]
            record["mocap_until"] = spec.mocap_until
            # The mountings are now known: the copy declares them and no windows to estimate
            # them from again (it may head other recordings of the same arm, live ones too).
            meta = replace(
                meta,
                robot=with_mountings(meta.robot, m.R_mount),
                calibration=replace(spec, bends=(), mocap_until=None),
                extra={**meta.extra, "mounting_calibration": record},
            )
        atomic_write_text(out, json.dumps(meta.to_dict(), indent=2) + "\n")
        print(f"wrote {out} (meta.json with the calibrated mountings)")
    return 0


#: Environment variable naming a file where the emulated Dynamixel bus of ``--sim`` keeps every
#: motor's torque state (``EmulatedDynamixelBus``'s ``state_file``), for tests and scripts.
SIM_BUS_STATE_ENV = "PCC_SIM_BUS_STATE"
#: Largest bend of a segment the tendon soft limits allow by default, deg (``--max-bend``).
DEFAULT_MAX_BEND_DEG = 90.0


def _tendon_limits(
    robot, n_motors: int, zero: np.ndarray, max_bend_deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """Soft limits of motor j's tendon (column ``tendon{j}_length``), m: its zero (straight)
    length +- ``r * max_bend``, the most a bend of ``max_bend_deg`` changes a tendon at radius r
    (conventions.md, "Tendons"); r as meta.json declares it, else the controller's default."""
    from .control import DEFAULT_TENDON_RADIUS

    declared = {t.column: t.radius for seg in robot.segments for t in seg.tendons}
    radius = np.array(
        [declared.get(f"tendon{j}_length") or DEFAULT_TENDON_RADIUS for j in range(1, n_motors + 1)]
    )
    travel = radius * np.radians(max_bend_deg)
    zero = np.asarray(zero, dtype=float)
    return zero - travel, zero + travel


def _limited(lo: np.ndarray, hi: np.ndarray):
    """Controller parameters that saturate the commands at the soft limits (the driver refuses
    anything beyond them, and stops the run)."""
    from .control import ControllerParams

    return ControllerParams(min_length=lo, max_length=hi)


def cmd_live(args: argparse.Namespace) -> int:
    from .drivers.imu import ImuStream
    from .live import run_live

    if args.record:  # before any device starts
        _check_output(
            args,
            args.record,
            writes=(*RECORDING_FILES, *STREAMED_FILES),
            inputs=[args.meta] if args.meta else [],
            fresh=STREAMED_FILES,
        )
    est = _estimator(args.estimator, _parse_kv(args.param))
    report = None if args.quiet else print
    motors = board = view = None
    max_bend = args.max_bend
    # Leaving this block in any way (end, exception, signal) closes, last opened first: the
    # view, the motors (torque off) before their bus, the board.
    with contextlib.ExitStack() as stack:
        if args.sim:
            from dataclasses import replace

            from .drivers.emulators import EmulatedImuBoard
            from .simulate import SCENARIOS, simulate_recording

            # tendon lengths come from the motor driver (--sim-motors), not the simulator
            sc = replace(
                SCENARIOS[args.scenario],
                duration=args.duration + 1.0,
                raw=args.raw,
                tendons=False,
            )
            if args.rate:
                sc = replace(sc, rate_hz=args.rate)
            rec = simulate_recording(sc)
            raw = None
            if args.raw:
                raw = tuple(
                    rec.frames[[f"imu{i}_{s}{a}" for i in range(1, rec.n + 1) for a in "xyz"]]
                    .to_numpy()
                    .reshape(len(rec), rec.n, 3)
                    for s in "gam"
                )
            board = EmulatedImuBoard(rec.quat_wxyz, rate_hz=sc.rate_hz, raw=raw)
            stack.callback(board.stop)
            print(f"simulated robot {sc.name!r} behind an emulated IMU board on {board.port}")
            if args.sim_motors:
                from .drivers.dynamixel_bus import EmulatedDynamixelBus
                from .drivers.motors import TendonMotors

                ids = list(range(1, 3 * rec.n + 1))
                bus = EmulatedDynamixelBus(ids, state_file=os.environ.get(SIM_BUS_STATE_ENV))
                stack.callback(bus.stop)
                lo, hi = _tendon_limits(rec.robot, len(ids), np.zeros(len(ids)), max_bend)
                motors = stack.enter_context(
                    TendonMotors(
                        bus.port, ids, spool_radius=args.spool_radius, min_length=lo, max_length=hi
                    )
                )
                print(f"emulated tendon motors {ids} on {bus.port}")
            port, robot, rate, cal_s, name = (
                board.port,
                rec.robot,
                sc.rate_hz,
                sc.straight_until,
                "live-sim",
            )
        else:
            if not args.imu_port or not args.meta:
                raise CliError("pcc live needs --sim, or --imu-port PORT with --meta META.json")
            from .recording import read_meta

            meta = read_meta(args.meta)
            if args.motor_port:
                from .drivers.motors import TendonMotors

                if not args.motor_ids:
                    raise CliError("--motor-port needs --motor-ids ID,ID,...")
                ids = args.motor_ids
                lo, hi = _tendon_limits(meta.robot, len(ids), np.zeros(len(ids)), max_bend)
                motors = stack.enter_context(
                    TendonMotors(
                        args.motor_port,
                        ids,
                        spool_radius=args.spool_radius,
                        min_length=lo,
                        max_length=hi,
                    )
                )
            port, robot, rate, cal_s, name = (
                args.imu_port,
                meta.robot,
                meta.rate_hz,
                args.calibration,
                meta.name,
            )
        if args.view or args.view_png:
            from .viewer import ShapeView

            view = ShapeView(robot.lengths, robot.R_W_0, png=args.view_png)
            stack.callback(view.close)
        with ImuStream(port, args.baud, n_imus=robot.n, stall_timeout=2.0) as stream:
            if args.raw and not args.sim:
                stream.send(b"r")  # firmware command: AMG (raw) mode
            if board is not None:
                board.start()
            stats = run_live(
                stream,
                est,
                robot,
                rate,
                args.duration,
                args.record,
                calibration_s=cal_s,
                report=report,
                name=name,
                raw=args.raw,
                motors=motors,
                view=view,
            )
    print(stats.summary())
    if args.record:
        print(f"recording and estimates.csv in {args.record}")
    return 0


def cmd_import_mocap(args: argparse.Namespace) -> int:
    from .mocap import check_map, estimate_time_offset, mocap_columns, read_motive_csv
    from .output import recording_inputs
    from .recording import write_recording

    _check_output(
        args,
        args.out,
        writes=RECORDING_FILES,
        inputs=[*recording_inputs(args.recording), args.csv],
    )
    rec = _load(args.recording, args.skip_bad)
    bodies = read_motive_csv(args.csv, up_axis=args.up)
    names = dict(kv.split("=", 1) for kv in _kv_list(args.map, "--map BODY=NAME"))
    check_map(rec, bodies, names)
    offset = args.offset
    if offset is None:
        last = max((b for b in names if b.startswith("seg")), default=None)
        if last is None:
            raise CliError("--offset is needed when no segN body is mapped (to align on)")
        offset = estimate_time_offset(rec, bodies[names[last]], int(last[3:]), args.max_offset)
        print(f"time offset from angular speeds of {last}: {offset:+.4f} s")
    cols = mocap_columns(rec, bodies, names, offset)
    frames = rec.frames.drop(columns=[c for c in cols.columns if c in rec.frames.columns])
    frames = pd.concat([frames.reset_index(drop=True), cols], axis=1)
    out = write_recording(args.out, rec.meta, frames, force=args.force)
    covered = ", ".join(f"{b} {int(cols[f'mc_{b}_x'].notna().sum())} of {len(rec)}" for b in names)
    print(f"wrote {out} with mc_ columns for {', '.join(names)} (frames covered: {covered})")
    return 0


def cmd_import_rosbag(args: argparse.Namespace) -> int:
    try:
        from . import rosbag as rb
    except ImportError as e:
        if (e.name or "").split(".")[0] in ("rosbags", "ruamel"):
            raise CliError(
                "pcc import rosbag needs the rosbags package: pip install 'pcc-estimation[rosbag]'"
            ) from None
        raise
    if args.list:
        print(rb.describe_topics(args.bag))
        return 0
    if not args.out:
        raise CliError("--out DIR is needed (or --list to see the bag's topics)")
    inputs = [*args.bag, *([args.geometry] if args.geometry else [])]
    inputs += [kv.partition("=")[2] for kv in args.msg_def or []]
    _check_output(args, args.out, writes=RECORDING_FILES, inputs=inputs)
    geometry = rb.load_geometry(args.geometry) if args.geometry else {}
    source = args.geometry or "command line"
    section = rb.geometry_streams(geometry, source)
    specs = [*rb.parse_imu_specs(args.imu or section.imus)]
    specs += [rb.parse_named_spec(t, "body") for t in (args.mocap or section.mocap)]
    specs += [rb.parse_named_spec(t, "marker") for t in (args.marker or section.markers)]
    n_imus = sum(s.kind == "imu" for s in specs)
    meta = rb.build_meta(
        geometry,
        n_imus,
        rate_hz=args.rate,
        lengths=args.lengths,
        imu_s=args.imu_s,
        straight_until=args.straight_until,
        mocap_until=args.mocap_until,
        name=args.name,
        source=source,
    )
    msg_defs = {}
    for kv in args.msg_def or []:
        typename, sep, file = kv.partition("=")
        if not sep or not typename or not file:
            raise CliError(f"--msg-def expects TYPE=FILE.msg, got {kv!r}")
        msg_defs[typename.strip()] = Path(file).read_text()
    res = rb.import_rosbag(
        args.bag,
        args.out,
        meta,
        specs,
        stamp=args.stamp or section.stamp or "header",
        skip_bad=args.skip_bad,
        ignore_unmapped=args.ignore_unmapped,
        max_gap=None if args.max_gap <= 0 else args.max_gap,
        msg_defs=msg_defs,
        force=args.force,
    )
    for note in res.notes:
        print(f"pcc: note: {note}", file=sys.stderr)
    for tr in res.tracks:
        if tr.invalid:
            what = "bad message(s)" if tr.spec.kind == "imu" else "occluded sample(s)"
            more = f" (+{len(tr.invalid) - 1} more)" if len(tr.invalid) > 1 else ""
            print(
                f"pcc: skipped {len(tr.invalid)} {what} of {tr.spec.label}: {tr.invalid[0]}{more}",
                file=sys.stderr,
            )
    n = len(res.frames)
    others = "".join(f", {s.kind} {s.name}" for s in specs if s.kind != "imu")
    print(
        f"wrote {res.path}: {n} frames at {meta.rate_hz:g} Hz "
        f"({res.frames['t'].iloc[-1]:.3f} s from ROS time {rb.format_ros_time(res.t0_ns)}), "
        f"{n_imus} IMU(s){others}"
    )
    for tr in res.tracks:
        print(
            f"  {tr.spec.name} <- {tr.spec.text()} ({tr.msgtype}, {tr.field or 'the message'}): "
            f"{len(tr.stamp_ns)} messages, {tr.stamp} stamps, "
            f"{res.blank[tr.spec.name]} blank frame(s)"
        )
    blank_imu = sum(res.blank[s.name] for s in specs if s.kind == "imu")
    if blank_imu:
        print(f"{blank_imu} IMU orientation(s) blank: pcc reprocess needs --skip-bad here")
    return 0


def _kv_list(values: list[str] | None, what: str) -> list[str]:
    out = []
    for v in values or []:
        if "=" not in v:
            raise CliError(f"{what} expected, got {v!r}")
        out.append(v)
    if not out:
        raise CliError(f"at least one {what} is needed")
    return out


def cmd_control(args: argparse.Namespace) -> int:
    import math

    from .plant import PlantParams, run_closed_loop
    from .recording import (
        CalibrationSpec,
        Meta,
        RobotSpec,
        SegmentSpec,
        TendonSpec,
        write_recording,
    )

    if not args.sim and not (args.imu_port and args.motor_port and args.motor_ids):
        raise CliError(
            "pcc control needs --sim, or --imu-port, --motor-port and --motor-ids for hardware"
        )
    _check_output(
        args,
        args.record,
        writes=(*RECORDING_FILES, *STREAMED_FILES, "truth.csv"),
        fresh=STREAMED_FILES,
    )
    vals = args.target
    n = args.segments
    per = 2 * n
    if len(vals) % per:
        raise CliError(f"--target takes DX DY per segment ({per} numbers per target, deg)")
    targets = [
        (2.0 + k * args.hold, np.radians(np.array(vals[k * per : (k + 1) * per])).reshape(n, 2))
        for k in range(len(vals) // per)
    ]
    max_bend = args.max_bend
    for k, (_, qt) in enumerate(targets):
        bend = np.degrees(np.linalg.norm(qt, axis=1))
        if not np.all(bend <= max_bend):  # NaN too
            i = int(np.argmax(~(bend <= max_bend)))
            raise CliError(
                f"--target {k + 1}: segment {i + 1} bends {bend[i]:.1f} deg, beyond --max-bend "
                f"{max_bend:g} deg"
            )
    tendons = tuple(
        TendonSpec(f"tendon{3 * i + j + 1}_length", a, 0.03)
        for i in range(n)
        for j, a in enumerate((0.0, 120.0, 240.0))
    )
    robot = RobotSpec(
        tuple(SegmentSpec(args.length / n, tendons=tendons[3 * i : 3 * i + 3]) for i in range(n))
    )
    plant = PlantParams(
        drift_rate_deg_per_min=args.drift_rate,
        jump_deg=args.jump_deg,
        jump_at=args.jump_at,
        load_q=tuple(np.radians([args.load] + [0.0] * (2 * n - 1))) if args.load else (),
        load_from=args.load_from,
        noise_deg=args.noise,
        seed=args.seed,
    )
    open_loop = args.estimator == "open-loop"
    name = "closed-form" if open_loop else args.estimator  # open loop still records estimates
    est = _estimator(name, _parse_kv(args.param))
    duration = 2.0 + args.hold * len(targets)
    if not args.sim:
        return _control_on_hardware(args, robot, targets, est, open_loop)
    if args.in_process:
        res = run_closed_loop(
            robot, targets, duration, None if open_loop else est, rate_hz=args.rate, plant=plant
        )
        t, q_true, q_target = res.t, res.q_true, res.q_target
        meta = Meta(args.rate, robot, CalibrationSpec(straight_until=2.0), name="control-sim")
        out = write_recording(
            args.record, meta, res.frames(), float_format="%.17g", force=args.force
        )
    else:
        t, q_true, q_target = _control_on_devices(args, robot, targets, plant, est, open_loop)
        out = Path(args.record)
    err = np.degrees(np.linalg.norm(q_true - q_target, axis=-1))
    for k, (t0, qt) in enumerate(targets):
        sel = (t > t0 + 0.75 * args.hold) & (t <= t0 + args.hold)
        target = ", ".join(f"{math.degrees(v):.1f}" for v in qt.ravel())
        print(f"target {k + 1} ({target}) deg: steady error {np.median(err[sel]):.2f} deg")
    print(f"recorded the run in {out}")
    return 0


def _control_on_hardware(args, robot, targets, est, open_loop) -> int:
    """The same loop as ``_control_on_devices`` on the real IMU board and motors."""
    from .control import TendonMap
    from .drivers.imu import ImuStream
    from .drivers.motors import TendonMotors
    from .live import ShapeLoop, run_live

    tendon_map = TendonMap.from_robot(robot)
    straight = tendon_map.tendon_lengths(np.zeros((robot.n, 2)))
    ids = args.motor_ids
    if len(ids) != tendon_map.m:
        raise CliError(f"--motor-ids lists {len(ids)} motors, the robot has {tendon_map.m} tendons")
    duration = 2.0 + args.hold * len(targets)
    lo, hi = _tendon_limits(robot, len(ids), straight, args.max_bend)
    # The robot must be straight when this starts: that pose is the zero of every tendon.
    with (
        TendonMotors(
            args.motor_port,
            ids,
            spool_radius=args.spool_radius,
            zero_length=straight,
            min_length=lo,
            max_length=hi,
        ) as motors,
        ImuStream(args.imu_port, args.baud, n_imus=robot.n) as stream,
    ):
        loop = ShapeLoop(motors, tendon_map, targets, _limited(lo, hi), open_loop=open_loop)
        stats = run_live(
            stream,
            est,
            robot,
            args.rate,
            duration,
            args.record,
            calibration_s=2.0,
            report=print,
            name="control",
            motors=motors,
            control=loop,
        )
    print(stats.summary())
    print(f"recorded the run in {args.record}")
    return 0


def _control_on_devices(args, robot, targets, plant, est, open_loop):
    """The closed loop through the real drivers: a simulated plant behind an emulated IMU board
    and an emulated Dynamixel bus, pcc live's loop with eq. 11 acting on the motors."""
    from .control import TendonMap
    from .drivers.dynamixel_bus import EmulatedDynamixelBus
    from .drivers.emulators import EmulatedImuBoard
    from .drivers.imu import ImuStream
    from .drivers.motors import TendonMotors
    from .live import ShapeLoop, run_live
    from .plant import DevicePlant, truth_columns

    n = robot.n
    duration = 2.0 + args.hold * len(targets)
    ids = list(range(1, 3 * n + 1))
    # Closed last to first: the motors (torque off) before their bus, and the board.
    with contextlib.ExitStack() as stack:
        bus = EmulatedDynamixelBus(ids, state_file=os.environ.get(SIM_BUS_STATE_ENV))
        stack.callback(bus.stop)
        device_plant = DevicePlant(robot, bus, ids, args.spool_radius, args.rate, plant)
        frames = int((duration + 2.0) * args.rate)
        board = EmulatedImuBoard(np.zeros((frames, n, 4)), rate_hz=args.rate, source=device_plant)
        stack.callback(board.stop)
        lo, hi = _tendon_limits(robot, len(ids), device_plant.straight, args.max_bend)
        motors = stack.enter_context(
            TendonMotors(
                bus.port,
                ids,
                spool_radius=args.spool_radius,
                zero_length=device_plant.straight,
                min_length=lo,
                max_length=hi,
                profile_velocity=0,
            )
        )
        print(f"simulated plant: IMU board on {board.port}, tendon motors {ids} on {bus.port}")
        tendon_map = TendonMap.from_robot(robot)
        loop = ShapeLoop(motors, tendon_map, targets, _limited(lo, hi), open_loop=open_loop)
        with ImuStream(board.port, n_imus=n, stall_timeout=2.0) as stream:
            board.start()
            stats = run_live(
                stream,
                est,
                robot,
                args.rate,
                duration,
                args.record,
                calibration_s=2.0,
                report=None,
                name="control-sim",
                motors=motors,
                control=loop,
            )
    print(stats.summary())
    t = np.array([x[0] for x in device_plant.truth])
    q_true = np.array([x[1] for x in device_plant.truth])
    drift = np.array([x[2] for x in device_plant.truth])
    q_target = np.array([loop.target(tt) if tt > 2.0 else np.zeros((n, 2)) for tt in t])
    truth = {"t": t} | truth_columns(q_target, q_true, drift)
    from .output import atomic_to_csv

    atomic_to_csv(pd.DataFrame(truth), Path(args.record) / "truth.csv", index=False)
    return t, q_true, q_target


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench

    print(run_bench(quick=args.quick))
    return 0


# --------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The ``pcc`` argument parser (all sub-commands)."""
    p = OneLineParser(
        prog="pcc",
        description="Shape estimation for soft continuum robots from embedded IMUs "
        "(piecewise constant curvature, drift-aware).",
        epilog=_estimator_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"pcc-estimation {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one line")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add_calibration_method(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--calibration",
            choices=CALIBRATION_METHODS,
            default="auto",
            help="auto (default): what meta.json declares - board mountings from "
            "calibration.mocap_until if given, else from calibration.bends if given, else as "
            "declared; straight: the declared mountings and the straight window only; "
            "bends/mocap: that estimate",
        )

    def add_force(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--force",
            action="store_true",
            help="replace an existing output (never an input of the command); without it, an "
            "existing non-empty output folder or file is refused",
        )

    def add_common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--skip-bad",
            action="store_true",
            help="skip bad rows (count and report them; their estimates are NaN) "
            "instead of stopping at the first",
        )
        sp.add_argument("--quiet", action="store_true", help="no progress bar")

    from .simulate import SCENARIOS, add_scenario_arguments

    # Dynamixel protocol 2.0 IDs: 0..252 (253 and up are reserved or broadcast).
    motor_ids = id_list(0, 252)

    s = sub.add_parser(
        "simulate",
        help="write a simulated recording",
        description="Simulate a tendon-driven PCC robot with drifting IMUs and write a "
        "pcc-recording/1 folder (seeded, reproducible).",
    )
    s.add_argument("--out", required=True, help="recording folder to write")
    add_scenario_arguments(s)
    add_force(s)
    s.set_defaults(func=cmd_simulate)

    est_names = list(ESTIMATORS)
    r = sub.add_parser(
        "reprocess",
        help="run an estimator over a recording",
        description="Run one estimator over a recording and write the estimate CSV "
        "(one row per input frame, same t).",
        epilog=_estimator_help() + "\n\n" + _parameters_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("recording", help="recording folder")
    r.add_argument("--estimator", required=True, choices=est_names)
    r.add_argument("--out", required=True, help="estimate CSV to write")
    r.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (repeatable), e.g. max_iter=50",
    )
    r.add_argument(
        "--mocap-base", action="store_true", help="take R_W_0 from mc_base in the straight window"
    )
    add_calibration_method(r)
    add_common(r)
    add_force(r)
    r.set_defaults(func=cmd_reprocess)

    e = sub.add_parser(
        "evaluate",
        help="compare estimates with the truth",
        description="Tip error (m, %% of length), Delta R, q and drift error of an estimate CSV "
        "against the recording's gt_ columns (or motion capture).",
    )
    e.add_argument("recording")
    e.add_argument("estimates", help="estimate CSV from pcc reprocess")
    e.add_argument(
        "--since",
        type=finite_float("s"),
        help="evaluate frames with t > SINCE s (default: after the straight calibration window)",
    )
    e.add_argument("--figures", metavar="DIR", help="also write figures (PNG) into DIR")
    add_common(e)
    add_force(e)
    e.set_defaults(func=cmd_evaluate)

    c = sub.add_parser(
        "compare",
        help="every estimator on recordings, with a table and figures",
        description="Run every estimator on each recording (default: a built-in simulated "
        f"recording, scenario {DEFAULT_SCENARIO!r}), print accuracy and time per frame, and "
        "write estimates, summary.csv and figures.",
    )
    c.add_argument("recordings", nargs="*", help="recording folders (default: built-in)")
    c.add_argument("--estimators", help=f"comma-separated subset of {','.join(est_names)}")
    c.add_argument("--out", default="pcc-compare", help="output folder (default: %(default)s)")
    c.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (repeatable), for every chosen estimator that has KEY (an "
        "error if none has it; see pcc reprocess --help)",
    )
    c.add_argument(
        "--workers",
        type=int_at_least(1),
        help="run the (recording, estimator) pairs on N local Dask workers",
    )
    c.add_argument("--scheduler", metavar="ADDRESS", help="... or on this Dask scheduler")
    add_common(c)
    add_force(c)
    c.set_defaults(func=cmd_compare)

    k = sub.add_parser(
        "calibrate",
        help="show (and optionally write) the calibration of a recording",
        description="Compute each IMU's alignment from the straight calibration window and, "
        "where meta.json declares calibration.bends (bends in known planes) or "
        "calibration.mocap_until (motion capture), each IMU's board mounting with its "
        "standard deviation (conventions.md, 'Board twist'). --write-meta writes a copy of "
        "meta.json with the estimated mountings, for this or other recordings of the same arm.",
    )
    k.add_argument("recording")
    k.add_argument("--mocap-base", action="store_true", help="R_W_0 from mc_base")
    add_calibration_method(k)
    k.add_argument(
        "--write-meta",
        metavar="PATH",
        help="write a copy of the recording's meta.json with the estimated mountings "
        "(imu_mount_wxyz; the estimate and the windows it came from under "
        "mounting_calibration, the windows themselves dropped) to PATH (a .json file, or a "
        "folder to hold meta.json); never the recording's own. Use it as --meta of pcc live "
        "or for other recordings of the same arm.",
    )
    add_common(k)
    add_force(k)
    k.set_defaults(func=cmd_calibrate)

    lv = sub.add_parser(
        "live",
        help="live estimation from the IMUs (or a simulated robot), recorded",
        description="Read the IMU stream, calibrate from the first seconds (robot straight and "
        "still), estimate every frame and print rate, latency and drift. --sim runs a "
        "simulated robot behind an emulated IMU board on a pseudo-terminal, through the real "
        "driver.",
        epilog=_estimator_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    lv.add_argument("--sim", action="store_true", help="simulated robot and emulated IMU board")
    lv.add_argument(
        "--scenario",
        default="seed-dynamic",
        choices=sorted(SCENARIOS),
        metavar="NAME",
        help=f"simulator preset for --sim, one of {', '.join(sorted(SCENARIOS))}",
    )
    lv.add_argument("--rate", type=positive_float("Hz"), help="frame rate for --sim, Hz")
    lv.add_argument("--imu-port", help="serial port of the IMU board (hardware)")
    lv.add_argument("--baud", type=int_at_least(1), default=115200, help="IMU port baud rate")
    lv.add_argument("--meta", help="meta.json giving the robot geometry (hardware)")
    lv.add_argument(
        "--calibration",
        type=positive_float("s"),
        default=2.0,
        help="straight calibration window at the start, s (hardware)",
    )
    lv.add_argument(
        "--raw", action="store_true", help="raw IMU mode (AMG): Mahony filter on the host"
    )
    lv.add_argument("--motor-port", help="serial port of the Dynamixel tendon motors")
    lv.add_argument(
        "--motor-ids", type=motor_ids, help="comma-separated motor IDs, in tendon order"
    )
    lv.add_argument(
        "--spool-radius", type=positive_float("m"), default=0.01, help="motor spool radius, m"
    )
    lv.add_argument(
        "--max-bend",
        type=number("deg", gt=0.0, le=180.0),
        default=DEFAULT_MAX_BEND_DEG,
        metavar="DEG",
        help="tendon soft limits: each motor's tendon within the travel a bend of DEG per segment "
        "needs from its start length (radius from meta.json's tendons, else 0.03 m; "
        "default %(default)s)",
    )
    lv.add_argument("--view", action="store_true", help="live 3D view of the shape (a window)")
    lv.add_argument(
        "--view-png", metavar="FILE", help="the live view drawn off-screen into FILE (headless)"
    )
    lv.add_argument(
        "--sim-motors",
        action="store_true",
        help="with --sim: record tendon lengths from emulated Dynamixel motors",
    )
    lv.add_argument("--duration", type=positive_float("s"), default=10.0, help="seconds to run")
    lv.add_argument("--estimator", default="closed-form", choices=est_names)
    lv.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (see pcc reprocess --help)",
    )
    lv.add_argument("--record", metavar="DIR", help="record frames and estimates into DIR")
    lv.add_argument("--quiet", action="store_true", help="no status lines")
    add_force(lv)
    lv.set_defaults(func=cmd_live)

    im = sub.add_parser(
        "import-mocap",
        help="add motion-capture poses from an OptiTrack Motive CSV export",
        description="Read a Motive CSV export (quaternion rotations), align it in time with a "
        "recording (given offset, or estimated from angular speeds) and write a copy of the "
        "recording with mc_ columns (slerp-resampled; blank where occluded).",
    )
    im.add_argument("csv", help="Motive CSV export")
    im.add_argument("--recording", required=True, help="IMU recording folder")
    im.add_argument(
        "--map",
        action="append",
        metavar="BODY=NAME",
        help="project body (base, seg1, ...) = Motive rigid body name (repeatable)",
    )
    im.add_argument(
        "--offset", type=finite_float("s"), help="Motive time at the recording's t = 0, s"
    )
    im.add_argument("--max-offset", type=positive_float("s"), default=10.0, help="search range, s")
    im.add_argument("--up", choices=["y", "z"], default="y", help="Motive's up axis")
    im.add_argument("--out", required=True, help="recording folder to write")
    add_common(im)
    add_force(im)
    im.set_defaults(func=cmd_import_mocap)

    ip = sub.add_parser(
        "import",
        help="convert other people's data into a recording (import rosbag)",
        description="Convert data recorded with other tools into a pcc-recording/1 folder.",
    )
    isub = ip.add_subparsers(dest="format", required=True, metavar="FORMAT")
    rb = isub.add_parser(
        "rosbag",
        help="ROS 1 .bag files or a ROS 2 bag (sqlite3 or mcap), no ROS installation needed",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Read IMU orientations (and optional motion capture) from a ROS bag, "
        "resample every stream onto one grid at the recording's rate over the time they share "
        "(slerp for orientations), and write a pcc-recording/1 folder. Needs the rosbags "
        "package (pip install 'pcc-estimation[rosbag]').",
        epilog=textwrap.dedent(
            """\
            stream syntax: TOPIC[:FIELD][@ID_FIELD=ID[,ID...]]
              FIELD     dotted path of the quaternion (--imu), pose (--mocap) or point
                        (--marker) in the message; default: the only one it has
                        (sensor_msgs/Imu: orientation, QuaternionStamped: quaternion,
                        PoseStamped: pose, TransformStamped: transform, PointStamped: point)
              ID_FIELD  scalar field telling several sensors on one topic apart; with
                        --imu, a list of ids makes one IMU per id, in the order given

            Quaternions are ROS (x, y, z, w) in the bag and (w, x, y, z) in the recording.
            Poses are taken as body poses in W: their frame must be the world, z up (REP 103).
            t = 0 is the first grid time; its ROS time is source.t0_ros in meta.json.

            --geometry FILE is meta.json's layout in YAML or JSON (format optional) and may
            hold the streams too (options given here replace them):
              rate_hz: 20
              robot: {segments: [{length: 0.375}, {length: 0.375, imu_s: 0.5}]}
              calibration: {straight_until: 2.0}
              rosbag: {imus: [/imu_base, "/imus@sensor_id=5"], mocap: {seg2: /tip/pose}}

            example:
              pcc import rosbag run.bag --out rec --imu /imu_base \\
                  --imu "/imus:data.orientation@sensor_id=3,5" --mocap base=/vrpn/base/pose \\
                  --lengths 0.375 0.375 0.375 --rate 20 --straight-until 2"""
        ),
    )
    rb.add_argument("bag", nargs="+", help="ROS 2 bag folder (or its .db3/.mcap), or ROS 1 .bag(s)")
    rb.add_argument("--out", help="recording folder to write")
    rb.add_argument("--list", action="store_true", help="list the bag's topics and types, and exit")
    rb.add_argument(
        "--imu",
        action="append",
        metavar="TOPIC[:FIELD][@ID_FIELD=ID,...]",
        help="IMU orientation stream (repeatable, in IMU order: segment i has IMU i)",
    )
    rb.add_argument(
        "--mocap",
        action="append",
        metavar="BODY=TOPIC[:FIELD][@ID_FIELD=ID]",
        help="motion-capture pose of body base, seg1, ... -> mc_BODY_x..qz (repeatable)",
    )
    rb.add_argument(
        "--marker",
        action="append",
        metavar="NAME=TOPIC[:FIELD][@ID_FIELD=ID]",
        help="motion-capture marker position -> mc_NAME_x, y, z (repeatable)",
    )
    rb.add_argument("--geometry", metavar="FILE", help="robot, rate, calibration (YAML or JSON)")
    rb.add_argument(
        "--lengths", nargs="+", type=positive_float("m"), metavar="L", help="segment lengths, m"
    )
    rb.add_argument(
        "--imu-s", nargs="+", type=number(gt=0, le=1), metavar="S", help="IMU arc fractions"
    )
    rb.add_argument(
        "--rate", type=positive_float("Hz"), metavar="HZ", help="frame rate of the recording"
    )
    rb.add_argument(
        "--straight-until",
        type=nonneg_float("s"),
        metavar="S",
        help="straight calibration window, s",
    )
    rb.add_argument(
        "--mocap-until", type=nonneg_float("s"), metavar="S", help="mc_seg bodies valid up to, s"
    )
    rb.add_argument("--name", help="recording name (default: the bag's)")
    rb.add_argument(
        "--stamp",
        choices=["header", "receive"],
        help="message time: header.stamp (default; messages without a header use the receive "
        "time) or the bag's receive time",
    )
    rb.add_argument(
        "--max-gap",
        type=nonneg_float("s"),
        default=0.5,
        metavar="S",
        help="do not interpolate across gaps between messages longer than this, s (frames there "
        "are blank; 0: no limit; default %(default)s)",
    )
    rb.add_argument(
        "--skip-bad",
        action="store_true",
        help="skip IMU messages with a zero or non-finite quaternion (counted and reported; "
        "the frames around them are blank) instead of stopping at the first",
    )
    rb.add_argument(
        "--ignore-unmapped",
        action="store_true",
        help="skip messages whose ID_FIELD value no stream names instead of stopping",
    )
    rb.add_argument(
        "--msg-def",
        action="append",
        metavar="TYPE=FILE.msg",
        help="definition of a custom message type the bag does not carry (ROS 2 before Iron)",
    )
    add_force(rb)
    rb.set_defaults(func=cmd_import_rosbag)

    ct = sub.add_parser(
        "control",
        help="closed-loop shape control (seed eq. 11), simulated or on hardware",
        description="Drive a simulated tendon-driven robot to bending targets with "
        "l_dot = alpha J^+ (q_target - q_hat), q_hat from an estimator (closed loop) or f(l) "
        "(open-loop); with IMU drift, a jump, noise and an optional tip load. The run is "
        "recorded.",
    )
    ct.add_argument("--sim", action="store_true", help="the simulated plant")
    ct.add_argument("--imu-port", help="serial port of the IMU board (hardware)")
    ct.add_argument("--baud", type=int_at_least(1), default=115200, help="IMU port baud rate")
    ct.add_argument("--motor-port", help="serial port of the Dynamixel motors (hardware)")
    ct.add_argument(
        "--motor-ids",
        type=motor_ids,
        help="comma-separated motor IDs, in tendon order (hardware)",
    )
    ct.add_argument(
        "--target",
        nargs="+",
        type=finite_float("deg"),
        required=True,
        metavar="DEG",
        help="DX DY per segment for each target, deg (e.g. --target 30 0 45 0)",
    )
    ct.add_argument("--estimator", default="smoother", choices=["open-loop", *est_names])
    ct.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (see pcc reprocess --help; with open-loop, of the "
        "closed-form estimates it records)",
    )
    ct.add_argument("--segments", type=int_at_least(1), default=1)
    ct.add_argument("--length", type=positive_float("m"), default=0.375, help="total length, m")
    ct.add_argument("--hold", type=positive_float("s"), default=8.0, help="seconds per target")
    ct.add_argument("--rate", type=positive_float("Hz"), default=20.0, help="control rate, Hz")
    ct.add_argument(
        "--drift-rate", type=finite_float("deg/min"), default=1.0, help="IMU drift, deg/min"
    )
    ct.add_argument(
        "--jump-deg", type=finite_float("deg"), default=20.0, help="drift jump of the last IMU"
    )
    ct.add_argument("--jump-at", type=nonneg_float("s"), default=6.0, help="time of the jump, s")
    ct.add_argument(
        "--load", type=finite_float("deg"), default=0.0, help="bending a tip load adds, deg"
    )
    ct.add_argument(
        "--load-from", type=nonneg_float("s"), default=2.0, help="load from this time, s"
    )
    ct.add_argument(
        "--noise", type=nonneg_float("deg"), default=0.3, help="IMU orientation noise, deg"
    )
    ct.add_argument("--seed", type=int_at_least(0), default=0)
    ct.add_argument(
        "--spool-radius", type=positive_float("m"), default=0.01, help="motor spool radius, m"
    )
    ct.add_argument(
        "--max-bend",
        type=number("deg", gt=0.0, le=180.0),
        default=DEFAULT_MAX_BEND_DEG,
        metavar="DEG",
        help="largest bend per segment, deg: targets beyond it are refused, and the tendons' "
        "soft limits are the travel it needs from straight (default %(default)s)",
    )
    ct.add_argument(
        "--in-process",
        action="store_true",
        help="step plant, IMUs and controller in one loop as fast as possible, instead of in "
        "real time through the emulated IMU board and motors",
    )
    ct.add_argument("--record", required=True, metavar="DIR", help="recording folder to write")
    add_force(ct)
    ct.set_defaults(func=cmd_control)

    b = sub.add_parser(
        "bench",
        help="speed benchmarks (table)",
        description="Throughput and per-frame latency of every estimator (2 segments).",
    )
    b.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pcc`` console script."""
    from .signals import Terminated, exit_signals_as_exceptions

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # SIGTERM / SIGHUP unwind like Ctrl-C: every finally and with on the way out runs
        # (motors torque off, recordings closed), then one line and 128 + the signal.
        with exit_signals_as_exceptions():
            return int(args.func(args) or 0)
    except (PccError, OSError) as e:  # user-facing faults; anything else is a bug: traceback
        if args.debug:
            raise
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"pcc: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pcc: interrupted", file=sys.stderr)
        return 130
    except Terminated as e:
        print(f"pcc: terminated ({e})", file=sys.stderr)
        return 128 + e.signum


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
