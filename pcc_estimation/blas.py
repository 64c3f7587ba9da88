"""One BLAS thread: what this package's numerical work wants on a small, shared machine.

The estimators' linear algebra is many small problems (3x3 stacks, a smoother window's banded
system of a few hundred unknowns). OpenBLAS splits even those across its threads, and on a
loaded 2-core machine a split call waits for whichever thread the scheduler has parked: measured
here with two other jobs running, LAPACK's banded Cholesky of an 8-segment smoother window
(1152 unknowns, band 32) took 21.6 ms with OpenBLAS's default two threads and 0.6 ms with one;
a 2-segment window at 100 Hz (800 unknowns, band 8) 0.29 / 0.07 ms. Switching the count back and
forth around each call costs more than it saves (OpenBLAS restarts its threads: ~4 ms), so the
``pcc`` command sets one thread for its whole process, and so does the smoother's window solver
when it is created (:mod:`pcc_estimation.estimators.window`); a user who wants another count sets
``OPENBLAS_NUM_THREADS`` (or ``MKL_NUM_THREADS``, ``OMP_NUM_THREADS``) before numpy is
imported, and that choice stands.
"""

from __future__ import annotations

import os
import sys

__all__ = ["BLAS_THREAD_VARIABLES", "single_blas_thread"]

#: The environment variables the common BLAS builds read when they load.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS")


def single_blas_thread() -> None:
    """Run BLAS/LAPACK on one thread in this process and in the processes it starts.

    Sets the environment variables (unless the user set them: their choice stands) for child
    processes, e.g. Dask workers, and for a numpy not yet imported; for one already loaded,
    limits its thread pools through ``threadpoolctl``.
    """
    chosen = any(name in os.environ for name in BLAS_THREAD_VARIABLES)
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    if chosen or "numpy" not in sys.modules:
        return
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")
