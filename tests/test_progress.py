"""Progress on stderr: a plain line now and then when it is not a terminal, stdout untouched."""

from __future__ import annotations

import io
import subprocess
import sys

from pcc_estimation.cli import main
from pcc_estimation.progress import Progress


def test_plain_lines_off_a_terminal_and_none_when_quiet():
    out = io.StringIO()
    with Progress("pcc x: task", 4, stream=out, tty=False, every=0.0) as p:
        for _ in p.wrap(range(4)):
            pass
    lines = out.getvalue().splitlines()
    assert lines[0] == "pcc x: task: started"
    assert lines[1:5] == [f"pcc x: task: {k}/4 frames ({25 * k} %)" for k in range(1, 5)]
    assert lines[5].startswith("pcc x: task: done, 4/4 frames (100 %) in ")
    quiet = io.StringIO()
    with Progress("pcc x: task", 4, stream=quiet, tty=False, every=0.0, enabled=False) as p:
        list(p.wrap(range(4)))
    assert quiet.getvalue() == ""
    # a long interval: the start and end lines only
    sparse = io.StringIO()
    with Progress("pcc x: task", 4, stream=sparse, tty=False, every=1e9) as p:
        list(p.wrap(range(4)))
    assert len(sparse.getvalue().splitlines()) == 2


def test_loops_in_turn_count_into_one_bar():
    """On a terminal, the chunks of a long recording wrapped one after the other advance one
    bar to its total (tqdm's own iterator would close it after the first)."""
    out = io.StringIO()
    with Progress("pcc x: task", 6, stream=out, tty=True) as p:
        for part in ([1, 2, 3], [4, 5, 6]):
            list(p.wrap(part))
    assert p.done == 6
    assert "6/6" in out.getvalue().replace("\r", "\n").splitlines()[-1]


def test_compare_reports_progress_into_a_pipe(tmp_path):
    rec = tmp_path / "rec"
    assert main(["simulate", "--out", str(rec), "--duration", "3", "--seed", "1"]) == 0
    proc = subprocess.run(
        [sys.executable, "-m", "pcc_estimation.cli", "compare", str(rec)]
        + ["--estimators", "closed-form,reference", "--out", str(tmp_path / "cmp")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    err = proc.stderr.splitlines()
    assert "pcc compare: reference on rec: started" in err
    assert any(line.startswith("pcc compare: reference on rec: done, ") for line in err)
    assert "pcc compare:" not in proc.stdout and "reference" in proc.stdout
