"""Thread limits for the small dense linear algebra of the package.

The solves here are tiny (a minimum-snap KKT system of a few hundred unknowns, 4-variable QPs):
a multithreaded BLAS spends more on waking and synchronizing its threads than on the work, and
on a busy machine it waits for cores (measured on a loaded 2-core machine, minimum snap at 20
waypoints: 9.7 ms CPU median and up to 108 ms wall with OpenBLAS's two threads, 2.3 ms CPU and
at most 8 ms wall with one; ``python -m benchmarks.blas_threads``). :func:`single_threaded_blas`
limits BLAS/LAPACK to one thread for the duration of a ``with`` block, through threadpoolctl,
and restores the previous limits afterwards; it is used around the minimum-snap solve and
around every flight.
"""

from __future__ import annotations

import contextlib

_CONTROLLER = None


def _controller():
    global _CONTROLLER
    if _CONTROLLER is None:  # enumerating the loaded libraries costs ~0.1 ms: do it once
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


@contextlib.contextmanager
def single_threaded_blas():
    """``with single_threaded_blas(): ...`` runs the block with BLAS limited to one thread."""
    with _controller().limit(limits=1, user_api="blas"):
        yield


def blas_threads() -> list[int]:
    """The current thread counts of the loaded BLAS libraries (for tests and benchmarks)."""
    from threadpoolctl import threadpool_info

    return [int(info["num_threads"]) for info in threadpool_info() if info["user_api"] == "blas"]
