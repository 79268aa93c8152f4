"""Minimum-snap trajectories through waypoints (Sec. 4.3; Mellinger & Kumar 2011,
Richter, Bry & Roy 2016), solved as an equality-constrained QP with Drake's
``MathematicalProgram`` and returned as a Drake ``PiecewisePolynomial``.

Problem, per axis, with M segments of degree 7 on durations T_k::

    min  Σ_k ∫_0^{T_k} (p_k⁽⁴⁾(t))² dt
    s.t. p_k(0) = w_k, p_k(T_k) = w_{k+1}                        (waypoint interpolation)
         p_k⁽ⁿ⁾(T_k) = p_{k+1}⁽ⁿ⁾(0), n = 1..4                     (continuity up to snap)
         p⁽ⁿ⁾ = 0 at both ends, n = 1..3                          (rest to rest: v, a, j)

Each segment is written in normalized time τ = t/T_k, so ``p_k(t) = Σ_j c_kj τ^j`` and the
cost of a segment is ``T_k^{-7} cᵀ Q₄ c`` with the exact ∫₀¹ Gram matrix ``Q₄`` of the 4th
derivative. The trajectory is *not* collision-checked (as in the paper).

Time allocation (:func:`allocate_times`): each segment of length L gets the duration of a
rest-to-rest trapezoidal velocity profile with limits ``v_max``, ``a_max``
(``L/v + v/a`` if ``L ≥ v²/a``, else ``2√(L/a)``). After the solve, the peak speed and
acceleration are sampled; if either limit is exceeded, all durations are scaled by
``α = max(v_peak/v_max, √(a_peak/a_max))`` (a uniform time scaling of a minimum-snap solution
is again minimum-snap, with the same normalized coefficients, so this meets both limits at
the sampled points without a second solve).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np
from pydrake.polynomial import Polynomial
from pydrake.solvers import ChooseBestSolver, MakeSolver, MathematicalProgram
from pydrake.trajectories import PiecewisePolynomial

from tcbf_drake.threads import single_threaded_blas

DEGREE = 7
NC = DEGREE + 1


def _deriv_row(n: int, tau: float) -> np.ndarray:
    """Row r with ``r @ c = dⁿ/dτⁿ Σ c_j τ^j`` at τ (a fresh array; the rows at τ = 0, 1 that
    the constraints use are tabulated once in :data:`_ROWS`)."""
    row = np.zeros(NC)
    for j in range(n, NC):
        row[j] = factorial(j) / factorial(j - n) * tau ** (j - n)
    return row


#: ``_ROWS[tau][n]``: :func:`_deriv_row` ``(n, tau)`` for τ ∈ {0, 1}, n = 0..4.
_ROWS = {tau: [_deriv_row(n, float(tau)) for n in range(5)] for tau in (0, 1)}


def _snap_gram() -> np.ndarray:
    """``Q₄[i, j] = ∫₀¹ (dⁿτ^i)(dⁿτ^j) dτ`` for n = 4, exact."""
    Q = np.zeros((NC, NC))
    for i in range(4, NC):
        for j in range(4, NC):
            ci = factorial(i) / factorial(i - 4)
            cj = factorial(j) / factorial(j - 4)
            Q[i, j] = ci * cj / (i + j - 7)
    return Q


_Q4 = _snap_gram()


@dataclass
class MinimumSnapConfig:
    """Time allocation limits. v_max [m/s] > 0, a_max [m/s²] > 0."""

    v_max: float = 1.5
    a_max: float = 2.0


def allocate_times(waypoints, v_max: float, a_max: float) -> np.ndarray:
    """Trapezoidal-profile durations per segment (see module docstring) [s]."""
    if not (v_max > 0 and a_max > 0):
        raise ValueError(f"allocate_times: v_max and a_max must be > 0, got {v_max}, {a_max}")
    L = np.linalg.norm(np.diff(np.asarray(waypoints, dtype=float), axis=0), axis=1)
    if np.any(L <= 0):
        raise ValueError("allocate_times: consecutive waypoints must differ")
    return np.where(L >= v_max**2 / a_max, L / v_max + v_max / a_max, 2.0 * np.sqrt(L / a_max))


def _qp_matrices(w: np.ndarray, T: np.ndarray):
    """Cost ``H`` and constraints ``A c = B`` (one column of ``B`` per axis), scaled.

    The scaling leaves the minimizer unchanged but conditions the KKT system: unit-norm
    constraint rows, and a cost normalized by its largest entry.
    """
    M, d = len(T), w.shape[1]
    rows, rhs = [], []

    def row(k, n, tau):
        r = np.zeros(M * NC)
        r[k * NC : (k + 1) * NC] = _ROWS[int(tau)][n] / T[k] ** n
        return r

    zero = np.zeros(d)
    for k in range(M):
        rows += [row(k, 0, 0.0), row(k, 0, 1.0)]
        rhs += [w[k], w[k + 1]]
    for n in (1, 2, 3):
        rows += [row(0, n, 0.0), row(M - 1, n, 1.0)]
        rhs += [zero, zero]
    for k in range(M - 1):
        for n in (1, 2, 3, 4):
            rows.append(row(k, n, 1.0) - row(k + 1, n, 0.0))
            rhs.append(zero)
    A, B = np.array(rows), np.array(rhs)
    H = np.zeros((M * NC, M * NC))
    for k in range(M):
        H[k * NC : (k + 1) * NC, k * NC : (k + 1) * NC] = _Q4 / T[k] ** 7
    scale = np.linalg.norm(A, axis=1)
    return H / np.max(np.abs(H)), A / scale[:, None], B / scale[:, None]


def _solve(w: np.ndarray, T: np.ndarray, method: str) -> list[np.ndarray]:
    """Coefficients (M, 8) per axis in normalized time.

    ``method="kkt"`` solves the QP's KKT system ``[2H Aᵀ; A 0][c; λ] = [0; B]`` exactly, all
    axes at once (one factorization); ``method="mathematical_program"`` builds a Drake
    ``MathematicalProgram`` per axis, for which Drake picks its exact equality-constrained QP
    solver. Both give the same minimizer (tested).
    """
    H, A, B = _qp_matrices(w, T)
    M, n, m = len(T), H.shape[0], A.shape[0]
    if method == "kkt":
        K = np.zeros((n + m, n + m))
        K[:n, :n] = 2.0 * H
        K[:n, n:] = A.T
        K[n:, :n] = A
        rhs = np.zeros((n + m, B.shape[1]))
        rhs[n:] = B
        sol = np.linalg.solve(K, rhs)  # (LAPACK's LDLᵀ, scipy assume_a="sym", measured slower)
        return [sol[:n, j].reshape(M, NC) for j in range(B.shape[1])]
    if method != "mathematical_program":
        raise ValueError(
            f"minimum_snap: unknown method {method!r}; valid names are "
            "['kkt', 'mathematical_program']"
        )
    out = []
    for j in range(B.shape[1]):
        prog = MathematicalProgram()
        c = prog.NewContinuousVariables(n, "c")
        prog.AddQuadraticCost(2.0 * H, np.zeros(n), c, is_convex=True)
        prog.AddLinearEqualityConstraint(A, B[:, j], c)
        result = MakeSolver(ChooseBestSolver(prog)).Solve(prog)
        if not result.is_success():
            raise RuntimeError(f"minimum snap QP failed: {result.get_solution_result()}")
        out.append(result.GetSolution(c).reshape(M, NC))
    return out


def _peaks(coeffs: list[np.ndarray], T: np.ndarray, per_segment: int = 40):
    """Peak speed and acceleration norms sampled at ``per_segment`` points per segment (both
    ends included; the same samples as the whole trajectory's ``linspace`` at 40·M + 1 points
    when the durations are equal), from the normalized coefficients:
    ``ṗ = Σ j c_j τ^{j−1} / T``, ``p̈ = Σ j (j−1) c_j τ^{j−2} / T²``."""
    C = np.stack(coeffs, axis=-1)  # (M, NC, d)
    tau = np.linspace(0.0, 1.0, per_segment + 1)
    j = np.arange(NC)
    V1 = (j[1:, None] * tau[None, :] ** (j[1:, None] - 1)).T  # (S, NC-1)
    V2 = (j[2:, None] * (j[2:, None] - 1) * tau[None, :] ** (j[2:, None] - 2)).T
    vel = np.einsum("sj,mjd->msd", V1, C[:, 1:, :]) / T[:, None, None]
    acc = np.einsum("sj,mjd->msd", V2, C[:, 2:, :]) / T[:, None, None] ** 2
    return float(np.linalg.norm(vel, axis=-1).max()), float(np.linalg.norm(acc, axis=-1).max())


def _to_piecewise(coeffs: list[np.ndarray], T: np.ndarray, t0: float) -> PiecewisePolynomial:
    breaks = np.concatenate([[t0], t0 + np.cumsum(T)])
    polys = []
    for k in range(len(T)):
        scale = T[k] ** -np.arange(NC)  # c_j τ^j = (c_j / T^j) (t - t_k)^j
        polys.append(np.array([[Polynomial(coeffs[d][k] * scale)] for d in range(len(coeffs))]))
    return PiecewisePolynomial(polys, breaks.tolist())


def snap_cost(traj: PiecewisePolynomial, num: int = 64) -> float:
    """∫‖p⁽⁴⁾‖² dt by Gauss-Legendre quadrature per segment (exact for degree ≤ 2num−1)."""
    snap = traj.derivative(4)
    xg, wg = np.polynomial.legendre.leggauss(num)
    total = 0.0
    for k in range(traj.get_number_of_segments()):
        a, b = traj.start_time(k), traj.end_time(k)
        ts = 0.5 * (b - a) * xg + 0.5 * (a + b)
        vals = np.array([snap.value(t).ravel() for t in ts])
        total += 0.5 * (b - a) * float(wg @ np.sum(vals**2, axis=1))
    return total


def minimum_snap(
    waypoints,
    durations=None,
    config: MinimumSnapConfig | None = None,
    t0: float = 0.0,
    method: str = "kkt",
) -> PiecewisePolynomial:
    """Rest-to-rest minimum-snap trajectory through ``waypoints`` (K, d), K ≥ 2.

    Args:
        waypoints: (K, d) positions [m].
        durations: optional (K−1,) segment durations [s]; if given, used as is (no scaling).
        config: limits for the time allocation (used when ``durations`` is None).
        t0: start time [s].
        method: ``"kkt"`` (exact closed form of the QP, default) or
            ``"mathematical_program"`` (Drake ``MathematicalProgram``), see :func:`_solve`.

    Returns:
        ``PiecewisePolynomial`` of shape (d, 1), degree 7, breaks at the waypoints.

    The limit scaling needs no second solve: in normalized time the coefficients do not
    change when every duration is multiplied by the same α.
    """
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 2 or w.shape[0] < 2:
        raise ValueError(f"minimum_snap: waypoints must be (K >= 2, d), got shape {w.shape}")
    config = config or MinimumSnapConfig()
    fixed = durations is not None
    if fixed:
        T = np.asarray(durations, dtype=float)
    else:
        T = allocate_times(w, config.v_max, config.a_max)
    if not np.all(np.isfinite(w)):
        raise ValueError("minimum_snap: waypoints must be finite numbers")
    if T.shape != (w.shape[0] - 1,) or not np.all(np.isfinite(T) & (T > 0)):
        raise ValueError(f"minimum_snap: durations must be {w.shape[0] - 1} positive numbers")
    if np.any(np.linalg.norm(np.diff(w, axis=0), axis=1) <= 0):
        raise ValueError("minimum_snap: consecutive waypoints must differ")
    with single_threaded_blas():  # a tiny dense solve: threads only cost (tcbf_drake.threads)
        coeffs = _solve(w, T, method)
    if fixed:
        return _to_piecewise(coeffs, T, t0)
    v, a = _peaks(coeffs, T)
    alpha = max(v / config.v_max, np.sqrt(a / config.a_max))
    return _to_piecewise(coeffs, T * alpha * (1.0 + 1e-9) if alpha > 1.0 else T, t0)
