"""``pcc reprocess``: run one estimator over a recording."""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
import time
from collections import Counter
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..argtypes import int_at_least, number
from ..errors import PccError
from ..estimators import ESTIMATORS
from ..progress import Progress
from ..recording import CHUNK_ROWS, FrameChunks, Meta, Recording
from .common import (
    CliError,
    _check_output,
    _describe_mounting,
    _estimator,
    _estimator_help,
    _load,
    _parameters_help,
    _parse_kv,
    _report_tendon_notes,
    _report_twist_mismatch,
    add_calibration_method,
    add_common,
    add_force,
)


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``reprocess`` and its options."""
    r = sub.add_parser(
        "reprocess",
        help="run an estimator over a recording",
        description="Run one estimator over a recording and write the estimate CSV "
        "(one row per input frame, same t).",
        epilog=_estimator_help() + "\n\n" + _parameters_help(),
    )
    r.add_argument("recording", metavar="REC", help="recording folder")
    r.add_argument(
        "--estimator",
        required=True,
        choices=list(ESTIMATORS),
        help="the estimator (assumptions and parameters below)",
    )
    r.add_argument("--out", required=True, metavar="FILE", help="estimate CSV to write")
    r.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="estimator parameter (repeatable), e.g. max_iter=50",
    )
    r.add_argument(
        "--mocap-base", action="store_true", help="take R_W_0 from mc_base in the straight window"
    )
    r.add_argument(
        "--workers",
        type=int_at_least(1),
        metavar="N",
        help="smoother with batch=1: solve its chunks (chunk=, overlap=) on N local Dask worker "
        "processes (needs the dask extra). Default: here, one after the other, which on 2 "
        "cores is the faster up to hours of data (a local cluster takes 5-7 s to start)",
    )
    r.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="... or on this Dask scheduler, e.g. tcp://host:8786 (needs the dask extra)",
    )
    r.add_argument(
        "--chunk-frames",
        type=number(ge=1, integer=True),
        default=CHUNK_ROWS,
        metavar="N",
        help="read, estimate and write the recording this many frames at a time (memory "
        "bounded whatever its length; the same estimate as in one piece). The smoother with "
        "batch=1 and --calibration self need the whole recording and read it whole",
    )
    add_calibration_method(r)
    add_common(r)
    add_force(r)
    r.set_defaults(func=run)
    return r


def run(args: argparse.Namespace) -> int:
    """Calibrate, run the estimator and write its estimate CSV (in chunks where it can)."""
    from ..output import recording_inputs

    out = _check_output(args, args.out, kind="file", inputs=recording_inputs(args.recording))
    if args.calibration == "self":  # the twists from all the motion: the whole recording
        return _run_whole(args, out)
    chunks = FrameChunks(args.recording, skip_bad=args.skip_bad, rows=args.chunk_frames)
    try:
        est = _estimator(args.estimator, _parse_kv(args.param), chunks)
        _chunk_mapper(args, est)  # --workers / --scheduler: refused here for other estimators
        if est.resumable:
            return _run_chunked(args, out, chunks, est)
    except PccError:
        # The whole-file reader checks every row before anything else is done: a problem of
        # the file it would have reported comes first.
        chunks.finish()
        raise
    finally:
        chunks.close()
    return _run_whole(args, out)  # e.g. the batch smoother: one solve over all frames


def _run_whole(args: argparse.Namespace, out: Path) -> int:
    """The recording read whole, calibrated, estimated and written (what needs it all)."""
    from ..calibration import calibrate
    from ..output import atomic_to_csv

    rec = _load(args.recording, args.skip_bad)
    est = _estimator(args.estimator, _parse_kv(args.param), rec)
    cal = calibrate(rec, use_mocap_base=args.mocap_base, method=args.calibration)
    _report_calibration(cal)
    _report_twist_mismatch(rec, cal)
    extra = _chunk_mapper(args, est)
    label = f"pcc reprocess: {args.estimator} on {args.recording}"
    with Progress(label, len(rec), enabled=not args.quiet) as progress:
        t0 = time.perf_counter()
        df = est.run(rec, cal, progress=progress, **extra)
        dt = time.perf_counter() - t0
    atomic_to_csv(df, out, index=False)
    _print_diagnostics(_diagnostic_counts(df))
    _print_wrote(out, args.estimator, len(rec), dt)
    return 0


def _chunk_mapper(args: argparse.Namespace, est: Any) -> dict[str, Any]:
    """``run``'s ``map_chunks`` for the smoother's chunked batch mode (Dask workers: local
    processes, or ``--scheduler``), as keyword arguments; none to solve the chunks here (the
    default, and ``--workers 1``) or for any other estimator."""
    chunked = getattr(est.params, "batch", False) and hasattr(est.params, "chunk")
    if not chunked:
        if args.workers or args.scheduler:
            raise CliError(
                "--workers/--scheduler: only the smoother's batch mode (--param batch=1) "
                "runs in parallel"
            )
        return {}
    if not args.scheduler and (args.workers or 1) == 1:
        return {}
    if importlib.util.find_spec("distributed") is None:
        option = "--scheduler" if args.scheduler else "--workers"
        raise CliError(f"{option}: Dask is not installed: pip install 'pcc-estimation[dask]'")
    from ..sweep import run_tasks

    return {"map_chunks": partial(run_tasks, scheduler=args.scheduler, workers=args.workers)}


# Frames held while the calibration windows are read (a few chunks, as a rule). Windows that
# reach further into a recording: only their own rows are kept, and the recording is read a
# second time to be estimated.
_HOLD_FRAMES = 262144


def _run_chunked(args: argparse.Namespace, out: Path, chunks: FrameChunks, est: Any) -> int:
    """Chunk by chunk: the rows calibration needs (the windows at the start) held until they
    are all read, then each chunk estimated from the state the one before left and appended to
    the output (written atomically: a failure leaves no part of it). Windows longer than
    ``_HOLD_FRAMES``: their rows only are kept, and a second pass estimates."""
    from ..calibration import calibrate
    from ..output import append_csv, atomic_path

    for note in chunks.notes:
        print(f"pcc: note: {note}", file=sys.stderr)
    horizon = _calibration_horizon(chunks.meta)
    held: list[Recording] = []
    held_frames = 0
    windows: list[Recording] | None = None  # the windows' rows alone, once held is too long
    cal = None
    counts: Counter[str] = Counter()
    columns: list[str] | None = None
    dt = 0.0
    label = f"pcc reprocess: {args.estimator} on {args.recording}"
    progress = Progress(label, _count_lines(Path(chunks.source)), enabled=not args.quiet)
    with (
        atomic_path(out) as tmp,
        open(tmp, "wb") as fh,
        tempfile.TemporaryFile() as spool,
        progress,
    ):
        motion = _MotionSpool(spool, chunks.meta)

        def estimate(piece: Recording) -> None:
            nonlocal columns, dt
            done = progress.done
            t0 = time.perf_counter()
            df = est.run(piece, progress=progress, resume=True)
            dt += time.perf_counter() - t0
            if progress.done == done:  # a vectorised run: its frames at once
                progress.update(len(piece))
            if columns is None:
                columns = [str(c) for c in df.columns]
            elif list(df.columns) != columns:
                if set(df.columns) != set(columns):
                    raise RuntimeError(
                        f"{est.name}: a chunk's estimate has columns {list(df.columns)}, the "
                        f"first had {columns}"
                    )
                df = df[columns]
            append_csv(df, fh, header=fh.tell() == 0)
            counts.update(_diagnostic_counts(df))

        for chunk in chunks:
            motion.add(chunk)
            if cal is not None:
                estimate(chunk)
                continue
            if windows is None:
                held.append(chunk)
                held_frames += len(chunk)
                if held_frames > _HOLD_FRAMES:
                    windows = [_window_rows(c) for c in held]
                    held = []
            else:
                windows.append(_window_rows(chunk))
            if np.any(chunk.valid & (chunk.t > horizon)):  # calibration has all it reads
                cal = _calibrate_held(args, held if windows is None else windows, calibrate)
                est.reset(cal)
                if windows is not None:
                    break  # the frames before are not held: estimated in a second pass
                for piece in held:
                    estimate(piece)
                held = []
        if cal is None:  # the recording ends inside the calibration windows
            cal = _calibrate_held(args, held if windows is None else windows, calibrate)
            est.reset(cal)
            if windows is None:
                for piece in held:
                    estimate(piece)
        if windows is not None:
            chunks.finish()  # the first pass's checks, to its end
            spool.seek(0)
            spool.truncate()
            motion.count = 0
            chunks = FrameChunks(args.recording, skip_bad=args.skip_bad, rows=args.chunk_frames)
            try:
                for chunk in chunks:
                    motion.add(chunk)
                    estimate(chunk)
            finally:
                chunks.close()
        _report_twist_mismatch(motion.recording(chunks), cal)
    _report_skipped(chunks)
    _print_diagnostics(counts)
    _print_wrote(out, args.estimator, chunks.frames, dt)
    return 0


def _window_rows(chunk: Recording) -> Recording:
    """The valid rows of ``chunk`` inside the calibration windows (straight, bends, motion
    capture): all that calibration reads of it."""
    spec = chunk.meta.calibration
    t = chunk.t
    inside = t <= spec.straight_until
    for w in spec.bends:
        inside |= (t > w.start) & (t <= w.end)
    if spec.mocap_until is not None:
        inside |= t <= spec.mocap_until
    keep = chunk.valid & inside
    return Recording(
        meta=chunk.meta,
        t=t[keep],
        quat_wxyz=chunk.quat_wxyz[keep],
        frames=chunk.frames[keep].reset_index(drop=True),
        valid=chunk.valid[keep],
        source=chunk.source,
    )


def _calibration_horizon(meta: Meta) -> float:
    """The last time calibration reads, s: the end of the straight, bend and motion-capture
    windows (rows after the first valid one past it are not needed to calibrate)."""
    spec = meta.calibration
    ends = [spec.straight_until] + [w.end for w in spec.bends]
    if spec.mocap_until is not None:
        ends.append(spec.mocap_until)
    return max(ends)


def _calibrate_held(args: argparse.Namespace, held: list[Recording], calibrate: Any) -> Any:
    """Calibrate from the held chunks (all the rows calibration reads) and report it."""
    first = held[0]
    rec = Recording(
        meta=first.meta,
        t=np.concatenate([c.t for c in held]),
        quat_wxyz=np.concatenate([c.quat_wxyz for c in held]),
        frames=pd.concat([c.frames for c in held], ignore_index=True),
        valid=np.concatenate([c.valid for c in held]),
        bad_rows=tuple(b for c in held for b in c.bad_rows),
        source=first.source,
        meta_source=str(Path(first.source).with_name("meta.json")),
    )
    cal = calibrate(rec, use_mocap_base=args.mocap_base, method=args.calibration)
    _report_calibration(cal)
    return cal


class _MotionSpool:
    """The valid frames after the straight window (time and reports), spooled to a temporary
    file as the chunks pass: the twist-mismatch check thins them by their count, known only
    at the end (the same frames as on the whole recording, without holding them)."""

    def __init__(self, fh: Any, meta: Meta) -> None:
        self.fh, self.meta = fh, meta
        self.width = 1 + 4 * meta.robot.n
        self.count = 0

    def add(self, chunk: Recording) -> None:
        use = chunk.valid & (chunk.t > self.meta.calibration.straight_until)
        k = int(use.sum())
        if k:
            block = np.empty((k, self.width))
            block[:, 0] = chunk.t[use]
            block[:, 1:] = chunk.quat_wxyz[use].reshape(k, -1)
            self.fh.write(block.tobytes())
            self.count += k

    def recording(self, chunks: FrameChunks) -> Recording:
        """The frames the check uses (:func:`~pcc_estimation.calibration.twist_mismatch`
        thins to ``CHECK_MAX_FRAMES``), as a recording of those alone."""
        from ..calibration.self_twist import CHECK_MAX_FRAMES, thinned

        self.fh.flush()
        use = thinned(self.count, CHECK_MAX_FRAMES, self.meta.rate_hz)
        row = 8 * self.width
        k = len(use)
        rows = np.empty((k, self.width))
        # One read per run of consecutive frames kept: a memory map would count the pages
        # around each (the kernel's read-ahead), most of the spool, in this process's memory.
        breaks = np.flatnonzero(np.diff(use) != 1) + 1
        for run in np.split(np.arange(k), breaks):
            self.fh.seek(int(use[run[0]]) * row)
            block = np.frombuffer(self.fh.read(row * len(run)), dtype=float)
            rows[run] = block.reshape(len(run), self.width)
        return Recording(
            meta=self.meta,
            t=rows[:, 0].copy(),
            quat_wxyz=rows[:, 1:].reshape(k, self.meta.robot.n, 4).copy(),
            frames=pd.DataFrame({"t": rows[:, 0]}),
            valid=np.ones(k, dtype=bool),
            source=chunks.source,
            meta_source=chunks.meta_source,
        )


def _count_lines(csv: Path) -> int:
    """Data lines of ``csv`` (for the progress total: newlines less the header's)."""
    lines = 0
    with open(csv, "rb") as fh:
        while block := fh.read(1 << 20):
            lines += block.count(b"\n")
    return max(lines - 1, 0)


def _report_calibration(cal: Any) -> None:
    """The estimated mountings and the tendons' notes, as calibration gave them."""
    if cal.mounting is not None:
        for line in _describe_mounting(cal):
            print(line)
    _report_tendon_notes(cal)


def _report_skipped(chunks: FrameChunks) -> None:
    """The rows skipped as bad, one line (as :func:`.common._load` says it)."""
    bad = chunks.bad_rows
    if bad:
        first = "; ".join(str(b) for b in bad[:3])
        more = f" (+{len(bad) - 3} more)" if len(bad) > 3 else ""
        print(
            f"pcc: skipped {len(bad)} bad row(s) of {chunks.frames} in {chunks.source}: "
            f"{first}{more}",
            file=sys.stderr,
        )


def _print_wrote(out: Path, name: str, frames: int, dt: float) -> None:
    print(
        f"wrote {out}: {name} on {frames} frames in {dt:.3f} s "
        f"({1e6 * dt / max(frames, 1):.1f} us/frame)"
    )


def _diagnostic_counts(df: pd.DataFrame) -> Counter[str]:
    """How many warnings of each kind the estimator left in its diagnostic columns."""
    counts: Counter[str] = Counter()
    for suffix, flag in (("_converged", 0), ("_held", 1), ("_ambiguous", 1)):
        cols = [c for c in df.columns if c.endswith(suffix)]
        if cols:
            counts[suffix] = int((df[cols] == flag).to_numpy().sum())
    return counts


def _print_diagnostics(counts: Counter[str]) -> None:
    """One line per kind of warning the estimator left in its diagnostic columns."""
    msgs = []
    if counts["_converged"]:
        msgs.append(
            f"{counts['_converged']} segment solve(s) hit the iteration cap (see seg*_converged)"
        )
    if counts["_held"]:
        msgs.append(
            f"drift unobservable and held in {counts['_held']} IMU-frame(s) "
            "(see imu*_observability)"
        )
    if counts["_ambiguous"]:
        msgs.append(
            f"two drift roots close together in {counts['_ambiguous']} IMU-frame(s) (imu*_root_gap)"
        )
    for m in msgs:
        print(f"pcc: note: {m}", file=sys.stderr)
