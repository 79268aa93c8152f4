"""The tCBF-QP's solver: one input polytope, two ``MathematicalProgram`` s and the three
stages of :class:`~tcbf_drake.safety.filter.TcbfFilter` (its module docstring describes what
each stage solves and when it is accepted).

:class:`QpStages` holds, for one filter, the input polytope ``G u ≤ h`` (unit-norm rows) and
its vertices, the chosen Drake solver with its tight tolerances (:func:`solver_and_options`),
and the hard and the slack programs (:class:`QpProgram`, built once; a tick only updates their
coefficients). Its stages:

* :meth:`QpStages.hard_stage` (stage 0): ``min ‖u − u_nom‖² s.t. A u ≥ b, G u ≤ h``, after
  the exact one-half-space path (:meth:`QpStages.one_row`), by the exact least-distance
  solver (:mod:`tcbf_drake.safety.ldp`) with ``solver="active_set"``, else (or when that
  fails) by the Drake solver; accepted only after the residual check.
* :meth:`QpStages.slack_stage` (stage 1): one slack on every row, the polytope hard.
* :meth:`QpStages.project_stage` (stage 2): ``u_nom`` projected onto the polytope.
* :meth:`QpStages.pruned` relaxes the rows that cannot be active over the polytope;
  :meth:`QpStages.add_cuts` appends the tangent cuts of a formulation's correction
  (up to :data:`MAX_CUT_ROUNDS` rounds).

The filter owns the rest of a tick (its rows, its pass-through, its compiled whole tick, its
outputs); this module owns the QP.
"""

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from tcbf_drake import kernels
from tcbf_drake.safety import ldp

#: Rounds of tangent cuts for formulations with a ``rows_and_correction`` (see formulations).
#: Kelley's cuts converge linearly (the violation of ``g`` about halves per round); after the
#: last round the solution is kept with the violation left (measured ≤ 1e-3 in the units of
#: ``ḃ``, m²/s² for the backstep rows, on states near the boundary; tests/test_safety_backstep).
MAX_CUT_ROUNDS = 24

#: The solver names of ``FilterConfig.solver`` (``active_set``: the exact least-distance
#: solver with Clarabel as its fallback).
SOLVERS = {"active_set": ClarabelSolver, "clarabel": ClarabelSolver, "osqp": OsqpSolver}


def solver_and_options(name: str):
    """``(solver, options)`` for ``FilterConfig.solver`` ``name``: tolerances 1e-10 (OSQP:
    polishing, 20 000 iterations).

    Raises:
        ValueError: an unknown name.  RuntimeError: the solver is not in this Drake build.
    """
    if name not in SOLVERS:
        raise ValueError(f"TcbfFilter: unknown solver {name!r}; valid names are {sorted(SOLVERS)}")
    solver = SOLVERS[name]()
    if not solver.available() or not solver.enabled():
        raise RuntimeError(f"TcbfFilter: solver {name!r} is not available in this Drake build")
    opts = SolverOptions()
    sid = solver.solver_id()
    if name in ("clarabel", "active_set"):
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            opts.SetOption(sid, key, 1e-10)
    else:
        for key, val in (
            ("eps_abs", 1e-10),
            ("eps_rel", 1e-10),
            ("eps_prim_inf", 1e-10),
            ("eps_dual_inf", 1e-10),
        ):
            opts.SetOption(sid, key, val)
        opts.SetOption(sid, "polishing", 1)
        opts.SetOption(sid, "verbose", 0)
        opts.SetOption(sid, "max_iter", 20000)
    return solver, opts


class QpProgram:
    """One QP ``min ‖u − u_nom‖² (+ ρσ²)`` with rows ``A u (+ σ) ≥ b`` and ``G u ≤ h``.

    The slack enters scaled, ``σ̃ = √ρ σ``: cost ``‖u − u_nom‖² + σ̃²`` (identity Hessian) and
    rows ``A u + σ̃/√ρ ≥ b`` — the same problem, but well conditioned for the solvers'
    relative tolerances (with ρ = 1e6 unscaled, OSQP stalls and Clarabel's moments drift).
    """

    def __init__(self, m, N, G, h, slack_penalty=None):
        self.prog = MathematicalProgram()
        self.u = self.prog.NewContinuousVariables(m, "u")
        self.with_slack = slack_penalty is not None
        vars_ = self.u
        if self.with_slack:
            self.w = 1.0 / np.sqrt(slack_penalty)
            self.sigma = self.prog.NewContinuousVariables(1, "sigma_scaled")
            vars_ = np.concatenate([self.u, self.sigma])
            self.prog.AddBoundingBoxConstraint(0.0, np.inf, self.sigma)
            self.prog.AddQuadraticCost(np.array([[2.0]]), [0.0], self.sigma, is_convex=True)
        self.cost = self.prog.AddQuadraticCost(2.0 * np.eye(m), np.zeros(m), self.u, is_convex=True)
        self.n = vars_.size
        self.rows = self.prog.AddLinearConstraint(
            np.zeros((N, self.n)), np.full(N, -np.inf), np.full(N, np.inf), vars_
        )
        if G is not None:
            self.prog.AddLinearConstraint(G, np.full(len(h), -np.inf), h, self.u)
        self._A = np.zeros((N, self.n))
        if self.with_slack:
            self._A[:, -1] = self.w

    def solve(self, solver, opts, u_nom, A, lb):
        # Drake aborts the process (not an exception) on non-finite coefficients: refuse them
        if not (np.all(np.isfinite(u_nom)) and np.all(np.isfinite(A)) and np.all(lb < np.inf)):
            return None, None
        if not np.all(np.isfinite(2.0 * u_nom)):  # would overflow in the cost's linear term
            return None, None
        self.cost.evaluator().UpdateCoefficients(2.0 * np.eye(len(u_nom)), -2.0 * u_nom)
        if len(lb) < self._A.shape[0]:  # fewer rows than the capacity: pad with inactive rows
            pad = self._A.shape[0] - len(lb)
            A = np.vstack([A, np.zeros((pad, A.shape[1]))])
            lb = np.concatenate([lb, np.full(pad, -np.inf)])
        self._A[:, : A.shape[1]] = A
        self.rows.evaluator().UpdateCoefficients(self._A, lb, np.full(len(lb), np.inf))
        try:
            result = solver.Solve(self.prog, None, opts)
        except RuntimeError:  # a solver error is a failed stage, never a crash
            return None, None
        if not result.is_success():
            return None, None
        u = result.GetSolution(self.u)
        sigma = self.w * float(result.GetSolution(self.sigma)[0]) if self.with_slack else 0.0
        return u, sigma


class QpStages:
    """The QP stages of one filter over the input polytope ``G u ≤ h``.

    Args:
        m: the decision's size.  N: the barrier rows per tick.
        G, h: the polytope, unit-norm rows (``None``: no input set).
        vertices: the polytope's vertices (k × m) for the pruning, or ``None``.
        config: the filter's :class:`~tcbf_drake.safety.filter.FilterConfig` (solver,
            ``residual_tol``, ``slack_penalty``, ``prune_rows``, ``fast_paths``).
        with_correction: the formulation adds tangent cuts (room for
            ``N (1 + MAX_CUT_ROUNDS)`` rows).
    """

    def __init__(self, m, N, G, h, vertices, config, with_correction=False):
        self.m, self.N, self.config = m, N, config
        self.G, self.h = G, h
        if G is not None:
            self._negG, self._negh = -G, -h
        self._no_G, self._no_h = np.zeros((0, m)), np.zeros(0)  # the kernels' "no input set"
        self.vertices = vertices
        self.solver, self.opts = solver_and_options(config.solver)
        self.active_set = config.solver == "active_set"
        # rows of the QP: the N barrier rows, and up to N tangent cuts per round
        self.row_capacity = N * (1 + MAX_CUT_ROUNDS) if with_correction else N
        self.hard = QpProgram(m, self.row_capacity, G, h)
        self.soft = QpProgram(m, self.row_capacity, G, h, slack_penalty=config.slack_penalty)

    def residual(self, A, b, u):
        """``max(b − A u, G u − h)`` (−∞ with no rows and no polytope)."""
        r = float((b - A @ u).max()) if len(b) else -np.inf
        if self.G is not None:
            r = max(r, float((self.G @ u - self.h).max()))
        return r

    # -- the stages, for either solver path ------------------------------------------------
    def pruned(self, A, b):
        """``b`` with the rows that cannot be active over the input polytope relaxed to −∞
        (``min_{u ∈ vertices} A_i u ≥ b_i + tol``; module docstring), a copy."""
        lb = b.copy()
        if self.config.prune_rows and self.vertices is not None:
            never_active = np.min(A @ self.vertices.T, axis=1) >= b + self.config.residual_tol
            lb[never_active] = -np.inf
        return lb

    def hard_stage(self, u_nom, A, lb, b, fast: bool = True):
        """Stage 0: ``min ‖u − u_nom‖² s.t. A u ≥ lb, G u ≤ h`` (``lb``: ``b`` with the pruned
        rows relaxed). Returns ``(u, accepted)``: ``accepted`` iff ``u`` passes the residual
        check against the full rows ``b`` (checked once, here)."""
        tol = self.config.residual_tol
        if fast and self.config.fast_paths:  # (the tick tried it already on the first call)
            u = self.one_row(u_nom, A, lb, b)
            if u is not None:
                return u, True
        if self.active_set:
            keep = np.isfinite(lb)
            C, d = A[keep], lb[keep]
            if self.G is not None:
                C, d = np.concatenate([C, self._negG]), np.concatenate([d, self._negh])
            u, status = ldp.project(u_nom, C, d)
            if status == ldp.INFEASIBLE:
                return None, False
            if status == ldp.OK and self.residual(A, b, u) <= tol:
                return u, True
        u, _ = self.hard.solve(self.solver, self.opts, u_nom, A, lb)
        ok = u is not None and bool(np.all(np.isfinite(u))) and self.residual(A, b, u) <= tol
        return u, ok

    def one_row(self, w, A, lb, b):
        """The exact one-half-space fast path of the hard stage: the projection of ``w`` onto
        the row ``i`` it violates most (by distance, among the rows ``lb`` keeps),
        ``u = w + (lb_i − A_i w)/‖A_i‖² A_iᵀ``, or ``None``.

        Accepted only if ``u`` meets every *other* row (``b_j − A_j u ≤ 0``) and the input
        set (``G u ≤ h``) without tolerance, and row ``i`` to ``residual_tol``. Then ``u`` is
        the QP's minimizer: the feasible set ``F`` lies in the half-space ``H_i``, so
        ``‖u − w‖ = dist(w, H_i) ≤ dist(w, F)``, and ``u ∈ F``. Otherwise the full solve runs.
        The compiled kernel when enabled (:func:`tcbf_drake.kernels.one_row`).
        """
        if kernels.ENABLED:
            u = np.empty(self.m)
            G, h = (self.G, self.h) if self.G is not None else (self._no_G, self._no_h)
            ok = kernels.one_row(
                np.ascontiguousarray(w, dtype=float),
                np.ascontiguousarray(A, dtype=float),
                np.ascontiguousarray(lb, dtype=float),
                np.ascontiguousarray(b, dtype=float),
                G,
                h,
                self.config.residual_tol,
                u,
            )
            return u if ok else None
        return self.one_row_python(w, A, lb, b)

    def one_row_python(self, w, A, lb, b):
        """:meth:`one_row` with numpy (the reference form)."""
        gap = lb - A @ w
        norms2 = np.einsum("ij,ij->i", A, A)
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = gap / np.sqrt(norms2)
        i = int(np.argmax(dist))
        if not (dist[i] > 0.0 and norms2[i] > 0.0):
            return None
        u = w + (gap[i] / norms2[i]) * A[i]
        res = b - A @ u
        if res[i] > self.config.residual_tol:
            return None
        res[i] = 0.0
        if res.max() > 0.0:
            return None
        if self.G is not None and (self.G @ u - self.h).max() > 0.0:
            return None
        return u

    def slack_stage(self, u_nom, A, lb):
        """Stage 1: ``min ‖u − u_nom‖² + ρσ² s.t. A u + σ ≥ lb, σ ≥ 0, G u ≤ h``.

        Solved by the exact active-set path for *every* solver choice, with the chosen Drake
        solver as the fallback: with ρ = 1e6 the cost is dominated by ρσ², and interior-point
        and ADMM solvers cannot resolve ``u`` to 1e-6 at their relative tolerances (measured:
        Clarabel's moments off by up to 3e-2, OSQP at its iteration limit on most cases).
        """
        keep = np.isfinite(lb)
        w = 1.0 / np.sqrt(self.config.slack_penalty)  # z = (u, √ρ σ): σ = w z[-1]
        C = np.hstack([A[keep], np.full((int(keep.sum()), 1), w)])
        extra, dextra = [np.eye(1, self.m + 1, self.m)], [np.zeros(1)]  # z[-1] ≥ 0
        if self.G is not None:
            extra.append(np.hstack([-self.G, np.zeros((len(self.h), 1))]))
            dextra.append(-self.h)
        z, status = ldp.project(
            np.concatenate([u_nom, [0.0]]),
            np.vstack([C, *extra]),
            np.concatenate([lb[keep], *dextra]),
        )
        if status == ldp.OK:
            u = z[: self.m]
            # σ repaired from u (the relaxed rows then hold exactly); accept if the polytope holds
            sigma = max(0.0, float((lb[keep] - A[keep] @ u).max())) if keep.any() else 0.0
            if self.G is None or float((self.G @ u - self.h).max()) <= self.config.residual_tol:
                return u, sigma
        if status == ldp.INFEASIBLE:  # only the input polytope can make it infeasible
            return None, None
        return self.soft.solve(self.solver, self.opts, u_nom, A, lb)

    def project_stage(self, u_nom):
        """Stage 2 (fallback): ``u_nom`` projected onto ``G u ≤ h`` (or ``u_nom``)."""
        if self.G is None:
            return u_nom
        u = ldp.project(u_nom, -self.G, -self.h)[0] if self.active_set else None
        if u is None:
            u, _ = self.soft.solve(
                self.solver,
                self.opts,
                u_nom,
                np.zeros((self.N, self.m)),
                np.full(self.N, -np.inf),
            )
        return u if u is not None and np.all(np.isfinite(u)) else u_nom

    def add_cuts(self, correction, w, A, b):
        """Append the tangent cuts of the rows whose correction ``g(w) < −residual_tol``;
        returns ``(A, b, added)`` (see the formulation protocol)."""
        g, dg = correction(w)
        usable = np.isfinite(g) & np.all(np.isfinite(dg), axis=1)  # a cut must be finite
        bad = usable & (g < -self.config.residual_tol)
        if not bad.any() or len(b) + int(bad.sum()) > self.row_capacity:
            return A, b, False
        cut_A = dg[bad]
        return np.vstack([A, cut_A]), np.concatenate([b, cut_A @ w - g[bad]]), True
