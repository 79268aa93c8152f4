"""Exact projection onto a polyhedron by least-distance programming (Lawson & Hanson 1974,
*Solving Least Squares Problems*, ch. 23), with SciPy's active-set NNLS.

``min ‖x‖  s.t.  G x ≥ h`` is solved through the NNLS problem
``min_{y ≥ 0} ‖E y − f‖``, ``E = [Gᵀ; hᵀ]``, ``f = (0, …, 0, 1)``: with ``r = E y − f``,
the problem is infeasible iff ``r = 0``, and otherwise ``x = −r[:m]/r[m]``. NNLS is a finite
active-set method, so the result is exact up to rounding; callers check the residual.
"""

import numpy as np
from scipy.optimize import nnls

OK, INFEASIBLE, FAILED = "ok", "infeasible", "failed"


def least_distance(G: np.ndarray, h: np.ndarray, maxiter: int | None = None):
    """``(x, status)``: ``x = argmin ‖x‖ s.t. G x ≥ h`` and ``"ok"``, or ``(None,
    "infeasible")``, or ``(None, "failed")`` when NNLS hits its iteration limit."""
    m = G.shape[1]
    if G.shape[0] == 0:
        return np.zeros(m), OK
    E = np.empty((m + 1, G.shape[0]))
    E[:m] = G.T
    E[m] = h
    f = np.zeros(m + 1)
    f[m] = 1.0
    try:
        y, _ = nnls(E, f, maxiter=maxiter)
    except RuntimeError:  # iteration limit
        return None, FAILED
    except ValueError:  # non-finite data (an overflowed row or target): a failed solve
        return None, FAILED
    r = E @ y - f
    if abs(r[m]) < 1e-12:
        return None, INFEASIBLE
    return -r[:m] / r[m], OK


def project(u0: np.ndarray, C: np.ndarray, d: np.ndarray):
    """``(argmin ‖u − u0‖ s.t. C u ≥ d, status)``; ``u`` is ``None`` unless status is "ok"."""
    x, status = least_distance(C, d - C @ u0)
    return (None if x is None else u0 + x), status
