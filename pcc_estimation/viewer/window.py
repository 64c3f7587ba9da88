"""Live 3D view of the reconstructed shape, in a process of its own.

The live loop offers each estimate through a one-slot queue (``offer`` never waits: when the
view is slower than the stream it shows the newest shape and skips the others). With ``png``
the view draws off-screen into that file instead of a window (headless machines, tests).
"""

from __future__ import annotations

import multiprocessing as mp
import queue
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..model.pcc import backbone_points

if TYPE_CHECKING:
    from .scene import LiveEstimate

__all__ = ["ShapeView"]


def _run(q: mp.Queue, lengths: NDArray, R_W_0: NDArray, png: str | None) -> None:
    import matplotlib

    if png:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    total = float(np.sum(lengths))
    ax.set(
        xlim=(-total, total),
        ylim=(-total, total),
        zlim=(-total, total),
        xlabel="x [m]",
        ylabel="y [m]",
        zlabel="z [m]",
    )
    (line,) = ax.plot([], [], [], lw=3)
    title = ax.set_title("")
    while True:
        item = q.get()
        if item is None:
            break
        t, q_hat, L = item
        pts = backbone_points(q_hat, lengths if L is None else L, R_W_0)
        line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
        title.set_text(f"t = {t:.2f} s")
        if png:
            fig.savefig(png)
        else:
            plt.pause(0.001)
    plt.close(fig)


class ShapeView:
    """A view process; ``offer(estimate)`` hands it the newest shape without waiting."""

    def __init__(self, lengths: NDArray, R_W_0: NDArray, png: str | None = None) -> None:
        ctx = mp.get_context("spawn")
        self._q: mp.Queue = ctx.Queue(maxsize=1)
        self.skipped = 0
        self._proc = ctx.Process(
            target=_run, args=(self._q, np.asarray(lengths), np.asarray(R_W_0), png), daemon=True
        )
        self._proc.start()

    def offer(self, est: LiveEstimate) -> None:
        """Show the estimate (its ``t``, s; ``q`` (n, 2), rad; ``lengths`` (n,), m, where
        estimated), or drop it if the view is still busy."""
        L = None if est.lengths is None else np.asarray(est.lengths)
        try:
            self._q.put_nowait((float(est.t), np.asarray(est.q), L))
        except queue.Full:
            self.skipped += 1

    def close(self) -> None:
        """Stop the view (waits a little for it to finish its last frame)."""
        try:
            self._q.put(None, timeout=2.0)
        except queue.Full:
            pass
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.terminate()
