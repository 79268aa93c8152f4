"""Small helpers around Drake's ``AutoDiffXd`` for gradients of user functions."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff


def as_vector(x, size: int, name: str) -> np.ndarray:
    """Return ``x`` as a 1-D array of length ``size`` (any scalar type) or raise ValueError."""
    arr = np.asarray(x)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.shape != (size,):
        raise ValueError(f"{name}: expected a vector of length {size}, got shape {arr.shape}")
    return arr


def jacobian(fn: Callable, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Value and Jacobian of ``fn`` at float vector ``x`` by forward-mode ``AutoDiffXd``.

    ``fn`` must accept a 1-D object array of ``AutoDiffXd`` and return a scalar or a 1-D array.
    Returns ``(value, J)`` with ``J`` of shape ``(m, n)`` (``m = 1`` for a scalar ``fn``).
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    xa = InitializeAutoDiff(x).reshape(-1)
    ya = np.atleast_1d(np.asarray(fn(xa), dtype=object)).reshape(-1)
    value = ExtractValue(ya).reshape(-1)
    J = ExtractGradient(ya)
    if J.shape[1] == 0:  # fn did not depend on x
        J = np.zeros((ya.size, x.size))
    return value, J
