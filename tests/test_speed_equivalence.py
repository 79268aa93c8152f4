"""Speed work must not change results: the optimized paths equal plain reference solves."""

import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions

from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.factories import make_transfer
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


# -- the lean hot paths against their reference forms (issue: "same results, tested") ---------
def _random_state(rng):
    x = rng.normal(size=18) * 2
    x[6:15] = project_to_so3(rng.normal(size=(3, 3))).ravel()
    return x


def _se3_matrix_form(ctrl, x, r):
    """The SE(3) law of tcbf_drake.nominal.se3's docstring, in numpy matrix form (the reference
    the scalar-math ``compute_both`` must equal)."""
    from tcbf_drake.nominal import reference as ref
    from tcbf_drake.nominal.se3 import desired_frame, flat_angular_velocity
    from tcbf_drake.quadrotor.state import cross, hat, vee

    p, k, J = ctrl.params, ctrl.gains, ctrl.params.J
    R, Om = x[6:15].reshape(3, 3), x[15:18]
    e3 = np.array([0.0, 0.0, 1.0])
    F = ctrl.thrust_cone(
        p.mass * (r[ref.A_D] + p.gravity * e3)
        - k.k_p * (x[0:3] - r[ref.P_D])
        - k.k_v * (x[3:6] - r[ref.V_D])
    )
    Rd, _ = desired_frame(F, np.zeros(3), r[ref.YAW], 0.0)
    a, j, s, psi, psid, h = r[ref.A_D], r[ref.J_D], r[ref.S_D], r[ref.YAW], r[ref.YAW_RATE], ctrl.h
    Od = flat_angular_velocity(a, j, psi, psid, p.gravity)
    Odd = (
        flat_angular_velocity(a + h * j, j + h * s, psi + h * psid, psid, p.gravity)
        - flat_angular_velocity(a - h * j, j - h * s, psi - h * psid, psid, p.gravity)
    ) / (2 * h)
    RtRd = R.T @ Rd
    e_R = 0.5 * vee(Rd.T @ R - R.T @ Rd)
    e_W = Om - RtRd @ Od
    M = (
        J @ (-k.k_R * e_R - k.k_Omega * e_W)
        + cross(Om, J @ Om)
        - J @ (hat(Om) @ RtRd @ Od - RtRd @ Odd)
    )
    return np.concatenate([[F @ R[:, 2]], M]), F / p.mass - p.gravity * e3


def test_se3_scalar_math_equals_matrix_form():
    from tcbf_drake.nominal.se3 import SE3Controller

    ctrl = SE3Controller()
    rng = np.random.default_rng(5)
    for _ in range(500):
        x, r = _random_state(rng), rng.normal(size=17) * 2
        u, a = ctrl.compute_both(x, r)
        u_ref, a_ref = _se3_matrix_form(ctrl, x, r)
        np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(ctrl.compute(x, r), u)
        np.testing.assert_allclose(ctrl.desired_acceleration(x, r), a, rtol=0, atol=1e-14)


def test_controller_ports_share_one_evaluation():
    """u_nom and a_nom come from one cached compute_both per (state, reference)."""
    from tcbf_drake.nominal.se3 import SE3Controller

    calls = []

    class Counting(SE3Controller):
        def compute_both(self, x, r):
            calls.append(1)
            return super().compute_both(x, r)

    ctrl = Counting()
    ctx = ctrl.CreateDefaultContext()
    rng = np.random.default_rng(2)
    x, r = _random_state(rng), rng.normal(size=17)
    ctrl.get_state_input_port().FixValue(ctx, x)
    ctrl.get_reference_input_port().FixValue(ctx, r)
    u = ctrl.get_u_nom_output_port().Eval(ctx)
    a = ctrl.get_a_nom_output_port().Eval(ctx)
    assert len(calls) == 1
    u_ref, a_ref = _se3_matrix_form(ctrl, x, r)
    np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-11)
    np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-12)
    ctrl.get_state_input_port().FixValue(ctx, _random_state(rng))  # new input: recomputed
    ctrl.get_u_nom_output_port().Eval(ctx)
    assert len(calls) == 2


def test_reference_source_from_cpp_trajectory_systems_equals_python_evaluation():
    """The C++ TrajectorySource diagram gives MinimumSnapSource.evaluate bit for bit, also
    before the start and after the end (held end points, zero derivatives)."""
    from tcbf_drake.builder import plan_nominal
    from tcbf_drake.nominal.source import MinimumSnapSource

    s = load_scenario("forest_demo")
    src = MinimumSnapSource(plan_nominal(s).trajectory)
    ctx = src.CreateDefaultContext()
    t1 = src.trajectory.end_time()
    for t in np.concatenate([np.linspace(-1.0, t1 + 2.0, 1500), [0.0, t1]]):
        ctx.SetTime(t)
        np.testing.assert_array_equal(src.get_reference_output_port().Eval(ctx), src.evaluate(t))


def _thrust_vector_matrix_form(x2, u_nom, a_nom, a, m, g, Jk):
    from tcbf_drake.nominal.se3 import desired_frame

    R = x2[6:15].reshape(3, 3)
    psi = np.arctan2(R[1, 0], R[0, 0])

    def e_R(w):
        Rd, _ = desired_frame(w, np.zeros(3), psi, 0.0)
        E = Rd.T @ R - R.T @ Rd
        return 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])

    g3 = np.array([0.0, 0.0, g])
    dM = Jk @ (e_R(a + g3) - e_R(a_nom + g3))
    return np.concatenate([[u_nom[0] + m * (a - a_nom) @ R[:, 2]], u_nom[1:] - dM])


def test_thrust_vector_correction_scalar_math_equals_matrix_form():
    from tcbf_drake.safety.formulations import thrust_vector_correction

    rng = np.random.default_rng(7)
    Jk = np.diag([2.3e-3, 2.3e-3, 4e-3]) * 300.0
    for _ in range(500):
        x = _random_state(rng)
        u, an, a = rng.normal(size=4), rng.normal(size=3) * 3, rng.normal(size=3) * 3
        np.testing.assert_allclose(
            thrust_vector_correction(x, u, an, a, 0.5, 9.81, Jk),
            _thrust_vector_matrix_form(x, u, an, a, 0.5, 9.81, Jk),
            rtol=1e-12,
            atol=1e-12,
        )
    x = _random_state(rng)  # a = a_nom gives u_nom back exactly
    u, an = rng.normal(size=4), rng.normal(size=3)
    np.testing.assert_array_equal(thrust_vector_correction(x, u, an, an, 0.5, 9.81, Jk), u)


def test_drake_rotation_projection_equals_svd_form():
    rng = np.random.default_rng(11)
    for _ in range(300):
        M = project_to_so3(rng.normal(size=(3, 3))) + rng.normal(size=(3, 3)) * 1e-3
        U, _, Vt = np.linalg.svd(M)
        ref = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
        np.testing.assert_allclose(project_to_so3(M), ref, atol=1e-13)
    # a matrix Drake refuses (det < 0) still projects, through the SVD form
    R = project_to_so3(np.diag([1.0, 1.0, -1.0]) + 1e-3)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_closed_form_V_and_b2_equals_the_generic_evaluation():
    s = load_scenario("forest_demo")
    tr = make_transfer(s, s.vehicle_params())
    rng = np.random.default_rng(4)
    for _ in range(100):
        x = _random_state(rng)
        V, b2 = tr.V_and_b2(x)
        V_ref, b2_ref = TransferredBarrier.V_and_b2(tr, x)
        assert V == V_ref == 0.0
        np.testing.assert_allclose(b2, b2_ref, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(b2, TransferredBarrier.value(tr, x), rtol=1e-12, atol=1e-10)


def _intervening(s, duration=7.0):
    """States and nominal inputs of ``s`` flown for ``duration`` at ticks the filter intervened
    (about 50 of them)."""
    r, _ = fly(s, duration=duration)
    active = np.flatnonzero(r.logs["intervention"][0] > 0)
    active = active[active + 1 < r.logs["state"].shape[1]]
    idx = active[:: max(1, len(active) // 50)]
    return r.logs["state"][:, idx].T, r.logs["u_nom"][:, idx + 1].T


@pytest.fixture(scope="module")
def intervening_ticks():
    """States and nominal inputs of a short default flight at ticks the filter intervened."""
    s = load_scenario("forest_demo")
    return (s, *_intervening(s))


@pytest.fixture(scope="module")
def own_intervening_ticks():
    """``formulation -> (scenario, X, U)``: the intervening ticks of a short flight filtered by
    that formulation itself (flown on first use, kept for the module)."""
    import dataclasses

    flights = {}

    def get(formulation):
        if formulation not in flights:
            s = load_scenario("forest_demo")
            s.filter = dataclasses.replace(s.filter, formulation=formulation)
            flights[formulation] = (s, *_intervening(s))
        return flights[formulation]

    return get


@pytest.mark.parametrize("formulation", ["paper", "acceleration", "backstep"])
def test_one_half_space_fast_path_equals_the_full_solve(own_intervening_ticks, formulation):
    """With and without the fast path the filter returns the same input (1e-9) and stage,
    on recorded intervening ticks, for every formulation; and the fast path is taken.

    The ticks are each formulation's own (where its rows are active): where another
    formulation intervenes, its rows are mostly met or active several at a time (measured on
    backstep: the fast path taken on 1 of 51 ticks of the braking default's flight, 5 of an
    acceleration flight's, 19 of its own)."""
    import dataclasses

    from tcbf_drake.factories import make_formulation

    s, X, U = own_intervening_ticks(formulation)
    assert s.filter.formulation == formulation
    params = s.vehicle_params()
    tr = make_transfer(s, params)
    fast = TcbfFilter(make_formulation(s, params, tr), config=s.filter.config())
    fast._fused = None  # this test is about the one-row path inside the general path (the compiled
    # whole tick is compared with the general path below)
    ref_cfg = dataclasses.replace(s.filter.config(), fast_paths=False)
    ref = TcbfFilter(make_formulation(s, params, tr), config=ref_cfg)
    taken = [0]
    one_row = fast._qp.one_row

    def counting(*args):
        u = one_row(*args)
        taken[0] += u is not None
        return u

    fast._qp.one_row = counting
    u_prev = None
    for x, u in zip(X, U, strict=True):
        a, b = fast.filter(x, u, None, u_prev), ref.filter(x, u, None, u_prev)
        assert a["status"] == b["status"]
        np.testing.assert_allclose(a["u_safe"], b["u_safe"], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(a["qp_solution"], b["qp_solution"], rtol=1e-9, atol=1e-9)
        u_prev = b["u_safe"]
    assert taken[0] >= 5


def test_default_flight_with_and_without_the_fast_path_is_the_same_flight():
    """The default (braking) flight, fast path on and off: positions within 1e-9 m."""
    import dataclasses

    s = load_scenario("forest_demo")
    ref = dataclasses.replace(s)
    ref.filter = dataclasses.replace(s.filter, fast_paths=False)
    a, _ = fly(s, duration=8.0)
    b, _ = fly(ref, duration=8.0)
    assert a.metrics.intervention_fraction > 0.05  # the filter works in this window
    assert np.abs(a.logs["state"][0:3] - b.logs["state"][0:3]).max() <= 1e-9


def test_telemetry_logger_signals_equal_their_sources():
    """The one logger's signals: b2 of the witness block equals the transfer's b2 at the logged
    states; saturated equals the mixer's port; u_applied is the filter's u_safe after u_nom."""
    s = load_scenario("forest_demo")
    r, nav = fly(s, duration=3.0)
    X = r.logs["state"].T
    np.testing.assert_allclose(
        r.logs["witness_b2"].T, nav.transfer.values(X), rtol=1e-12, atol=1e-10
    )
    assert np.all(r.logs["witness_V"] == 0.0)
    mixer = nav.mixer
    ctx = mixer.CreateDefaultContext()
    for k in range(0, X.shape[0], 97):
        mixer.get_thrust_moment_input_port().FixValue(ctx, r.logs["u_applied"][:, k])
        np.testing.assert_array_equal(
            mixer.get_saturated_output_port().Eval(ctx), r.logs["saturated"][:, k]
        )
    assert set(r.logs.times) == set(r.logs.signals)
    assert r.metrics.min_b2 == pytest.approx(float(nav.transfer.values(X).min()), abs=1e-10)


# -- the compiled kernels against their reference forms (tcbf_drake.kernels) ------------------
def test_kernels_are_compiled_here():
    """The suite runs the compiled paths (Numba is a dependency); TCBF_DRAKE_JIT=0 is the
    reference run, tested below in a subprocess."""
    from tcbf_drake import kernels

    assert kernels.ENABLED
    assert hasattr(kernels.se3_control, "py_func")  # a Numba dispatcher, not the Python def


def test_se3_kernel_equals_scalar_python_form():
    from tcbf_drake.nominal.se3 import SE3Controller

    ctrl = SE3Controller()
    rng = np.random.default_rng(21)
    for _ in range(300):
        x, r = _random_state(rng), rng.normal(size=17) * 3
        u, a = ctrl.compute_both(x, r)
        u_py, a_py = ctrl.compute_both_python(x, r)
        np.testing.assert_allclose(u, u_py, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(a, a_py, rtol=1e-13, atol=1e-13)
    x, r = _random_state(rng), rng.normal(size=17)  # a non-finite force: hover thrust in both
    r[0] = np.inf
    a, a_py = ctrl.compute_both(x, r)[1], ctrl.compute_both_python(x, r)[1]
    np.testing.assert_array_equal(a, a_py)
    np.testing.assert_allclose(a, [0.0, 0.0, 0.0], atol=1e-15)


def test_plant_kernel_equals_scalar_python_form():
    from tcbf_drake import kernels
    from tcbf_drake.quadrotor.params import load_vehicle, mixer_matrix
    from tcbf_drake.quadrotor.plant import _quadrotor_dynamics_float

    p = load_vehicle()
    mix, J = mixer_matrix(p), p.J
    Jinv = np.linalg.inv(J)
    rng = np.random.default_rng(22)
    for _ in range(300):
        x, w2, d = _random_state(rng), rng.uniform(0, p.omega2_max, 4), rng.normal(size=6)
        fM = mix @ w2
        ref = _quadrotor_dynamics_float(
            x.tolist(), fM[0], fM[1:], p.mass, p.gravity, Jinv.tolist(), J.tolist(), *d
        )
        out = kernels.quadrotor_xdot(x, w2, mix, p.mass, p.gravity, J, Jinv, d, np.empty(18))
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-9)


def test_row_kernels_equal_the_generic_rows():
    """The compiled sphere rows equal AbstractInputRows' generic evaluation (gradients of b1
    through Σ1's f0, f1), and the paper rows equal TransferredBarrier.qp_rows."""
    from tcbf_drake import kernels
    from tcbf_drake.core.reduced_order import AbstractInputRows, SphereAccelerationRows

    s = load_scenario("forest_demo")
    tr = make_transfer(s, s.vehicle_params())
    fast = SphereAccelerationRows(tr.sigma1, tr.barrier, tr.witness, epsilon=0.1)
    rng = np.random.default_rng(23)
    for _ in range(100):
        x = _random_state(rng)
        A, b, b1 = fast.rows(x)
        A_ref, b_ref, b1_ref = AbstractInputRows.rows(fast, x)
        np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b, b_ref, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(b1, b1_ref, rtol=1e-12, atol=1e-9)
        N = tr.num_constraints
        A2, b2, bb = np.empty((N, 4)), np.empty(N), np.empty(N)
        kernels.paper_rows(
            x, tr._c, tr._rho2, tr._k1, tr._k2, tr._r0, tr._phi0, tr._m, tr._g, A2, b2, bb
        )
        A_ref, b_ref, ev = TransferredBarrier.qp_rows(tr, x)
        np.testing.assert_allclose(A2, A_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b2, b_ref, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(bb, ev.b2, rtol=1e-12, atol=1e-9)


def test_one_row_kernel_equals_numpy_form():
    s = load_scenario("forest_demo")
    params = s.vehicle_params()
    G, h, vertices = rotor_polytope(params)
    filt = TcbfFilter(make_transfer(s, params), G, h, FilterConfig(), vertices)
    rng = np.random.default_rng(24)
    accepted = 0
    for _ in range(400):  # w near hover, meeting five rows by random margins, violating one
        A, w = rng.normal(size=(6, 4)), rng.normal(size=4) * 0.02
        w[0] += params.mass * params.gravity
        b = A @ w - rng.uniform(0.0, 0.5, 6)
        b[rng.integers(6)] += rng.uniform(0.05, 1.0)
        u, u_ref = filt._qp.one_row(w, A, b, b), filt._qp.one_row_python(w, A, b, b)
        assert (u is None) == (u_ref is None)
        if u is not None:
            accepted += 1
            np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-12)
    assert 20 <= accepted <= 380  # both outcomes are exercised


def test_push_and_realisation_kernels_equal_python_forms():
    from tcbf_drake.factories import make_formulation
    from tcbf_drake.safety.formulations import _thrust_vector_correction_python

    s = load_scenario("forest_demo")
    params = s.vehicle_params()
    s.filter.formulation = "acceleration"  # its push and realisation kernels
    form = make_formulation(s, params, make_transfer(s, params))
    assert form.name == "acceleration" and form.circulation > 0
    rng = np.random.default_rng(25)
    pushed = 0
    for _ in range(300):
        x = _random_state(rng)
        x[0:3] = s.centers[rng.integers(len(s.centers))] + rng.normal(size=3) * 0.6
        a_nom = rng.normal(size=3) * 3
        A, b, _ = form.rows(x)
        adj, adj_ref = form.adjust_nominal(x, a_nom, A, b), form._adjust_python(x, a_nom, A, b)
        np.testing.assert_allclose(adj, adj_ref, rtol=1e-12, atol=1e-12)
        pushed += bool(np.any(adj != a_nom))
        u = rng.normal(size=4)
        np.testing.assert_allclose(
            form.realise(x, u, a_nom, adj)[0],
            _thrust_vector_correction_python(x, u, a_nom, adj, form._m, form._g, form._Jk),
            rtol=1e-12,
            atol=1e-12,
        )
    assert pushed >= 10


@pytest.mark.parametrize("formulation", ["paper", "acceleration"])
def test_compiled_whole_tick_equals_the_general_path(intervening_ticks, formulation):
    """The compiled tick (kernels.paper_tick / acceleration_tick) gives every output of the
    general Python path (1e-9), on recorded intervening ticks, on ticks where the nominal
    passes, and hands the rest (non-finite, absurd, the one-half-space path rejected) back."""
    import dataclasses

    from tcbf_drake.factories import make_formulation

    s, X, U = intervening_ticks
    s = dataclasses.replace(s)
    s.filter = dataclasses.replace(s.filter, formulation=formulation)
    params = s.vehicle_params()
    tr = make_transfer(s, params)
    fused = TcbfFilter(make_formulation(s, params, tr), config=s.filter.config())
    general = TcbfFilter(make_formulation(s, params, tr), config=s.filter.config())
    assert fused._fused is not None and fused._fused[0] == formulation
    general._fused = None
    rng = np.random.default_rng(26)
    done = handed = 0
    cases = [(x, u) for x, u in zip(X, U, strict=True)]
    cases += [(x, u + rng.normal(size=4) * 0.01) for x, u in cases]  # near the recorded ones
    cases += [(X[0], np.full(4, np.nan)), (X[0], np.array([1e7, 0, 0, 0.0]))]
    for x, u in cases:
        handed += fused._run_fused(x, u, None) is None
        done += fused._run_fused(x, u, None) is not None
        a, b = fused.filter(x, u), general.filter(x, u)
        for key in a:
            np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=1e-9, err_msg=key)
    assert done >= 20 and handed >= 2


def test_flight_without_the_compiled_kernels_is_the_same_flight(tmp_path):
    """TCBF_DRAKE_JIT=0 (every reference form) against the compiled default: the default
    filtered flight's positions within 1e-9 m."""
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np, sys\n"
        "from tcbf_drake import kernels\n"
        "from tcbf_drake.scenario import load_scenario\n"
        "from tcbf_drake.flight import fly\n"
        "r, _ = fly(load_scenario('forest_demo'), duration=6.0)\n"
        "np.save(sys.argv[1], r.logs['state'])\n"
        "print(kernels.ENABLED)\n"
    )
    out = {}
    for jit in ("0", "1"):
        path = tmp_path / f"jit{jit}.npy"
        env = dict(os.environ, TCBF_DRAKE_JIT=jit)
        run = subprocess.run(
            [sys.executable, "-c", code, str(path)], env=env, capture_output=True, text=True
        )
        assert run.returncode == 0, run.stderr
        assert run.stdout.strip().splitlines()[-1] == ("True" if jit == "1" else "False")
        out[jit] = np.load(path)
    assert out["0"].shape == out["1"].shape
    assert np.abs(out["0"][0:3] - out["1"][0:3]).max() <= 1e-9


def test_a_slow_kernel_warm_up_says_it_is_compiling(monkeypatch):
    """The first run on a machine compiles for ~20 s: a line says so while it runs (issue 27);
    a warm-up from the disk cache (fast) says nothing."""
    import time

    from tcbf_drake import kernels

    if not kernels.ENABLED:
        pytest.skip("kernels disabled")
    said = []
    monkeypatch.setattr(kernels, "_WARM", False)
    monkeypatch.setattr(kernels, "NOTICE_AFTER_S", 0.05)
    monkeypatch.setattr(kernels, "_warm_up", lambda: time.sleep(0.3))  # a slow compile
    kernels.warm_up(notice=lambda: said.append(time.monotonic()))
    assert len(said) == 1 and kernels._WARM
    monkeypatch.setattr(kernels, "_WARM", False)
    monkeypatch.setattr(kernels, "_warm_up", lambda: None)  # cached: fast
    monkeypatch.setattr(kernels, "NOTICE_AFTER_S", 5.0)
    kernels.warm_up(notice=lambda: said.append(0))
    assert len(said) == 1


def test_the_default_compile_notice_names_the_cache(capsys):
    from tcbf_drake import kernels

    kernels._notice()
    err = capsys.readouterr().err
    assert "compiling the filter's kernels" in err and "once per machine" in err
