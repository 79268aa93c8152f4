"""The backstep formulation in the filter: the decision ``w = (κ f, M)`` and its input set, the
dynamic extension's state (the previous applied thrust, hover before the first tick), exact
pass-through, the tick correction enforced by tangent cuts, the deadlock push, a failing row
evaluation reported as a fallback, and the scenario and builder wiring."""

import dataclasses

import numpy as np
import pytest

from tcbf_drake.builder import MakeNavigationDiagram
from tcbf_drake.factories import make_formulation, make_transfer
from tcbf_drake.safety.filter import STATUS_FALLBACK, TcbfFilter, rotor_polytope
from tcbf_drake.safety.formulations import DEFAULT_THRUST_WEIGHT, BackstepFormulation
from tcbf_drake.scenario import ScenarioError, load_scenario, validate_scenario


@pytest.fixture(scope="module")
def scenario():
    sc = load_scenario("head_on")  # one sphere on the path
    return dataclasses.replace(sc, filter=dataclasses.replace(sc.filter, formulation="backstep"))


@pytest.fixture(scope="module")
def params(scenario):
    return scenario.vehicle_params()


@pytest.fixture(scope="module")
def form(scenario, params):
    return make_formulation(scenario, params, make_transfer(scenario, params))


def hover_near(scenario, i, gap, v=(0.0, 0.0, 0.0)):
    """Level hover at ``gap`` [m] outside obstacle ``i``'s inflated shell, on its −x side."""
    params = scenario.vehicle_params()
    rho = scenario.inflated_radii(params)[i]
    x = np.zeros(18)
    x[0:3] = scenario.centers[i] - np.array([rho + gap, 0.0, 0.0])
    x[3:6] = v
    x[6:15] = np.eye(3).reshape(9)
    return x


def near_boundary(form, scenario, rng, n):
    """``n`` states ``(x2, u_prev)`` inside the safe set near obstacle 0's boundary
    (``0 < b3 < 0.5``), approaching it, with small tilt and rates."""
    mg = form.initial_input[0]
    out = []
    while len(out) < n:
        x = hover_near(scenario, 0, rng.uniform(0.05, 0.8), v=(rng.uniform(0.0, 1.0), 0, 0))
        x[15:18] = rng.normal(scale=0.3, size=3)
        u_prev = np.array([mg * rng.uniform(0.95, 1.05), 0.0, 0.0, 0.0])
        b3 = form.rows(x, u_prev)[2]
        if 0.0 < b3.min() < 0.5:
            out.append((x, u_prev))
    return out


def box_residual(form, w):
    """``max (G w − h)`` of the rotor box on ``w``, with unit-norm rows."""
    norms = np.linalg.norm(form.G, axis=1)
    return float(np.max((form.G @ w - form.h) / norms))


def test_formulation_shape_and_input_set(form, params, scenario):
    assert isinstance(form, BackstepFormulation) and form.name == "backstep"
    assert form.uses_previous_input and form.num_decision == form.num_u2 == 4
    assert form.kappa == DEFAULT_THRUST_WEIGHT and form.period == 1.0 / scenario.filter.rate
    np.testing.assert_array_equal(form.initial_input, [params.mass * params.gravity, 0, 0, 0])
    G, h, V = rotor_polytope(params, scenario.filter.rotor_floor)
    # the same set on w = (κ f, M)
    rng = np.random.default_rng(0)
    for u in rng.uniform(V.min(axis=0), V.max(axis=0), (200, 4)):
        assert np.all(G @ u <= h) == np.all(form.G @ form.nominal(None, u) <= form.h)
    np.testing.assert_allclose(form.vertices[:, 0], V[:, 0] * form.kappa)
    with pytest.raises(ValueError, match="thrust_weight must be > 0"):
        BackstepFormulation(form.barrier, params, period=0.002, thrust_weight=0.0)
    with pytest.raises(ValueError, match="period must be > 0"):
        BackstepFormulation(form.barrier, params, period=0.0)
    for floor in ((0.35, 0.0, 3.0), (float("nan"), 1.5, 3.0), (0.35, 1.5, float("inf"))):
        with pytest.raises(ValueError, match=r"floor must be \(finite z_f, k1 > 0, k2 > 0\)"):
            BackstepFormulation(form.barrier, params, period=0.002, floor=floor)


def test_filter_starts_from_hover_and_keeps_the_previous_thrust(form, scenario, params):
    from pydrake.systems.analysis import Simulator

    filt = TcbfFilter(form)
    ctx = filt.CreateDefaultContext()
    u_safe = filt.get_u_safe_output_port().Eval(ctx)  # the state before any tick
    np.testing.assert_array_equal(u_safe, form.initial_input)
    x = hover_near(scenario, 0, 3.0)
    u_nom = np.array([params.mass * params.gravity + 0.001, 0.0001, 0.0, 0.0])
    filt.get_state_input_port().FixValue(ctx, x)
    filt.get_u_nom_input_port().FixValue(ctx, u_nom)
    sim = Simulator(filt, ctx)
    sim.Initialize()  # the initialization tick, from the hover thrust
    np.testing.assert_array_equal(filt.get_u_safe_output_port().Eval(ctx), u_nom)
    # a second tick from a state whose rows depend on the thrust just applied
    out = filt.filter(x, u_nom, None, form.initial_input)
    np.testing.assert_array_equal(out["u_safe"], u_nom)
    A1, b1, _ = form.rows(x, u_nom)
    A0, b0, _ = form.rows(x, form.initial_input)
    assert not np.allclose(np.c_[A1, b1], np.c_[A0, b0])  # ḟ = (f − f_prev)/Δt moved


def test_pass_through_and_cuts(form, scenario, params):
    """Far away ``u_nom`` passes bit for bit; near the boundary with a nominal that pushes in,
    the output meets every first-order row, the rotor box, and the tick correction
    ``g ≥ −tol`` that the tangent cuts enforce."""
    filt = TcbfFilter(form)
    mg = params.mass * params.gravity
    x = hover_near(scenario, 0, 3.0)
    u_nom = np.array([mg, 0.0, 0.0, 0.0])
    out = filt.filter(x, u_nom, None, form.initial_input)
    np.testing.assert_array_equal(out["u_safe"], u_nom)
    assert out["intervention"] == 0.0
    rng = np.random.default_rng(1)
    constrained = 0
    for x, u_prev in near_boundary(form, scenario, rng, 40):
        u_nom = np.array([u_prev[0] * rng.uniform(0.9, 1.2), 0.0, rng.uniform(0.0, 0.1), 0.0])
        out = filt.filter(x, u_nom, None, u_prev)
        assert out["status"] == 0
        if out["intervention"] == 0:
            continue
        constrained += 1
        A, b, _, corr = form.rows_and_correction(x, u_prev)
        w = form.nominal(x, out["u_safe"])
        assert np.min(A @ w - b) >= -1e-6
        # the cuts stop after MAX_CUT_ROUNDS; what is left of g's violation is small
        assert np.min(corr(w)[0]) >= -1e-3
        assert box_residual(form, w) <= 1e-6
    assert constrained >= 10


def test_cuts_change_the_solution_where_the_first_order_row_overshoots(form, scenario, params):
    """With the correction removed the filter's solution breaks ``g ≥ 0`` on some states near
    the boundary, and the cuts repair exactly those: the cuts are what enforce it."""

    class NoCorrection:
        def __init__(self, inner):
            self._inner = inner

        rows_and_correction = None  # the protocol's "no such ability"

        def __getattr__(self, name):
            return getattr(self._inner, name)

    with_cuts, plain = TcbfFilter(form), TcbfFilter(NoCorrection(form))
    rng = np.random.default_rng(2)
    repaired = 0
    for x, u_prev in near_boundary(form, scenario, rng, 60):
        u_nom = np.array([u_prev[0], 0.0, rng.uniform(0.05, 0.3), 0.0])
        a, p = with_cuts.filter(x, u_nom, None, u_prev), plain.filter(x, u_nom, None, u_prev)
        corr = form.rows_and_correction(x, u_prev)[3]
        g_plain = np.min(corr(form.nominal(x, p["u_safe"]))[0])
        if g_plain < -1e-2:
            assert np.min(corr(form.nominal(x, a["u_safe"]))[0]) >= -1e-3
            assert not np.allclose(a["u_safe"], p["u_safe"])
            repaired += 1
    assert repaired >= 5


def test_deadlock_push_only_when_a_row_is_violated(form, scenario, params):
    rng = np.random.default_rng(3)
    a_nom = np.array([3.0, 0.0, 0.0])  # straight into the obstacle
    for x, u_prev in near_boundary(form, scenario, rng, 30):
        w_nom = form.nominal(x, np.array([u_prev[0], 0.0, 0.3, 0.0]))
        A, b, _ = form.rows(x, u_prev)
        if not np.any(A @ w_nom < b):
            continue
        pushed = form.adjust_nominal(x, w_nom, A, b, a_nom)
        assert not np.array_equal(pushed, w_nom)
        break
    else:
        pytest.fail("no state where the nominal violates a row")
    off = BackstepFormulation(form.barrier, params, form.G, form.h, period=form.period)
    np.testing.assert_array_equal(off.adjust_nominal(x, w_nom, A, b, a_nom), w_nom)
    # with every row met nothing changes
    np.testing.assert_array_equal(form.adjust_nominal(x, w_nom, A, A @ w_nom - 1.0, a_nom), w_nom)


def test_a_failing_row_evaluation_is_a_fallback_not_a_crash(form, scenario):
    filt = TcbfFilter(form)
    x = hover_near(scenario, 0, 1.0)
    x[3] = np.nan
    out = filt.filter(x, np.array([5.0, 0, 0, 0]), None, form.initial_input)
    assert out["status"] == STATUS_FALLBACK
    assert all(np.all(np.isfinite(np.atleast_1d(v))) for v in out.values())
    assert out["u_safe"][0] == pytest.approx(5.0)  # u_nom (inside the rotor box), unscaled
    # a previous thrust <= 0 (after a fallback) is read as the hover thrust, not an error
    x[3] = 0.0
    rows_zero = form.rows(x, np.zeros(4))
    rows_hover = form.rows(x, form.initial_input)
    for a, b in zip(rows_zero, rows_hover, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "field, value", [("mu", 0.0), ("mu", float("nan")), ("nu", -1.0), ("nu", float("inf"))]
)
def test_scenario_rejects_bad_backstep_margins(field, value):
    sc = load_scenario("forest_demo")
    setattr(sc.filter, field, value)
    with pytest.raises(ScenarioError, match=f"filter.{field}: must be finite and > 0"):
        validate_scenario(sc)


def test_builder_uses_the_scenario_margins_and_wires_a_nom(scenario):
    sc = dataclasses.replace(scenario, filter=dataclasses.replace(scenario.filter, mu=7.0, nu=3.0))
    nav = MakeNavigationDiagram(sc)
    form = nav.filter.formulation
    assert form.name == "backstep" and form.gains.mu == 7.0 and form.gains.nu == 3.0
    assert form.gains.gamma == sc.gains.k_b2 and form.circulation == sc.filter.circulation
    ctx = nav.diagram.CreateDefaultContext()
    assert nav.filter.get_a_nom_input_port().HasValue(nav.filter.GetMyContextFromRoot(ctx))


def test_the_floor_row_along_the_plant_derivatives(form, params, scenario):
    """The floor row (``BackstepFormulation`` docstring): ``A u − b = ψ̇1 + k2 ψ1`` with
    ``ψ1 = ż + k1 (z − z_f)`` and ``ψ̇1`` by central differences along the plant's
    ``EvalTimeDerivatives``, at random attitudes, rates and rotor speeds."""
    from scipy.spatial.transform import Rotation

    from tcbf_drake.quadrotor.params import mixer_matrix
    from tcbf_drake.quadrotor.plant import QuadrotorPlant

    z_f, k1, k2 = form.floor
    assert np.isclose(z_f, scenario.bounds.lower[2] + params.body_radius + scenario.filter.margin)
    assert (k1, k2) == (scenario.gains.k_b1, scenario.gains.k_b2)
    assert form.num_rows == form.barrier.num_rows + 3  # the floor, the envelope's two
    plant = QuadrotorPlant(params)
    ctx = plant.CreateDefaultContext()
    Mx = mixer_matrix(params)
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = np.zeros(18)
        x[0:3] = rng.uniform([0, 0, 0.2], [10, 10, 3])
        x[3:6] = rng.normal(scale=1.5, size=3)
        x[6:15] = Rotation.random(random_state=rng).as_matrix().reshape(9)
        x[15:18] = rng.normal(scale=1.0, size=3)
        w2 = rng.uniform(0.1, 0.9, 4) * params.omega2_max
        u = Mx @ w2
        ctx.SetContinuousState(x)
        plant.get_rotor_speeds_squared_input_port().FixValue(ctx, w2)
        xdot = plant.EvalTimeDerivatives(ctx).CopyToVector()
        A_f, b_f, psi1 = form.floor_row(x)
        assert np.isclose(psi1, x[5] + k1 * (x[2] - z_f))

        def psi(y):
            return y[5] + k1 * (y[2] - z_f)

        h = 1e-6
        fd = (psi(x + h * xdot) - psi(x - h * xdot)) / (2 * h)
        np.testing.assert_allclose(A_f @ u - b_f, fd + k2 * psi1, rtol=1e-6, atol=1e-6)
        # and it is the row after the spheres' on w = (κ f, M), b2 carrying ψ1
        A, b, b3 = form.rows(x)
        i = form.barrier.num_rows
        np.testing.assert_allclose(A[i] @ form.nominal(x, u), A_f @ u, rtol=1e-12)
        assert b[i] == b_f and b3[i] == psi1


def test_the_floor_row_lifts_a_nominal_that_falls(form, params):
    """Level, 0.1 m above the inflated floor and sinking at 1 m/s, with the rotors cut by
    the nominal: the filter raises the thrust until the floor row holds, and leaves the
    moments alone (the row has none)."""
    z_f = form.floor[0]
    x = np.zeros(18)
    x[0:3] = [1.0, 1.0, z_f + 0.1]
    x[5] = -1.0
    x[6:15] = np.eye(3).reshape(9)
    filt = TcbfFilter(form)
    u_nom = np.array([0.2 * params.mass * params.gravity, 0.0, 0.0, 0.0])
    A_f, b_f, _ = form.floor_row(x)
    assert A_f @ u_nom < b_f
    out = filt.filter(x, u_nom, u_prev=form.initial_input)
    assert out["status"] == 0.0
    assert A_f @ out["u_safe"] >= b_f - 1e-6
    assert out["u_safe"][0] > 1.3 * params.mass * params.gravity  # a brake, not a hover
    np.testing.assert_allclose(out["u_safe"][1:], 0.0, atol=1e-6)


def test_the_attitude_envelope_holds_a_flipping_moment_command(form, params):
    """Rolled 50° and rolling on at 3 rad/s, far from the sphere, with a nominal whose moments
    roll further (an LQR after an override): the envelope's rows (the two after the floor's)
    engage and the applied moments meet them."""
    from tcbf_drake.safety.formulations import attitude_envelope_rows

    th = np.radians(50.0)
    x = np.zeros(18)
    x[0:3] = [1.0, 8.0, 2.0]
    x[6:15] = np.array(
        [[1, 0, 0], [0, np.cos(th), -np.sin(th)], [0, np.sin(th), np.cos(th)]]
    ).reshape(9)
    x[15:18] = [3.0, 0.0, 0.0]
    A, b, b2 = form.rows(x)
    i = form.barrier.num_rows + 1
    C, d, _ = attitude_envelope_rows(
        x, params.J, np.linalg.inv(params.J), np.cos(np.radians(60.0)), 15.0, 20.0
    )
    np.testing.assert_allclose(A[i : i + 2, 1:], C, rtol=1e-12)
    np.testing.assert_array_equal(A[i : i + 2, 0], 0.0)
    np.testing.assert_allclose(b[i : i + 2], d, rtol=1e-12)
    assert np.isclose(b2[i], np.cos(th) - np.cos(np.radians(60.0)))
    u_nom = np.array([params.mass * params.gravity / np.cos(th), 0.4, 0.0, 0.0])
    assert np.min(C @ u_nom[1:] - d) < 0  # it would roll on past the envelope
    out = TcbfFilter(form).filter(x, u_nom, u_prev=u_nom)
    assert out["status"] == 0.0
    assert np.all(C @ out["u_safe"][1:] >= d - 1e-6)
