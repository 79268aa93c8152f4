"""Sampled check of CBF validity (Definition 1) for affine CBF rows, with a local falsifier.

A barrier ``b`` is a valid CBF (Definition 1, eq. (1) of the paper) when at every state

    sup_{u ∈ U} L_f b(x) + L_g b(x) u ≥ −α(b(x)).

For a QP safety filter the condition is written as affine rows ``A_i(x) u ≥ b_i(x)`` with
``A_i = L_g b_i`` and ``b_i = −α(b_i) − L_f b_i`` (eq. (19) of the paper for the transferred
barrier ``b2`` of eq. (8)). Row ``i`` satisfies Definition 1 at ``x`` iff its *margin*

    μ_i(x) = sup_{u ∈ U} A_i(x) u − b_i(x)

is ``≥ 0``; the unit of ``μ_i`` is that of ``ḃ`` (for the sphere barriers of Sec. 4: m²/s²).
The rows hold *together* at ``x`` iff the *joint margin*

    τ(x) = max { t : ∃ u ∈ U, A(x) u − b(x) ≥ t·1 }

is ``≥ 0`` (then the CBF-QP is feasible without slack; ``τ ≤ min_i μ_i``).

:func:`check_cbf_validity` evaluates both on sampled states, for an input set
``U = {u : G u ≤ h}`` or ``U = R^m``:

* ``U = R^m``: ``μ_i = +∞`` when ``A_i ≠ 0`` and ``−b_i`` when ``A_i = 0`` (closed form, no LP).
* ``U`` a bounded polytope: the sup of a linear function over ``U`` is attained at a vertex,
  so ``μ_i = max_v A_i v − b_i`` over the vertices of ``U`` (enumerated once with SciPy's
  ``HalfspaceIntersection``); this is the LP's optimum, vectorized over samples
  (``method="lp"`` solves the LP ``max A_i u s.t. G u ≤ h`` with HiGHS instead).
* ``U`` an unbounded polytope: the LP per row (``+∞`` when the LP is unbounded).
* ``τ``: the LP in ``(u, t)`` (HiGHS), ``t ≤ t_cap``; with unbounded ``U`` a value that reaches
  the cap is reported as ``+∞``. With ``joint="auto"`` the LP is skipped where its sign is
  already decided: where a single row fails (then ``τ ≤ min_i μ_i < −tol``, and
  ``joint_margins`` holds that upper bound), where a vertex of ``U`` meets all rows with margin
  ``≥ −tol`` (then ``joint_margins`` holds the vertex lower bound), and, for ``U = R^m``,
  where a direction ``u`` with ``A u > 0`` is found (then ``τ = +∞`` exactly). The violation
  counts are exact in both modes; ``joint="lp"`` makes every ``joint_margins`` entry exact.

A *violation* is a margin below ``−tol``. The falsifier then starts local descents
(Nelder–Mead on a low-dimensional parameter ``z`` of a user map ``x = perturb(x0, z)``) from
the worst samples and minimizes the worst single-row margin ``min_i μ_i``; the map keeps the
descent on the set being certified (e.g. ``R ∈ SO(3)`` and ``b ≈ 0``).

This module is generic (any state dimension, any rows); the quadrotor sampler and the
``tcbf-drake certify`` command are in :mod:`tcbf_drake.certify`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

#: Finite stand-in for ±∞ in :meth:`ValidityReport.to_dict` (JSON has no infinity).
JSON_INF = 1e300
#: Width of the angle histogram's bins [deg]; the bins cover 0–180°.
ANGLE_BIN_DEG = 10.0
_CLIP = 1e12  # objective clip of the falsifier (Nelder–Mead needs finite values)
_CHUNK = 4096  # states per vectorized block


# ---------------------------------------------------------------------------------------------
# report types
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WorstCase:
    """The sampled (state, row) pair with the lowest single-row margin.

    Attributes:
        state: the state ``x`` (list of floats, the layout of the sampled states).
        index: its index in the sampled states.
        row: the row ``i`` (barrier index) of the lowest margin.
        margin: ``μ_i(x) = sup_{u ∈ U} A_i u − b_i`` (units of ``ḃ``; ``+∞`` if unbounded).
        angle_deg: the sample's angle [deg] from ``angles`` for that row, or ``None``.
    """

    state: list
    index: int
    row: int
    margin: float
    angle_deg: float | None = None


@dataclass(frozen=True)
class AngleHistogram:
    """Violation fraction per angle bin of ``ANGLE_BIN_DEG`` degrees over 0–180°.

    With per-state angles (shape ``(S,)``) a sample counts as violating when any row fails;
    with per-row angles (shape ``(S, N)``) each (state, row) pair is binned by its own angle
    and counts as violating when that row fails. NaN angles are not binned.

    Attributes:
        edges_deg: bin edges [deg], ``0, 10, …, 180`` (the last bin includes 180).
        counts: samples (or pairs) per bin.
        violations: violating samples (or pairs) per bin.
        fraction: ``violations / counts`` per bin (NaN for an empty bin).
    """

    edges_deg: tuple
    counts: tuple
    violations: tuple
    fraction: tuple


@dataclass(frozen=True)
class FalsifiedCase:
    """Result of the falsifier's local descents on the worst single-row margin.

    Attributes:
        margin: the lowest ``min_i μ_i(x)`` found by descent (units of ``ḃ``).
        state: the state where it was found (list of floats).
        row: the row attaining it.
        sampled_worst: the lowest sampled margin (``WorstCase.margin``), for comparison.
        improved: ``margin < sampled_worst`` (descent found a worse state than sampling).
        violated: ``margin < −tol``.
        starts: number of descents run.
        evaluations: number of margin evaluations spent.
    """

    margin: float
    state: list
    row: int
    sampled_worst: float
    improved: bool
    violated: bool
    starts: int
    evaluations: int


@dataclass(frozen=True)
class ValidityReport:
    """Sampled check of Definition 1 (see module docstring for μ, τ and the modes).

    Attributes:
        samples: number of sampled states ``S``.
        rows: number of rows (barriers) ``N``.
        input_dim: dimension ``m`` of the input ``u``.
        input_set: ``"unbounded"`` (``U = R^m``) or ``"polytope"`` (``G u ≤ h``).
        input_vertices: number of vertices of a bounded ``U`` (``None`` otherwise).
        tol: violation tolerance (a margin ``< −tol`` is a violation; units of ``ḃ``).
        violations: number of violating (state, row) pairs.
        violations_per_state: ``(S,)`` int array, violating rows per state.
        violating_states: states with at least one violating row.
        fraction: ``violating_states / samples`` (Definition 1 fails at these states).
        per_row_fraction: ``(N,)`` array, fraction of states where row ``i`` fails.
        joint_violations: states where the rows cannot hold together (``τ < −tol``).
        joint_fraction: ``joint_violations / samples``.
        worst: the lowest sampled margin (:class:`WorstCase`; ``None`` when ``N = 0``).
        histogram: :class:`AngleHistogram` when ``angles`` were given, else ``None``.
        falsified: :class:`FalsifiedCase` when the falsifier ran, else ``None``.
        seed: seed of the falsifier's simplex orientations.
        margins: ``(S, N)`` single-row margins ``μ_i`` (may hold ``+∞``).
        joint_margins: ``(S,)`` joint margins ``τ`` (exact where ``joint_exact``; else the
            bound that decided the sign, see module docstring).
        joint_exact: ``(S,)`` bool, whether ``joint_margins`` is exact there.
    """

    samples: int
    rows: int
    input_dim: int
    input_set: str
    input_vertices: int | None
    tol: float
    violations: int
    violations_per_state: np.ndarray = field(repr=False)
    violating_states: int
    fraction: float
    per_row_fraction: np.ndarray
    joint_violations: int
    joint_fraction: float
    worst: WorstCase | None
    histogram: AngleHistogram | None
    falsified: FalsifiedCase | None
    seed: int
    margins: np.ndarray = field(repr=False)
    joint_margins: np.ndarray = field(repr=False)
    joint_exact: np.ndarray = field(repr=False)

    @property
    def violated(self) -> bool:
        """Whether Definition 1 failed at a sampled state or at the falsifier's state."""
        return self.violations > 0 or (self.falsified is not None and self.falsified.violated)

    def to_dict(self, per_state: bool = False) -> dict:
        """JSON-safe summary: ``±∞`` becomes ``±JSON_INF`` (1e300), NaN becomes ``None``,
        arrays become lists. The per-sample arrays (``margins``, ``joint_margins``,
        ``violations_per_state``) are left out unless ``per_state``; instead
        ``states_by_violation_count[k]`` is the number of states with exactly ``k``
        violating rows.
        """
        counts = np.bincount(self.violations_per_state, minlength=self.rows + 1)
        out = {
            "samples": self.samples,
            "rows": self.rows,
            "input_dim": self.input_dim,
            "input_set": self.input_set,
            "input_vertices": self.input_vertices,
            "tol": self.tol,
            "violations": self.violations,
            "violating_states": self.violating_states,
            "fraction": self.fraction,
            "per_row_fraction": self.per_row_fraction,
            "states_by_violation_count": counts,
            "joint_violations": self.joint_violations,
            "joint_fraction": self.joint_fraction,
            "worst": None if self.worst is None else vars(self.worst),
            "histogram": None if self.histogram is None else vars(self.histogram),
            "falsified": None if self.falsified is None else vars(self.falsified),
            "seed": self.seed,
        }
        if per_state:
            out["margins"] = self.margins
            out["joint_margins"] = self.joint_margins
            out["joint_exact"] = self.joint_exact
            out["violations_per_state"] = self.violations_per_state
        return json_safe(out)


def json_safe(value):
    """``value`` with NumPy types and arrays converted to Python, ``±∞ → ±JSON_INF`` and
    ``NaN → None`` (recursively through dicts, lists and tuples)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return JSON_INF if v > 0 else -JSON_INF
        return v
    return value


# ---------------------------------------------------------------------------------------------
# input sets
# ---------------------------------------------------------------------------------------------
def _linprog(c, A_ub, b_ub, bounds):
    from scipy.optimize import linprog

    return linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")


class _InputSet:
    """``U = {u : G u ≤ h}`` (or ``R^m``), with its vertices when bounded."""

    def __init__(self, G, h, method: str):
        self.G = self.h = self.vertices = None
        if G is None:  # the dimension m is taken from the rows
            self.m, self.kind, self.bounded = None, "unbounded", False
            return
        self.G, self.h = G, h
        self.m, self.kind = G.shape[1], "polytope"
        k = G.shape[1]
        # Chebyshev centre: max r s.t. G x + ‖G_j‖ r ≤ h, 0 ≤ r ≤ 1e3 (capped for unbounded U).
        norms = np.linalg.norm(G, axis=1)
        c = np.zeros(k + 1)
        c[-1] = -1.0
        res = _linprog(c, np.hstack([G, norms[:, None]]), h, [(None, None)] * k + [(0, 1e3)])
        if res.status == 2:
            raise ValueError("input set: {u : G u <= h} is empty (the LP is infeasible)")
        if res.status != 0:
            raise ValueError(f"input set: Chebyshev-centre LP failed ({res.message})")
        centre, radius = res.x[:k], res.x[-1]
        self.bounded = True
        extremes = []
        for j in range(k):
            for sign in (1.0, -1.0):
                e = np.zeros(k)
                e[j] = -sign
                r = _linprog(e, G, h, [(None, None)] * k)
                if r.status == 3:
                    self.bounded = False
                elif r.status == 0:
                    extremes.append(r.x)
        if self.bounded and method == "auto" and k == 1:  # an interval: its two end points
            self.vertices = np.array(extremes)
        elif self.bounded and method == "auto" and radius > 1e-9:
            from scipy.spatial import HalfspaceIntersection, QhullError

            try:
                hs = HalfspaceIntersection(np.hstack([G, -h[:, None]]), centre)
                V = hs.intersections
                scale = max(1.0, float(np.abs(V).max()))
                _, keep = np.unique(np.round(V / scale, 9), axis=0, return_index=True)
                self.vertices = V[np.sort(keep)]
            except QhullError:
                self.vertices = None


def _as_matrix(value, name, shape_hint):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(
            f"{name}: expected an array of numbers {shape_hint}, got {type(value).__name__}"
        ) from None
    return arr


# ---------------------------------------------------------------------------------------------
# margins
# ---------------------------------------------------------------------------------------------
def _eval_rows(rows, x, n_rows, m, where):
    try:
        out = rows(x)
    except (ValueError, TypeError) as e:
        raise type(e)(f"rows({where}) raised: {e}") from None
    if not isinstance(out, (tuple, list)) or len(out) < 2:
        raise TypeError(f"rows({where}): expected a tuple (A, b[, ...]), got {type(out).__name__}")
    A = np.asarray(out[0], dtype=float)
    b = np.asarray(out[1], dtype=float).reshape(-1)
    if A.ndim == 1 and b.shape == (1,):
        A = A[None, :]
    if A.ndim != 2 or A.shape[0] != b.shape[0]:
        raise ValueError(
            f"rows({where}): expected A of shape (N, m) and b of shape (N,), got "
            f"{A.shape} and {b.shape}"
        )
    if n_rows is not None and A.shape[0] != n_rows:
        raise ValueError(
            f"rows({where}): expected {n_rows} rows as at the first state, got {A.shape[0]}"
        )
    if m is not None and A.shape[1] != m:
        raise ValueError(f"rows({where}): A has {A.shape[1]} columns but the input set is in R^{m}")
    if not (np.isfinite(A).all() and np.isfinite(b).all()):
        raise ValueError(f"rows({where}): A and b must be finite, got non-finite values")
    return A, b


def _single_margins(A, b, U: _InputSet, tol):
    """μ for a block: ``A`` (S, N, m), ``b`` (S, N) → ``(μ (S, N), vertex lower bound of τ (S,)
    or None)``."""
    S, N, _ = A.shape
    if U.G is None:
        zero = ~np.any(A != 0.0, axis=2)
        mu = np.where(zero, -b, np.inf)
        return mu, None
    if U.vertices is not None:
        vals = np.einsum("snm,vm->snv", A, U.vertices) - b[:, :, None]
        mu = vals.max(axis=2)
        lower = vals.min(axis=1).max(axis=1) if N else np.full(S, np.inf)
        return mu, lower
    mu = np.empty((S, N))
    bounds = [(None, None)] * U.m
    for s in range(S):
        for i in range(N):
            res = _linprog(-A[s, i], U.G, U.h, bounds)
            if res.status == 3:
                mu[s, i] = np.inf
            elif res.status == 0:
                mu[s, i] = -res.fun - b[s, i]
            else:
                raise RuntimeError(f"single-row LP failed at state {s}, row {i}: {res.message}")
    return mu, None


def _joint_lp(A, b, U: _InputSet, t_cap):
    """τ = max t s.t. A u − t 1 ≥ b, u ∈ U, t ≤ t_cap (HiGHS); ``+∞`` for unbounded U at the
    cap."""
    N, m = A.shape
    if N == 0:
        return np.inf
    c = np.zeros(m + 1)
    c[-1] = -1.0
    A_ub = np.hstack([-A, np.ones((N, 1))])
    b_ub = -b
    if U.G is not None:
        A_ub = np.vstack([A_ub, np.hstack([U.G, np.zeros((U.G.shape[0], 1))])])
        b_ub = np.concatenate([b_ub, U.h])
    res = _linprog(c, A_ub, b_ub, [(None, None)] * m + [(None, t_cap)])
    if res.status != 0:
        raise RuntimeError(f"joint-feasibility LP failed: {res.message}")
    t = -res.fun
    if not U.bounded and t >= t_cap * (1 - 1e-9):
        return np.inf
    return t


def _unbounded_joint_certificate(A):
    """For ``U = R^m``: whether some candidate direction ``u`` (a row's unit normal or the sum
    of all of them) gives ``A u > 0``, which makes ``τ = +∞``. ``A`` (S, N, m) → (S,) bool."""
    norms = np.linalg.norm(A, axis=2, keepdims=True)
    unit = np.divide(A, norms, out=np.zeros_like(A), where=norms > 0)
    cand = np.concatenate([unit, unit.sum(axis=1, keepdims=True)], axis=1)  # (S, N+1, m)
    prod = np.einsum("snm,skm->snk", A, cand)  # (S, N, N+1)
    scale = norms[:, :, 0].max(axis=1, initial=0.0)[:, None] ** 2
    ok = (prod > 1e-9 * scale[:, :, None]).all(axis=1)
    return ok.any(axis=1)


# ---------------------------------------------------------------------------------------------
# histogram and falsifier
# ---------------------------------------------------------------------------------------------
def _histogram(angles, violated_pairs):
    edges = np.arange(0.0, 180.0 + ANGLE_BIN_DEG / 2, ANGLE_BIN_DEG)
    nb = len(edges) - 1
    if angles.ndim == 1:
        ang, bad = angles, violated_pairs.any(axis=1)
    else:
        ang, bad = angles.reshape(-1), violated_pairs.reshape(-1)
    keep = ~np.isnan(ang)
    ang, bad = ang[keep], bad[keep]
    idx = np.clip((ang // ANGLE_BIN_DEG).astype(int), 0, nb - 1)
    counts = np.bincount(idx, minlength=nb)
    viol = np.bincount(idx, weights=bad.astype(float), minlength=nb).astype(int)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(counts > 0, viol / np.maximum(counts, 1), np.nan)
    return AngleHistogram(
        tuple(float(e) for e in edges),
        tuple(int(c) for c in counts),
        tuple(int(v) for v in viol),
        tuple(float(f) for f in frac),
    )


def _random_orthogonal(rng, k):
    Q, R = np.linalg.qr(rng.standard_normal((k, k)))
    return Q * np.sign(np.diag(R))


def _falsify(worst_of, perturb, dim, starts, sampled_worst, evals, step, rng, tol, n):
    from scipy.optimize import minimize

    best = {"margin": np.inf, "state": None, "row": -1}
    count = [0]

    def make_objective(x0):
        def objective(z):
            x = perturb(x0, np.asarray(z, dtype=float))
            if x is None:  # z leaves the set being certified
                return _CLIP
            x = np.asarray(x, dtype=float).reshape(-1)
            if x.shape != (n,) or not np.isfinite(x).all():
                raise ValueError(
                    f"perturb(x0, z): expected a finite state of length {n}, got shape "
                    f"{x.shape}" + ("" if x.shape != (n,) else " with non-finite values")
                )
            count[0] += 1
            margin, row = worst_of(x)
            if margin < best["margin"]:
                best.update(margin=margin, state=x, row=row)
            return float(np.clip(margin, -_CLIP, _CLIP))

        return objective

    ran = 0
    for x0 in starts:
        objective = make_objective(x0)
        if not np.isfinite(objective(np.zeros(dim))):
            continue
        ran += 1
        simplex = np.vstack([np.zeros(dim), step * _random_orthogonal(rng, dim)])
        minimize(
            objective,
            np.zeros(dim),
            method="Nelder-Mead",
            options={
                "maxfev": evals,
                "initial_simplex": simplex,
                "xatol": 1e-9,
                "fatol": 1e-12,
            },
        )
    if best["state"] is None:  # no finite start: report the sampled worst
        return None
    margin = float(best["margin"])
    return FalsifiedCase(
        margin=margin,
        state=[float(v) for v in best["state"]],
        row=int(best["row"]),
        sampled_worst=float(sampled_worst),
        improved=bool(margin < sampled_worst),
        violated=bool(margin < -tol),
        starts=ran,
        evaluations=int(count[0]),
    )


# ---------------------------------------------------------------------------------------------
# the check
# ---------------------------------------------------------------------------------------------
def check_cbf_validity(
    rows: Callable,
    states,
    G=None,
    h=None,
    *,
    angles=None,
    tol: float = 1e-9,
    falsify: bool = True,
    falsify_starts: int = 5,
    falsify_evals: int = 400,
    falsify_step: float = 0.1,
    perturb: Callable | None = None,
    perturb_dim: int | None = None,
    seed: int = 0,
    method: str = "auto",
    joint: str = "auto",
    t_cap: float = 1e6,
) -> ValidityReport:
    """Check Definition 1 for the rows ``A_i(x) u ≥ b_i(x)`` on sampled states.

    Args:
        rows: ``rows(x) -> (A, b[, ...])`` with ``A`` (N, m) and ``b`` (N,): row ``i`` is
            ``A_i u ≥ b_i`` with ``b_i = −α(b_i(x)) − L_f b_i(x)`` (eq. (19)); extra returned
            items (e.g. barrier values) are ignored, so ``fast_qp_rows`` can be passed as is.
        states: ``(S, n)`` sampled states.
        G, h: input set ``U = {u : G u ≤ h}`` (``G`` (k, m), ``h`` (k,)); both ``None`` for
            ``U = R^m``.
        angles: optional angle [deg] in ``[0, 180]`` per sample, shape ``(S,)`` or per
            (sample, row), shape ``(S, N)``; NaN entries are not binned. Gives the histogram
            and the worst case's angle.
        tol: a margin ``< −tol`` is a violation (units of ``ḃ``).
        falsify: run the falsifier (needs ``perturb``; skipped when ``perturb`` is None).
        falsify_starts: number of worst samples (distinct states) to descend from.
        falsify_evals: margin evaluations per descent (Nelder–Mead ``maxfev``).
        falsify_step: size of the initial simplex in ``z`` (units of ``perturb``'s ``z``).
        perturb: ``perturb(x0, z) -> x``, a state near ``x0`` on the set being certified for a
            low-dimensional ``z`` (``perturb(x0, 0)`` should give ``x0``), or ``None`` when ``z``
            leaves that set (the descent then treats the point as +∞).
        perturb_dim: dimension of ``z``; default ``perturb.dim``.
        seed: seed of the random orientation of each descent's initial simplex.
        method: ``"auto"`` (vertices for a bounded polytope, LP otherwise) or ``"lp"`` (HiGHS
            LP per row and state).
        joint: ``"auto"`` (LP only where the sign of ``τ`` is not already decided) or ``"lp"``
            (LP at every state).
        t_cap: upper bound on ``t`` in the joint LP (a value reaching it with unbounded ``U``
            is ``+∞``).

    Returns:
        :class:`ValidityReport`.

    Raises:
        TypeError, ValueError: on malformed arguments or rows, naming what was expected.
    """
    if not callable(rows):
        raise TypeError(f"rows: expected a callable x -> (A, b), got {type(rows).__name__}")
    X = _as_matrix(states, "states", "of shape (S, n)")
    if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] < 1:
        raise ValueError(f"states: expected an array of shape (S, n) with S, n >= 1, got {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError("states: expected finite values, got NaN or inf")
    if (G is None) != (h is None):
        raise ValueError(
            "G, h: expected both (U = {u : G u <= h}) or neither (U = R^m), got "
            f"G {'None' if G is None else 'given'} and h {'None' if h is None else 'given'}"
        )
    if G is not None:
        G = _as_matrix(G, "G", "of shape (k, m)")
        h = _as_matrix(h, "h", "of shape (k,)").reshape(-1)
        if G.ndim != 2 or G.shape[0] != h.shape[0] or G.shape[1] < 1:
            raise ValueError(f"G, h: expected shapes (k, m) and (k,), got {G.shape} and {h.shape}")
        if not (np.isfinite(G).all() and np.isfinite(h).all()):
            raise ValueError("G, h: expected finite values, got NaN or inf")
    for name, value, valid in (
        ("method", method, ("auto", "lp")),
        ("joint", joint, ("auto", "lp")),
    ):
        if value not in valid:
            raise ValueError(f"{name}: expected one of {list(valid)}, got {value!r}")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol: expected a finite number >= 0, got {tol!r}")
    if not (isinstance(t_cap, (int, float)) and math.isfinite(t_cap) and t_cap > 0):
        raise ValueError(f"t_cap: expected a finite number > 0, got {t_cap!r}")
    for name, value, low in (
        ("falsify_starts", falsify_starts, 0),
        ("falsify_evals", falsify_evals, 1),
        ("seed", seed, 0),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
    if not (math.isfinite(falsify_step) and falsify_step > 0):
        raise ValueError(f"falsify_step: expected a number > 0, got {falsify_step!r}")
    if perturb is not None:
        if not callable(perturb):
            raise TypeError(
                f"perturb: expected a callable (x0, z) -> x, got {type(perturb).__name__}"
            )
        perturb_dim = getattr(perturb, "dim", None) if perturb_dim is None else perturb_dim
        if isinstance(perturb_dim, bool) or not isinstance(perturb_dim, (int, np.integer)):
            raise TypeError(
                "perturb_dim: expected a positive integer (or a perturb with a .dim attribute), "
                f"got {perturb_dim!r}"
            )
        if perturb_dim < 1:
            raise ValueError(f"perturb_dim: expected a positive integer, got {perturb_dim}")

    S, n = X.shape
    U = _InputSet(G, h, method)
    A0, b0 = _eval_rows(rows, X[0], None, U.m, "states[0]")
    N, m = A0.shape
    if U.m is None:
        U.m = m
    if angles is not None:
        ang = _as_matrix(angles, "angles", "of shape (S,) or (S, N) [deg]")
        if ang.shape not in ((S,), (S, N)):
            raise ValueError(f"angles: expected shape ({S},) or ({S}, {N}), got {ang.shape}")
        finite = ang[~np.isnan(ang)]
        if finite.size and (finite.min() < 0 or finite.max() > 180):
            raise ValueError(
                f"angles: expected degrees in [0, 180], got [{finite.min()}, {finite.max()}]"
            )
    else:
        ang = None

    margins = np.empty((S, N))
    joint_m = np.empty(S)
    exact = np.zeros(S, dtype=bool)
    for start in range(0, S, _CHUNK):
        stop = min(S, start + _CHUNK)
        A = np.empty((stop - start, N, m))
        b = np.empty((stop - start, N))
        for s in range(start, stop):
            if s == 0:
                A[0], b[0] = A0, b0
            else:
                A[s - start], b[s - start] = _eval_rows(rows, X[s], N, m, f"states[{s}]")
        mu, lower = _single_margins(A, b, U, tol)
        margins[start:stop] = mu
        jm = np.full(stop - start, np.nan)
        if N == 0:
            jm[:] = np.inf
            exact[start:stop] = True
        elif joint == "auto":
            upper = mu.min(axis=1)
            decided_bad = upper < -tol
            jm[decided_bad] = upper[decided_bad]
            if lower is not None:
                good = ~decided_bad & (lower >= -tol)
                jm[good] = lower[good]
            if U.G is None:
                certified = ~decided_bad & _unbounded_joint_certificate(A)
                jm[certified] = np.inf
                exact[start:stop] |= certified
        for k in np.flatnonzero(np.isnan(jm)):
            jm[k] = _joint_lp(A[k], b[k], U, t_cap)
            exact[start + k] = True
        joint_m[start:stop] = jm

    bad = margins < -tol
    per_state = bad.sum(axis=1).astype(int)
    violating_states = int((per_state > 0).sum())
    joint_bad = int((joint_m < -tol).sum())
    histogram = _histogram(ang, bad) if ang is not None else None

    worst = None
    if N:
        s_w, i_w = np.unravel_index(int(np.argmin(margins)), margins.shape)
        a_w = None
        if ang is not None:
            a = ang[s_w] if ang.ndim == 1 else ang[s_w, i_w]
            a_w = None if np.isnan(a) else float(a)
        worst = WorstCase(
            state=[float(v) for v in X[s_w]],
            index=int(s_w),
            row=int(i_w),
            margin=float(margins[s_w, i_w]),
            angle_deg=a_w,
        )

    falsified = None
    if falsify and perturb is not None and N and falsify_starts > 0:

        def worst_of(x):
            A1, b1 = _eval_rows(rows, x, N, m, "perturb(x0, z)")
            mu1, _ = _single_margins(A1[None], b1[None], U, tol)
            i = int(np.argmin(mu1[0]))
            return float(mu1[0, i]), i

        order = np.argsort(margins.min(axis=1), kind="stable")[:falsify_starts]
        falsified = _falsify(
            worst_of,
            perturb,
            int(perturb_dim),
            [X[s].copy() for s in order],
            worst.margin,
            int(falsify_evals),
            float(falsify_step),
            np.random.default_rng(seed),
            tol,
            n,
        )

    return ValidityReport(
        samples=S,
        rows=N,
        input_dim=m,
        input_set=U.kind,
        input_vertices=None if U.vertices is None else int(len(U.vertices)),
        tol=float(tol),
        violations=int(bad.sum()),
        violations_per_state=per_state,
        violating_states=violating_states,
        fraction=violating_states / S,
        per_row_fraction=bad.mean(axis=0),
        joint_violations=joint_bad,
        joint_fraction=joint_bad / S,
        worst=worst,
        histogram=histogram,
        falsified=falsified,
        seed=int(seed),
        margins=margins,
        joint_margins=joint_m,
        joint_exact=exact,
    )
