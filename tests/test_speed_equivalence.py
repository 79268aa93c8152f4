"""Speed work must not change results: the optimized paths equal plain reference solves."""

import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from tcbf_drake.builder import make_transfer
from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.flight import fly
from tcbf_drake.quadrotor.state import project_to_so3
from tcbf_drake.safety import ldp
from tcbf_drake.safety.filter import FilterConfig, TcbfFilter, rotor_polytope
from tcbf_drake.scenario import load_scenario


@pytest.fixture(scope="module")
def recorded():
    """States and sampled nominal inputs of a filtered flight, at the ticks it intervened."""
    s = load_scenario("forest_demo")
    r, nav = fly(s, use_filter=True, duration=9.0)
    active = np.flatnonzero(r.logs["intervention"][0] > 0)
    active = active[active + 1 < r.logs["state"].shape[1]]
    idx = active[:: max(1, len(active) // 60)]
    return s, nav, r.logs["state"][:, idx].T, r.logs["u_nom"][:, idx + 1].T


def reference_solve(A, b, G, h, u_nom):
    """A fresh MathematicalProgram per call, Clarabel at tight tolerance: the plain solve.
    (Rows scaled to unit norm — the same set — so the tolerances mean the same in every row.)"""
    sa = np.maximum(np.linalg.norm(A, axis=1), 1e-12)
    A, b = A / sa[:, None], b / sa
    sg = np.linalg.norm(G, axis=1)
    G, h = G / sg[:, None], h / sg
    prog = MathematicalProgram()
    u = prog.NewContinuousVariables(4, "u")
    prog.AddQuadraticCost(2 * np.eye(4), -2 * u_nom, u)
    prog.AddLinearConstraint(A, b, np.full(len(b), np.inf), u)
    prog.AddLinearConstraint(G, np.full(len(h), -np.inf), h, u)
    opts = SolverOptions()
    for k in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        opts.SetOption(ClarabelSolver().solver_id(), k, 1e-11)
    res = ClarabelSolver().Solve(prog, None, opts)
    return res.GetSolution(u) if res.is_success() else None


def test_fast_rows_equal_generic_rows():
    s = load_scenario("forest_demo")
    tr = make_transfer(s, s.vehicle_params())
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = rng.normal(size=18) * 3
        x[6:15] = project_to_so3(rng.normal(size=(3, 3))).ravel()
        A, b, ev = TransferredBarrier.qp_rows(tr, x)
        A2, b2, bb = tr.fast_qp_rows(x)
        np.testing.assert_allclose(A2, A, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b2, b, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(bb, ev.b2, rtol=1e-12, atol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["active_set", "clarabel", "osqp"])
def test_filter_equals_reference_on_recorded_states(recorded, solver):
    s, nav, X, U = recorded
    params = nav.params
    G, h, vertices = rotor_polytope(params)
    filt = TcbfFilter(nav.transfer, G, h, FilterConfig(solver=solver), vertices)
    compared = 0
    for x, u in zip(X, U, strict=True):
        out = filt.filter(x, u)
        A, b, _ = TransferredBarrier.qp_rows(nav.transfer, x)
        ref = reference_solve(A, b, G, h, u)
        if ref is None:  # infeasible: the filter must be in its slack stage
            assert out["status"] >= 1
            continue
        assert out["status"] == 0
        np.testing.assert_allclose(out["u_safe"], ref, atol=1e-6, rtol=1e-7)
        assert np.max(b - A @ out["u_safe"]) <= 1e-6
        compared += 1
    assert compared >= 20


def test_least_distance_matches_qp_on_random_polyhedra():
    rng = np.random.default_rng(3)
    for _ in range(50):
        C = rng.normal(size=(12, 4))
        d = rng.normal(size=12)
        u0 = rng.normal(size=4) * 3
        u, status = ldp.project(u0, C, d)
        prog = MathematicalProgram()
        v = prog.NewContinuousVariables(4)
        prog.AddQuadraticCost(2 * np.eye(4), -2 * u0, v)
        prog.AddLinearConstraint(C, d, np.full(12, np.inf), v)
        res = ClarabelSolver().Solve(prog)
        if not res.is_success():
            assert status == ldp.INFEASIBLE
            continue
        assert status == ldp.OK
        np.testing.assert_allclose(u, res.GetSolution(v), atol=1e-6)
        assert np.min(C @ u - d) >= -1e-9


def test_least_distance_reports_infeasible():
    C = np.array([[1.0, 0.0], [-1.0, 0.0]])
    d = np.array([1.0, 0.0])  # x >= 1 and x <= 0
    u, status = ldp.project(np.zeros(2), C, d)
    assert u is None and status == ldp.INFEASIBLE


def test_fixed_step_flight_equals_the_error_controlled_one():
    """The flights' fixed-step RK3 (2 ms) gives the same filtered flight as the error-controlled
    RK3 (accuracy 1e-6, 2 ms cap): positions within 1e-9 m, tick by tick; and it is not
    identical code (the two configurations differ)."""
    from tcbf_drake.simconfig import DEFAULT_SIMULATOR_CONFIG, FLIGHT_SIMULATOR_CONFIG

    assert FLIGHT_SIMULATOR_CONFIG.use_error_control is False
    assert DEFAULT_SIMULATOR_CONFIG.use_error_control is True
    s = load_scenario("forest_demo")
    fixed, _ = fly(s, duration=6.0)
    ec, _ = fly(s, duration=6.0, simulator_config=DEFAULT_SIMULATOR_CONFIG)
    a, b = fixed.logs["state"], ec.logs["state"]
    assert a.shape == b.shape
    assert np.abs(a[0:3] - b[0:3]).max() <= 1e-9
    assert fixed.metrics.min_clearance_true == pytest.approx(
        ec.metrics.min_clearance_true, abs=1e-9
    )
