"""BLAS thread limits (tcbf_drake.threads): one thread inside the block, the previous limits
restored after it, and the minimum-snap solve runs inside it."""

import numpy as np

from tcbf_drake.nominal import minsnap
from tcbf_drake.threads import blas_threads, single_threaded_blas


def test_single_threaded_blas_limits_and_restores():
    before = blas_threads()
    assert before, "numpy's BLAS is loaded, so threadpoolctl must see it"
    with single_threaded_blas():
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before


def test_minimum_snap_solves_single_threaded(monkeypatch):
    seen = []
    original = minsnap._solve

    def spy(*args):
        seen.append(blas_threads())
        return original(*args)

    monkeypatch.setattr(minsnap, "_solve", spy)
    w = np.cumsum(np.random.default_rng(0).uniform(0.5, 1.0, (6, 3)), axis=0)
    minsnap.minimum_snap(w)
    assert seen and all(n == 1 for n in seen[0])
