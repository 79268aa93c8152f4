"""Tests of ``tcbf_drake.safety.filter``: the tCBF-QP safety filter of Algorithm 1 (eq. 14).

Independent references used here (none of them uses Drake's solvers):

* the QP ``min ‖u − u_nom‖²  s.t.  A u ≥ b,  G u ≤ h`` on the *unpruned* rows of the generic
  ``TransferredBarrier.qp_rows`` (so row pruning and the filter's fast row path are tested
  too), solved exactly by active-set enumeration (closed-form projections, KKT-verified)
  and cross-checked with scipy's SLSQP;
* a KKT certificate (non-negative least squares on the active constraints), which proves
  optimality of the filter's point for this strictly convex QP;
* closed-form projections onto one half-space (no box) or onto a thrust-only half-space
  whose projection stays inside the rotor box;
* the slack QP ``min ‖u − u_nom‖² + ρσ²``, reduced to a convex problem in the thrust
  (Brent) and polished exactly on its active set (null-space method, KKT-verified).
"""

import itertools

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from scipy.optimize import linprog, minimize, minimize_scalar, nnls

from tcbf_drake.core.instances import paper_instance, unicycle_instance
from tcbf_drake.factories import make_transfer
from tcbf_drake.quadrotor.state import QuadrotorState
from tcbf_drake.safety import qp as qp_module
from tcbf_drake.safety.filter import (
    STATUS_FALLBACK,
    STATUS_HARD,
    STATUS_SLACK,
    FilterConfig,
    TcbfFilter,
    rotor_polytope,
)
from tcbf_drake.scenario import load_scenario

# the two solvers of the spec, plus any other the package registers (e.g. "active_set")
SOLVERS = sorted(set(qp_module.SOLVERS) | {"clarabel", "osqp"})
TOL = 1e-6
OUTPUT_NAMES = (
    "u_safe",
    "status",
    "slack",
    "min_b2",
    "active_rows",
    "intervention",
    "u_nom_sampled",
    "b2",
)

# --------------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def polytope(params):
    # the plain rotor box [0, ω²_max] (no floor): the closed-form references below assume it
    return rotor_polytope(params, floor_fraction=0.0)


def make_filter(transfer, polytope, **config):
    G, h, vertices = polytope
    return TcbfFilter(transfer, G, h, FilterConfig(**config), vertices)


@pytest.fixture(scope="module", params=SOLVERS)
def filt(request, transfer, polytope):
    return make_filter(transfer, polytope, solver=request.param)


@pytest.fixture(scope="module")
def hover_u(params):
    return np.array([params.mass * params.gravity, 0.0, 0.0, 0.0])


# --------------------------------------------------------------------------------------------
# independent helpers
# --------------------------------------------------------------------------------------------


def rotation_from_axis_angle(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _kkt_point(z0, C, d, S):
    """Projection of z0 onto {C_S z = d_S}; returned only if it is the KKT point of
    min ‖z − z0‖² s.t. C z ≥ d (multipliers ≥ 0 and C z ≥ d), else None."""
    S = list(S)
    if not S:
        z, lam = np.array(z0, float), np.zeros(0)
    else:
        CS = C[S]
        M = CS @ CS.T
        if np.linalg.cond(M) > 1e10:
            return None
        lam = np.linalg.solve(M, d[S] - CS @ z0)
        z = z0 + CS.T @ lam
    if np.all(lam >= -1e-12) and np.all(C @ z - d >= -1e-10 * (1 + np.abs(d))):
        return z
    return None


def exact_projection(z0, C, d) -> np.ndarray:
    """Exact minimizer of ‖z − z0‖² s.t. C z ≥ d (rows with d = −∞ dropped).

    For an active set S the equality-constrained projection is closed form; a candidate
    whose multipliers are ≥ 0 and which is feasible satisfies the KKT conditions and is *the*
    optimum (strictly convex objective). Candidates: the active set of an SLSQP solution
    first, then every subset by increasing size.
    """
    keep = np.isfinite(d)
    C, d = C[keep], d[keep]
    z_guess = slsqp_qp(z0, C, d)
    guess = np.where(C @ z_guess - d <= 1e-7 * (1 + np.abs(d)))[0]
    if len(guess) <= len(z0):
        z = _kkt_point(z0, C, d, guess)
        if z is not None:
            return z
    for k in range(0, len(z0) + 1):
        for S in itertools.combinations(range(len(d)), k):
            z = _kkt_point(z0, C, d, S)
            if z is not None:
                return z
    raise AssertionError("exact_projection: no KKT point found (infeasible QP?)")


def slsqp_qp(z0, C, d) -> np.ndarray:
    """The same projection by scipy's SLSQP (its success flag is not reliable at ftol=1e-15:
    it often reports 'Positive directional derivative' at the optimum, so only the point is
    used and cross-checked against :func:`exact_projection`)."""
    keep = np.isfinite(d)
    C, d = C[keep], d[keep]
    res = minimize(
        lambda z: float(np.sum((z - z0) ** 2)),
        x0=np.array(z0, float),
        jac=lambda z: 2.0 * (z - z0),
        constraints=[{"type": "ineq", "fun": lambda z: C @ z - d, "jac": lambda z: C}],
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 2000},
    )
    return res.x


def qp_data(A, b, G=None, h=None):
    """Constraints of the hard QP as C u ≥ d."""
    if G is None:
        return A, b
    return np.vstack([A, -G]), np.concatenate([b, -h])


def reference_qp(u0, A, b, G=None, h=None) -> np.ndarray:
    """Exact solution of min ‖u − u0‖² s.t. A u ≥ b, G u ≤ h, cross-checked with SLSQP."""
    C, d = qp_data(A, b, G, h)
    u = exact_projection(u0, C, d)
    np.testing.assert_allclose(slsqp_qp(u0, C, d), u, atol=1e-6)
    return u


def reference_slack_qp(u0, A, b, rho, G, h, f_max):
    """(u, σ) minimizing ‖u − u0‖² + ρσ² s.t. A u + σ ≥ b, σ ≥ 0, G u ≤ h, for thrust-only
    rows (the paper instance: A[:, 1:] = 0, u = (f, M)) and the rotor box G u ≤ h.

    1. Reduced to one variable: for fixed thrust f the optimal σ is ``max(0, max_i b_i −
       a_i f)`` and the optimal M the exact projection of M_nom onto the box's slice at f;
       the reduced cost ``J(f)`` is convex (partial minimization of a jointly convex
       function) and is minimized over [0, f_max] by bounded Brent search (≈1e-7 in f).
    2. Polished exactly: with the active set S of that estimate, z = (u, σ) is the weighted
       projection of (u0, 0) onto {C_S z = d_S} (W = diag(1, 1, 1, 1, ρ); null-space
       method), accepted only if
       feasible and KKT-stationary (NNLS: W(z − z0) = C_Sᵀλ with λ ≥ 0).
    """
    assert np.all(A[:, 1:] == 0), "reference_slack_qp: rows must be thrust-only"
    a = A[:, 0]
    m = len(u0)
    f0, M0 = float(u0[0]), np.asarray(u0[1:], float)

    def sigma(f):
        return max(0.0, float(np.max(b - a * f)))

    def M_of(f):
        return exact_projection(M0, -G[:, 1:], G[:, 0] * f - h)

    def J(f):
        return (f - f0) ** 2 + float(np.sum((M_of(f) - M0) ** 2)) + rho * sigma(f) ** 2

    res = minimize_scalar(J, bounds=(0.0, f_max), method="bounded", options={"xatol": 1e-13})
    f = float(res.x)
    z_est = np.concatenate([[f], M_of(f), [sigma(f)]])
    # exact polish on the active set of the estimate
    C = np.vstack(
        [
            np.hstack([A, np.ones((len(b), 1))]),
            np.hstack([np.zeros((1, m)), [[1.0]]]),
            np.hstack([-G, np.zeros((len(h), 1))]),
        ]
    )
    d = np.concatenate([b, [0.0], -h])
    z0 = np.concatenate([u0, [0.0]])
    W = np.concatenate([np.ones(m), [rho]])
    S = np.abs(C @ z_est - d) <= 1e-5 * (1 + np.abs(d))
    CS, dS = C[S], d[S]
    # min (z − z0)ᵀW(z − z0) on {C_S z = d_S}: z = z_p + N y (null-space method, no W⁻¹)
    z_p = np.linalg.lstsq(CS, dS, rcond=None)[0]
    _, sv, Vt = np.linalg.svd(CS)
    N = Vt[int(np.sum(sv > 1e-10 * sv[0])) :].T
    y = np.linalg.solve(N.T @ (W[:, None] * N), N.T @ (W * (z0 - z_p))) if N.size else []
    z = z_p + (N @ y if N.size else 0.0)
    assert np.all(C @ z - d >= -1e-9 * (1 + np.abs(d))), "polished point infeasible"
    grad = W * (z - z0)
    _, rnorm = nnls(CS.T, grad)
    assert rnorm <= 1e-8 * max(np.linalg.norm(grad), 1.0), f"not a KKT point: {rnorm}"
    return z[:m], float(z[m])


def kkt_stationarity_residual(u, u0, A, b, G, h, active_tol=1e-6) -> float:
    """min over λ ≥ 0 on active constraints of ‖2(u − u0) − Cᵀλ‖ for C u ≥ d (C = [A; −G]),
    relative to ‖2(u − u0)‖ (0 when u = u0)."""
    C = A if G is None else np.vstack([A, -G])
    d = b if G is None else np.concatenate([b, -h])
    keep = np.isfinite(d)
    C, d = C[keep], d[keep]
    grad = 2.0 * (u - u0)
    scale = max(np.linalg.norm(grad), 1e-12)
    active = C @ u - d <= active_tol * (1 + np.abs(d))
    if not np.any(active):
        return float(np.linalg.norm(grad) / scale)
    _, rnorm = nnls(C[active].T, grad)
    return float(rnorm / scale)


def feasible(A, b, G=None, h=None) -> bool:
    """Is {u : A u ≥ b, G u ≤ h} non-empty? (scipy linprog, independent of Drake)."""
    A_ub, b_ub = -A, -b
    if G is not None:
        A_ub, b_ub = np.vstack([A_ub, G]), np.concatenate([b_ub, h])
    res = linprog(np.zeros(A.shape[1]), A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * A.shape[1])
    return res.status == 0


def residual(u, A, b, G=None, h=None) -> float:
    r = float(np.max(b - A @ u)) if len(b) else -np.inf
    if G is not None:
        r = max(r, float(np.max(G @ u - h)))
    return r


def unit_polytope(polytope):
    """The filter normalizes G's rows; residual checks here use the same unit rows."""
    G, h, _ = polytope
    s = np.linalg.norm(G, axis=1)
    return G / s[:, None], h / s


def near_obstacle_states(scenario, params, n, seed):
    """Seeded random states near the forest_demo obstacles, flying towards them.

    Position at clearance U[0.05, 1.2] m from a random obstacle's inflated sphere, velocity
    mostly towards its centre at U[0.3, 2.5] m/s, attitude tilted up to 35°, small Ω; u_nom
    with thrust U[0.4, 2.5]·mg and small moments.
    """
    rng = np.random.default_rng(seed)
    rho = scenario.inflated_radii(params)
    mg = params.mass * params.gravity
    out = []
    for _ in range(n):
        i = rng.integers(len(rho))
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        p = scenario.centers[i] + (rho[i] + rng.uniform(0.05, 1.2)) * d
        v = -rng.uniform(0.3, 2.5) * d + rng.normal(scale=0.3, size=3)
        R = rotation_from_axis_angle(rng.normal(size=3), rng.uniform(0, np.radians(35)))
        x = QuadrotorState.pack(p, v, R, rng.normal(scale=0.5, size=3))
        u = np.concatenate([[rng.uniform(0.4, 2.5) * mg], rng.normal(scale=0.02, size=3)])
        out.append((x, u))
    return out


def filter_via_context(filt, x, u):
    """Run the filter's initialization update in a Drake context; read every output port."""
    sim = Simulator(filt)
    ctx = sim.get_mutable_context()
    filt.get_state_input_port().FixValue(ctx, x)
    filt.get_u_nom_input_port().FixValue(ctx, u)
    sim.Initialize()
    return {name: filt.GetOutputPort(name).Eval(ctx) for name in OUTPUT_NAMES}


def all_finite(out: dict) -> bool:
    return all(np.all(np.isfinite(np.atleast_1d(out[k]))) for k in OUTPUT_NAMES)


# --------------------------------------------------------------------------------------------
# ports and feedthrough
# --------------------------------------------------------------------------------------------


def test_port_names_and_sizes(transfer, polytope):
    filt = make_filter(transfer, polytope)
    N = transfer.num_constraints
    assert N == 12
    inputs = {filt.get_input_port(i).get_name(): filt.get_input_port(i).size() for i in range(2)}
    assert filt.num_input_ports() == 2
    assert inputs == {"state": 18, "u_nom": 4}
    expected = {
        "u_safe": 4,
        "status": 1,
        "slack": 1,
        "b2": N,
        "min_b2": 1,
        "active_rows": 1,
        "intervention": 1,
        "u_nom_sampled": 4,
        "qp_solution": 4,  # the paper's formulation solves for u2 itself
        "realisation_error": 1,
        "telemetry": 26,  # all but u_safe, in telemetry_layout order
    }
    outputs = {
        filt.get_output_port(i).get_name(): filt.get_output_port(i).size()
        for i in range(filt.num_output_ports())
    }
    assert outputs == expected
    assert filt.get_state_input_port().get_name() == "state"
    assert filt.get_u_nom_input_port().get_name() == "u_nom"
    for name in expected:
        assert getattr(filt, f"get_{name}_output_port")().get_name() == name
    layout = filt.telemetry_layout
    assert [sl.stop - sl.start for sl in layout.values()] == [expected[n] for n in layout] and list(
        layout
    )[-1] == "realisation_error"


def test_no_direct_feedthrough(transfer, polytope):
    filt = make_filter(transfer, polytope)
    for i in range(filt.num_input_ports()):
        for o in range(filt.num_output_ports()):
            assert not filt.HasDirectFeedthrough(i, o), (
                filt.get_input_port(i).get_name(),
                filt.get_output_port(o).get_name(),
            )
    assert not filt.HasAnyDirectFeedthrough()


# --------------------------------------------------------------------------------------------
# u_nom feasible: exact pass-through
# --------------------------------------------------------------------------------------------


def test_feasible_u_nom_passes_through_exactly(filt, transfer, hover_u):
    x = QuadrotorState.hover([1.0, 1.0, 1.0])  # > 3 m from every inflated obstacle
    u = hover_u + np.array([0.3, 0.01, -0.02, 0.005])
    A, b, _ = transfer.qp_rows(x)
    assert np.all(A @ u > b)
    for out in (filt.filter(x, u), filter_via_context(filt, x, u)):
        assert np.array_equal(out["u_safe"], u)  # bit-exact, not merely close
        assert out["status"] == STATUS_HARD
        assert out["slack"] == 0.0
        assert out["intervention"] == 0.0
        assert out["active_rows"] == 0
        np.testing.assert_array_equal(out["u_nom_sampled"], u)
        np.testing.assert_allclose(out["b2"], transfer.value(x), rtol=1e-12)
        assert out["min_b2"] == pytest.approx(float(np.min(transfer.value(x))), rel=1e-12)


def test_context_outputs_match_filter_call(filt, scenario, params):
    x, u = near_obstacle_states(scenario, params, 1, seed=7)[0]
    direct = filt.filter(x, u)
    via_ctx = filter_via_context(filt, x, u)
    for name in OUTPUT_NAMES:
        np.testing.assert_allclose(
            np.atleast_1d(via_ctx[name]), np.atleast_1d(direct[name]), rtol=0, atol=1e-12
        )


# --------------------------------------------------------------------------------------------
# active rows: the QP solution against independent references
# --------------------------------------------------------------------------------------------


def single_obstacle_active_case(params):
    """One obstacle directly above, vehicle level and climbing into it: the row is
    ``A_f f ≥ b`` with ``A_f < 0`` (thrust pushes towards the obstacle), the nominal hover
    thrust violates it and the projection ``f* = b / A_f`` stays inside the rotor box."""
    c = np.array([0.0, 0.0, 3.0])
    rho = 1.0
    transfer = paper_instance(params, c[None, :], [rho])
    x = QuadrotorState.pack([0.0, 0.0, 3.0 - rho - 0.6], [0.0, 0.0, 0.7], np.eye(3), np.zeros(3))
    return transfer, x


@pytest.mark.parametrize("solver", SOLVERS)
def test_single_active_row_closed_form(params, solver):
    transfer, x = single_obstacle_active_case(params)
    G, h, vertices = rotor_polytope(params, floor_fraction=0.0)
    filt = TcbfFilter(transfer, G, h, FilterConfig(solver=solver), vertices)
    u0 = np.array([params.mass * params.gravity, 0.01, -0.01, 0.002])
    A, b, _ = transfer.qp_rows(x)
    a = A[0]
    assert np.allclose(a[1:], 0.0) and a[0] < 0  # thrust-only row (paper instance)
    assert a @ u0 < b[0]  # the row is violated by u_nom: it must be active
    u_cf = u0 + (b[0] - a @ u0) / (a @ a) * a  # closed-form projection on the half-space
    Gu, hu = unit_polytope((G, h, vertices))
    assert np.all(Gu @ u_cf < hu)  # ... which is inside the rotor box, hence the QP optimum
    for out in (filt.filter(x, u0), filter_via_context(filt, x, u0)):
        assert out["status"] == STATUS_HARD
        np.testing.assert_allclose(out["u_safe"], u_cf, atol=TOL)
        assert residual(out["u_safe"], A, b, Gu, hu) <= TOL
        assert out["active_rows"] == 1
        assert out["slack"] == 0.0
        assert out["intervention"] == pytest.approx(np.linalg.norm(u_cf - u0), abs=TOL)
        # moments untouched (they do not enter the row)
        np.testing.assert_allclose(out["u_safe"][1:], u0[1:], atol=TOL)


@pytest.fixture(scope="module")
def random_cases(scenario, params, transfer, polytope):
    """60 seeded random states near obstacles with their rows, split by feasibility."""
    G, h = unit_polytope(polytope)
    rho = FilterConfig().slack_penalty
    hard, soft = [], []
    for x, u0 in near_obstacle_states(scenario, params, 60, seed=2024):
        A, b, _ = transfer.qp_rows(x)
        if feasible(A, b, G, h):
            hard.append((x, u0, A, b))
        else:
            u_ref, s_ref = reference_slack_qp(u0, A, b, rho, G, h, params.max_thrust)
            soft.append((x, u0, A, b, u_ref, s_ref))
    assert len(hard) >= 20 and len(soft) >= 10, (len(hard), len(soft))
    return hard, soft


@pytest.mark.parametrize("solver", SOLVERS)
def test_random_states_near_obstacles_match_reference_qp(random_cases, transfer, polytope, solver):
    filt = make_filter(transfer, polytope, solver=solver)
    G, h = unit_polytope(polytope)
    hard, _ = random_cases
    n_active = 0
    for k, (x, u0, A, b) in enumerate(hard):
        out = filt.filter(x, u0)
        u = out["u_safe"]
        assert all_finite(out), k
        assert out["status"] == STATUS_HARD, k
        assert out["slack"] == 0.0
        assert residual(u, A, b, G, h) <= TOL, k  # every row and the rotor box
        np.testing.assert_allclose(u, reference_qp(u0, A, b, G, h), atol=TOL, err_msg=f"{k}")
        assert kkt_stationarity_residual(u, u0, A, b, G, h) <= 1e-6, k
        assert out["intervention"] == pytest.approx(np.linalg.norm(u - u0), abs=1e-12)
        if residual(u0, A, b, G, h) > 0:
            n_active += 1
            assert out["intervention"] > 0
        else:
            np.testing.assert_array_equal(u, u0)
    assert n_active >= 15, n_active  # the sample must actually exercise the QP


@pytest.mark.parametrize("solver", SOLVERS)
def test_random_infeasible_states_give_slack(random_cases, transfer, polytope, solver):
    filt = make_filter(transfer, polytope, solver=solver)
    G, h = unit_polytope(polytope)
    _, soft = random_cases
    for k, (x, u0, A, b, _, s_ref) in enumerate(soft):
        out = filt.filter(x, u0)
        assert all_finite(out), k
        assert out["status"] == STATUS_SLACK, k
        assert out["slack"] > 0, k
        # relaxed rows and the hard rotor box hold
        assert residual(out["u_safe"], A, b - out["slack"], G, h) <= TOL, k
        assert out["slack"] == pytest.approx(s_ref, rel=1e-6, abs=1e-9), k


@pytest.mark.parametrize("solver", SOLVERS)
def test_slack_stage_solution_matches_reference(random_cases, transfer, polytope, solver):
    """The stage-1 minimizer u itself (not only σ) against the exact slack-QP solution.

    In these cases the barrier rows have no moment column and the rotor box is inactive, so
    the exact minimizer keeps M = M_nom. With Clarabel the returned moments are off by up to
    ~5e-3 N·m (the slack cost ρσ² ~ 1e7 dominates the objective, so Clarabel's relative gap
    tolerance hides errors in ‖M − M_nom‖²); OSQP (polished) is exact to ~1e-8."""
    filt = make_filter(transfer, polytope, solver=solver)
    G, h = unit_polytope(polytope)
    _, soft = random_cases
    errors = []
    for x, u0, _, _, u_ref, _ in soft:
        out = filt.filter(x, u0)
        errors.append(np.max(np.abs(out["u_safe"] - u_ref)))
    assert max(errors) <= 1e-5, f"max |u - u_ref| over {len(errors)} slack cases: {max(errors)}"


@pytest.mark.parametrize("solver", SOLVERS)
def test_pruning_does_not_change_solution(scenario, params, transfer, polytope, solver):
    """Relaxing rows that cannot be active anywhere in the rotor box changes nothing (hard
    stage: same u; slack stage: same σ — the slack-stage u is tested separately)."""
    pruned = make_filter(transfer, polytope, solver=solver, prune_rows=True)
    full = make_filter(transfer, polytope, solver=solver, prune_rows=False)
    for x, u0 in near_obstacle_states(scenario, params, 15, seed=11):
        a, b = pruned.filter(x, u0), full.filter(x, u0)
        assert a["status"] == b["status"]
        if a["status"] == STATUS_HARD:
            np.testing.assert_allclose(a["u_safe"], b["u_safe"], atol=TOL)
        assert a["slack"] == pytest.approx(b["slack"], rel=1e-6, abs=1e-9)


# --------------------------------------------------------------------------------------------
# infeasible rows: the slack stage
# --------------------------------------------------------------------------------------------


def level_head_on_case(params, speed=3.0, clearance=0.3):
    """Level flight straight at a sphere centred at the same altitude: ∇_v b1 = 2(p − c) is
    horizontal and R e3 vertical, so A = 0 (thrust cannot help) while b > 0."""
    c = np.array([5.0, 5.0, 2.0])
    rho = 1.0
    transfer = paper_instance(params, c[None, :], [rho])
    x = QuadrotorState.pack(
        c - [rho + clearance, 0.0, 0.0], [speed, 0.0, 0.0], np.eye(3), np.zeros(3)
    )
    return transfer, x


@pytest.mark.parametrize("solver", SOLVERS)
def test_infeasible_row_gives_slack(params, hover_u, solver):
    transfer, x = level_head_on_case(params)
    G, h, vertices = rotor_polytope(params, floor_fraction=0.0)
    filt = TcbfFilter(transfer, G, h, FilterConfig(solver=solver), vertices)
    A, b, _ = transfer.qp_rows(x)
    np.testing.assert_allclose(A, 0.0, atol=1e-12)
    assert b[0] > 1.0
    u0 = hover_u + np.array([0.0, 0.01, 0.0, 0.0])
    for out in (filt.filter(x, u0), filter_via_context(filt, x, u0)):
        assert all_finite(out)
        assert out["status"] == STATUS_SLACK
        # A = 0: σ must cover b entirely and u stays at u_nom (inside the rotor box)
        assert out["slack"] == pytest.approx(b[0], rel=1e-6)
        # (u is checked loosely here; its precision is test_slack_stage_solution_...)
        np.testing.assert_allclose(out["u_safe"], u0, atol=1e-3)


@pytest.mark.parametrize("solver", SOLVERS)
def test_thrust_limited_row_slack_matches_reference(params, solver):
    """Diving at 3 m/s onto a sphere that is below and almost level with the vehicle
    (elevation 2°): more thrust helps (A_f = 2(p − c)·e3/m > 0, small) but even full thrust
    is not enough, so the slack solution uses full thrust (all rotors at ω²_max, hence M = 0)
    and must match the slack QP solved independently."""
    c = np.array([0.0, 0.0, 0.0])
    rho = 1.0
    transfer = paper_instance(params, c[None, :], [rho])
    beta = np.radians(2.0)
    n = np.array([np.cos(beta), 0.0, np.sin(beta)])
    x = QuadrotorState.pack(c + (rho + 0.15) * n, -3.0 * n, np.eye(3), np.zeros(3))
    G, h, vertices = rotor_polytope(params, floor_fraction=0.0)
    cfg = FilterConfig(solver=solver)
    filt = TcbfFilter(transfer, G, h, cfg, vertices)
    A, b, _ = transfer.qp_rows(x)
    Gu, hu = unit_polytope((G, h, vertices))
    assert A[0, 0] > 0 and A[0, 0] * params.max_thrust < b[0]  # infeasible even at f_max
    assert not feasible(A, b, Gu, hu)
    u0 = np.array([params.mass * params.gravity, 0.01, 0.0, 0.0])
    out = filt.filter(x, u0)
    assert out["status"] == STATUS_SLACK and out["slack"] > 0 and all_finite(out)
    u_ref, s_ref = reference_slack_qp(u0, A, b, cfg.slack_penalty, Gu, hu, params.max_thrust)
    np.testing.assert_allclose(out["u_safe"], u_ref, atol=1e-5)
    assert out["slack"] == pytest.approx(s_ref, rel=1e-6)
    assert residual(out["u_safe"], A, b - out["slack"], Gu, hu) <= TOL
    assert out["u_safe"][0] == pytest.approx(params.max_thrust, rel=1e-5)
    np.testing.assert_allclose(out["u_safe"][1:], 0.0, atol=1e-5)


#: A state recorded from the forest_c filtered flight (t = 2.182 s, tick 1091, after the
#: slack stage has cut the thrust to zero and the vehicle is falling and rolling at 4 rad/s)
#: and the nominal input sampled with it. Rows are infeasible (the slack QP has σ ≈ 8.80).
RECORDED_X = [
    2.676818796789004, 5.033131229806541, 1.8077665602655082, 2.367558997081884,
    0.4345458712784128, -2.0269338935284646, 0.9470376765281586, 0.28511962298772814,
    0.14773773548619204, -0.29491076378438674, 0.9542783557214933, 0.04878996788439603,
    -0.12707194653944437, -0.08977538615482998, 0.98782240278066, 2.7705481335378104,
    -3.2375273972145444, 1.1773579015931166,
]  # fmt: skip
RECORDED_U = [12.333384865878857, -0.08010382500771861, 0.06950473231764416, 0.2696323806741833]


@pytest.mark.parametrize("solver", SOLVERS)
def test_recorded_infeasible_state_uses_slack_not_fallback(solver):
    """Regression from a recorded flight state: the slack QP is solvable (σ ≈ 8.7994), so
    the filter must report status 1 with that σ — not fall back to the unfiltered u_nom.

    With ``solver="active_set"`` the LDP solution of the slack stage comes back with a
    relaxed-row residual of 1.19e-6 > residual_tol and, because ``QpStages.slack_stage`` returns an
    "ok" LDP result without trying the MathematicalProgram, the tick falls through to stage
    2 (u_safe = u_nom, rows ignored); this happened in the forest_c flight, which then
    collided."""
    scenario = load_scenario("forest_c")
    params = scenario.vehicle_params()
    transfer = make_transfer(scenario, params)
    poly = rotor_polytope(params, floor_fraction=0.0)
    filt = make_filter(transfer, poly, solver=solver)
    x, u0 = np.array(RECORDED_X), np.array(RECORDED_U)
    A, b, _ = transfer.qp_rows(x)
    G, h = unit_polytope(poly)
    assert not feasible(A, b, G, h)
    u_ref, s_ref = reference_slack_qp(u0, A, b, filt.config.slack_penalty, G, h, params.max_thrust)
    out = filt.filter(x, u0)
    assert out["status"] == STATUS_SLACK
    assert out["slack"] == pytest.approx(s_ref, rel=1e-6)
    assert residual(out["u_safe"], A, b - out["slack"], G, h) <= TOL
    assert out["intervention"] > 1.0  # thrust is cut from 12.3 N to ≈ 4.2 N


# --------------------------------------------------------------------------------------------
# non-finite inputs: fallback, never an exception, never a NaN
# --------------------------------------------------------------------------------------------


def test_nan_in_u_nom_gives_fallback(filt, scenario, params):
    x, u0 = near_obstacle_states(scenario, params, 1, seed=3)[0]
    for bad in (np.nan, np.inf, -np.inf):
        u = u0.copy()
        u[1] = bad
        for out in (filt.filter(x, u), filter_via_context(filt, x, u)):
            assert out["status"] == STATUS_FALLBACK
            assert all_finite(out), bad
            assert out["slack"] == 0.0


@pytest.mark.parametrize(
    ("index", "bad"), [(0, np.nan), (4, np.inf), (8, np.nan), (15, np.nan)]
)  # p, v, R, Ω
def test_non_finite_state_gives_fallback(filt, hover_u, bad, index):
    """Module docstring: stage 2 is taken on non-finite data and every output is finite;
    a corrupt state must never be reported as a successful hard solve (status 0), even where
    the non-finite entry (e.g. Ω) does not enter the barrier rows."""
    x = QuadrotorState.hover([1.0, 1.0, 1.0])
    x[index] = bad
    out = filt.filter(x, hover_u)  # must not raise
    assert out["status"] == STATUS_FALLBACK
    assert all_finite(out)
    out = filter_via_context(filt, x, hover_u)
    assert out["status"] == STATUS_FALLBACK
    assert all_finite(out)


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------


def test_unknown_solver_raises_listing_valid_names(transfer, polytope):
    with pytest.raises(ValueError, match="gurobi") as info:
        make_filter(transfer, polytope, solver="gurobi")
    for name in SOLVERS:
        assert repr(name) in str(info.value), (name, str(info.value))


def test_bad_rate_and_half_polytope_raise(transfer, polytope):
    with pytest.raises(ValueError, match="rate"):
        make_filter(transfer, polytope, rate=0.0)
    G, h, _ = polytope
    with pytest.raises(ValueError, match="G and h"):
        TcbfFilter(transfer, G, None)


# --------------------------------------------------------------------------------------------
# the unicycle pair (no input polytope)
# --------------------------------------------------------------------------------------------

UNI_CENTERS = np.array([[2.0, 0.0], [-1.0, 1.5], [0.5, -2.0]])
UNI_RADII = np.array([0.5, 0.6, 0.3])


@pytest.mark.parametrize("solver", SOLVERS)
def test_unicycle_filter(solver):
    transfer = unicycle_instance(UNI_CENTERS, UNI_RADII)
    filt = TcbfFilter(transfer, config=FilterConfig(solver=solver))
    assert filt.get_state_input_port().size() == 3
    assert filt.get_u_safe_output_port().size() == 2
    assert filt.get_b2_output_port().size() == 3
    # far from every obstacle: u_nom untouched
    x_far, u_far = np.array([-3.0, -3.0, 0.3]), np.array([0.8, 0.2])
    A, b, _ = transfer.qp_rows(x_far)
    assert np.all(A @ u_far > b)
    out = filt.filter(x_far, u_far)
    assert out["status"] == STATUS_HARD and np.array_equal(out["u_safe"], u_far)
    # driving at speed towards the first obstacle
    rng = np.random.default_rng(5)
    n_active = 0
    for _ in range(30):
        i = rng.integers(3)
        ang = rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(ang), np.sin(ang)])
        pos = UNI_CENTERS[i] + (UNI_RADII[i] + 0.2 + rng.uniform(0.05, 0.6)) * d
        theta = ang + np.pi + rng.normal(scale=0.4)  # heading roughly at the centre
        x = np.array([pos[0], pos[1], theta])
        u0 = np.array([rng.uniform(0.5, 2.0), rng.normal(scale=0.5)])
        A, b, _ = transfer.qp_rows(x)
        out = filt.filter(x, u0)
        u = out["u_safe"]
        assert out["status"] == STATUS_HARD
        assert residual(u, A, b) <= TOL  # A u ≥ b after filtering
        np.testing.assert_allclose(u, reference_qp(u0, A, b), atol=TOL)
        assert kkt_stationarity_residual(u, u0, A, b, None, None) <= 1e-6
        if residual(u0, A, b) > 0:
            n_active += 1
        else:
            np.testing.assert_array_equal(u, u0)
    assert n_active >= 5


@pytest.mark.parametrize("solver", SOLVERS)
def test_unicycle_single_obstacle_closed_form(solver):
    transfer = unicycle_instance(UNI_CENTERS[:1], UNI_RADII[:1])
    filt = TcbfFilter(transfer, config=FilterConfig(solver=solver))
    x = np.array([1.0, 0.1, 0.0])  # heading straight at the obstacle centred at (2, 0)
    u0 = np.array([1.5, 0.0])
    A, b, _ = transfer.qp_rows(x)
    a = A[0]
    assert a @ u0 < b[0]
    u_cf = u0 + (b[0] - a @ u0) / (a @ a) * a  # projection on one half-space
    out = filt.filter(x, u0)
    np.testing.assert_allclose(out["u_safe"], u_cf, atol=TOL)
    assert out["active_rows"] == 1
    assert out["intervention"] == pytest.approx(np.linalg.norm(u_cf - u0), abs=TOL)


# --------------------------------------------------------------------------------------------
# periodic update in a simulation
# --------------------------------------------------------------------------------------------


class _RampSine(LeafSystem):
    """u_nom(t) = (mg + 0.5 sin 3t + 0.1 t, 0.01 t, −0.005 t, 0.001): a new value every instant."""

    def __init__(self, mg):
        super().__init__()
        self.mg = mg
        self.DeclareVectorOutputPort("u", 4, self._calc)

    def value(self, t):
        return np.array([self.mg + 0.5 * np.sin(3 * t) + 0.1 * t, 0.01 * t, -0.005 * t, 0.001])

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self.value(context.get_time()))


def test_periodic_update_at_configured_rate(transfer, polytope, params):
    rate, period = 100.0, 0.01
    builder = DiagramBuilder()
    filt = builder.AddSystem(make_filter(transfer, polytope, rate=rate))
    x = QuadrotorState.hover([1.0, 1.0, 1.0])  # far from obstacles: u_safe = u_nom sampled
    src_x = builder.AddSystem(ConstantVectorSource(x))
    src_u = builder.AddSystem(_RampSine(params.mass * params.gravity))
    builder.Connect(src_x.get_output_port(), filt.get_state_input_port())
    builder.Connect(src_u.get_output_port(), filt.get_u_nom_input_port())
    log = LogVectorOutput(filt.get_u_safe_output_port(), builder, 0.001)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    fctx = filt.GetMyContextFromRoot(ctx)
    sim.Initialize()
    np.testing.assert_array_equal(filt.get_u_safe_output_port().Eval(fctx), src_u.value(0.0))
    # strictly between ticks the output is the nominal input sampled at the last tick
    for k in range(0, 30):
        for frac in (0.13, 0.5, 0.97):
            sim.AdvanceTo((k + frac) * period)
            u = filt.get_u_safe_output_port().Eval(fctx)
            np.testing.assert_allclose(u, src_u.value(k * period), rtol=0, atol=1e-12)
            np.testing.assert_allclose(
                filt.get_u_nom_sampled_output_port().Eval(fctx), u, rtol=0, atol=0
            )
    # the logged output changes only at the ticks (multiples of 10 ms), at every tick
    data = log.FindLog(ctx)
    t, U = data.sample_times(), data.data()
    changes = t[1:][np.any(np.diff(U, axis=1) != 0, axis=0)]
    assert len(changes) >= 28
    phase = np.abs(changes / period - np.round(changes / period))
    # a change is seen at the first log sample at or after the tick
    assert np.all(phase * period <= 0.001 + 1e-9), changes[phase * period > 0.001 + 1e-9]
    assert len(np.unique(np.round(changes / period - 1e-6))) == len(changes)
