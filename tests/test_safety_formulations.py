"""The acceleration formulation: its rows (against the generic chain rule, finite differences
of ``b1`` along the double integrator, and the plant's own derivatives), the thrust-vector set
(an inner approximation), the realisation (``a = a_nom`` gives back ``u_nom``; the realisation
error in closed form), the filter (exact pass-through, the single-row closed form, the deadlock
breaking) and the builder's wiring of ``a_nom``."""

import math

import numpy as np
import pytest

from tcbf_drake.builder import MakeNavigationDiagram
from tcbf_drake.core.reduced_order import AbstractInputRows, SphereAccelerationRows
from tcbf_drake.factories import make_formulation, make_transfer
from tcbf_drake.quadrotor.params import mixer_matrix
from tcbf_drake.quadrotor.plant import QuadrotorPlant
from tcbf_drake.safety.filter import FilterConfig, TcbfFilter
from tcbf_drake.safety.formulations import AccelerationFormulation, ThrustVectorSet
from tcbf_drake.scenario import ScenarioError, load_scenario, validate_scenario

E3 = np.array([0.0, 0.0, 1.0])


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def random_state(rng, scenario, tilt=0.5):
    i = rng.integers(len(scenario.obstacles))
    c, r = scenario.centers[i], scenario.radii[i]
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    x = np.zeros(18)
    x[0:3] = c + (r + rng.uniform(0.3, 1.5)) * n
    x[3:6] = rng.uniform(-2, 2, 3)
    x[6:15] = rotation(rng.normal(size=3), rng.uniform(0, tilt)).reshape(9)
    x[15:18] = rng.uniform(-1, 1, 3)
    return x


def make_acc(transfer, params, epsilon=0.0, circulation=0.0, **set_kw):
    rows = SphereAccelerationRows(transfer.sigma1, transfer.barrier, transfer.witness, epsilon)
    return AccelerationFormulation(rows, params, ThrustVectorSet(**set_kw), circulation=circulation)


# ---- rows ----------------------------------------------------------------------------------


@pytest.mark.parametrize("epsilon", [0.0, 0.7])
def test_closed_form_rows_equal_generic_rows(scenario, transfer, epsilon):
    rng = np.random.default_rng(0)
    fast = SphereAccelerationRows(transfer.sigma1, transfer.barrier, transfer.witness, epsilon)
    generic = AbstractInputRows(transfer.sigma1, transfer.barrier, transfer.witness, epsilon)
    for _ in range(50):
        x = random_state(rng, scenario)
        for got, want in zip(fast.rows(x), generic.rows(x), strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_rows_are_the_cbf_condition_by_finite_differences(scenario, transfer):
    """``A a − b = ḃ1 + k_b2 b1`` along the double integrator driven by ``a`` (ε = 0), with
    ``ḃ1`` a central difference of ``b1(p + v t + a t²/2, v + a t)``."""
    rng = np.random.default_rng(1)
    rows = SphereAccelerationRows(transfer.sigma1, transfer.barrier, transfer.witness)
    k2, h = transfer.barrier.k_b2, 1e-6
    for _ in range(30):
        x = random_state(rng, scenario)
        a = rng.uniform(-5, 5, 3)
        A, b, b1 = rows.rows(x)

        def b1_at(t, x=x, a=a):
            x1 = np.concatenate([x[0:3] + x[3:6] * t + 0.5 * a * t * t, x[3:6] + a * t])
            return transfer.barrier.value(x1)

        b1dot = (b1_at(h) - b1_at(-h)) / (2 * h)
        np.testing.assert_allclose(A @ a - b, b1dot + k2 * b1, rtol=1e-6, atol=1e-5)


def test_rows_along_the_plant_derivatives(scenario, params, transfer):
    """With the plant's own ``EvalTimeDerivatives``: ``ḃ2 = ∇_(p,v) b1 · (ṗ, v̇)`` equals the
    row evaluated at the realised acceleration ``v̇`` (b2 = b1 ∘ Π, V̄ = 0)."""
    plant = QuadrotorPlant(params)
    ctx = plant.CreateDefaultContext()
    rows = SphereAccelerationRows(transfer.sigma1, transfer.barrier, transfer.witness)
    rng = np.random.default_rng(2)
    Mx = mixer_matrix(params)
    for _ in range(20):
        x = random_state(rng, scenario)
        w2 = rng.uniform(0.2, 0.8, 4) * params.omega2_max
        ctx.SetContinuousState(x)
        plant.get_rotor_speeds_squared_input_port().FixValue(ctx, w2)
        xdot = plant.EvalTimeDerivatives(ctx).CopyToVector()
        grad = transfer.barrier.gradient(x[0:6])
        b2dot = grad @ xdot[0:6]
        A, b, b2 = rows.rows(x)
        np.testing.assert_allclose(
            A @ xdot[3:6] - b, b2dot + transfer.barrier.k_b2 * b2, rtol=1e-9, atol=1e-8
        )
        f = (Mx @ w2)[0]
        np.testing.assert_allclose(xdot[3:6], f / params.mass * x[[8, 11, 14]] - 9.81 * E3)


def test_epsilon_tightens_by_two_eps_distance(scenario, transfer):
    x = random_state(np.random.default_rng(3), scenario)
    r0 = SphereAccelerationRows(transfer.sigma1, transfer.barrier, transfer.witness, 0.0)
    r1 = SphereAccelerationRows(transfer.sigma1, transfer.barrier, transfer.witness, 0.4)
    d = x[0:3] - scenario.centers
    np.testing.assert_allclose(r1.rows(x)[1] - r0.rows(x)[1], 0.8 * np.linalg.norm(d, axis=1))
    with pytest.raises(ValueError, match="epsilon must be finite and >= 0"):
        SphereAccelerationRows(transfer.sigma1, transfer.barrier, transfer.witness, -1.0)


# ---- thrust-vector set ------------------------------------------------------------------------


def test_thrust_vector_set_is_an_inner_approximation(params):
    ts = ThrustVectorSet()
    G, h, V = ts.polytope(params.mass, params.gravity, params.max_thrust)
    g = params.gravity
    w_max = ts.thrust_fraction * params.max_thrust / params.mass
    tilt = math.radians(ts.max_tilt_deg)

    def in_true_set(a, tol=1e-9):
        w = a + g * E3
        return (
            w[2] >= ts.floor_fraction * g - tol
            and np.linalg.norm(w) <= w_max + tol
            and math.hypot(w[0], w[1]) <= math.tan(tilt) * w[2] + tol
        )

    assert np.all(G @ V.T <= h[:, None] + 1e-9)  # the vertices belong to the polytope
    rng = np.random.default_rng(4)
    lo, hi = V.min(axis=0), V.max(axis=0)
    pts = rng.uniform(lo, hi, (20000, 3))
    inside = np.all(pts @ G.T <= h, axis=1)
    assert inside.sum() > 1000
    assert all(in_true_set(a) for a in pts[inside])  # every polytope point is achievable
    assert np.all(G @ np.zeros(3) < h)  # hover (a = 0) is strictly inside
    # a tilt of 40° at hover thrust is inside (the inscribed octagon reaches 42.7°)
    w = g * np.array([math.sin(math.radians(40)), 0, math.cos(math.radians(40))])
    assert np.all(G @ (w - g * E3) <= h)
    with pytest.raises(ValueError, match="max_tilt_deg"):
        ThrustVectorSet(max_tilt_deg=95).polytope(params.mass, g, params.max_thrust)


# ---- realisation ------------------------------------------------------------------------------


def test_realisation_of_the_nominal_is_the_nominal(scenario, params, transfer):
    form = make_acc(transfer, params)
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = random_state(rng, scenario)
        u_nom = np.concatenate([[rng.uniform(3, 8)], rng.uniform(-0.1, 0.1, 3)])
        a_nom = rng.uniform(-3, 3, 3)
        u, _ = form.realise(x, u_nom, a_nom, a_nom.copy())
        np.testing.assert_array_equal(u, u_nom)


def test_realisation_thrust_and_error_closed_form(scenario, params, transfer):
    """``f = f_nom + m (a − a_nom)·b3`` and, for ``f_nom = m (a_nom + g e3)·b3``,
    ``e_a = −(I − b3 b3ᵀ)(a + g e3)``; the moment pulls b3 toward the safe direction."""
    form = make_acc(transfer, params)
    rng = np.random.default_rng(6)
    m, g = params.mass, params.gravity
    for _ in range(20):
        x = random_state(rng, scenario, tilt=0.3)
        b3 = x[[8, 11, 14]]
        a_nom = rng.uniform(8, 12) * b3 - g * E3  # the nominal thrust is along b3
        u_nom = np.array([m * (a_nom + g * E3) @ b3, 0.0, 0.0, 0.0])
        a = a_nom + rng.uniform(-3, 3, 3)
        u, err = form.realise(x, u_nom, a_nom, a)
        assert u[0] == pytest.approx(u_nom[0] + m * (a - a_nom) @ b3, rel=1e-12)
        w = a + g * E3
        e_a = -(np.eye(3) - np.outer(b3, b3)) @ w
        assert err == pytest.approx(np.linalg.norm(e_a), rel=1e-9, abs=1e-12)
        # the moment change M − M_nom turns b3 toward w: its body-frame angular acceleration
        # has a positive component along b3 × w expressed in the body frame
        R = x[6:15].reshape(3, 3)
        turn = R.T @ np.cross(b3, w / np.linalg.norm(w))
        if np.linalg.norm(turn) > 1e-3:
            dM = np.linalg.solve(params.J, u[1:] - u_nom[1:])
            assert dM[:2] @ turn[:2] > 0


# ---- the filter -------------------------------------------------------------------------------


def test_filter_passes_a_feasible_nominal_through_bit_for_bit(scenario, params, transfer):
    form = make_acc(transfer, params, epsilon=0.3, circulation=0.5)
    filt = TcbfFilter(form, config=FilterConfig())
    rng = np.random.default_rng(7)
    passed = 0
    for _ in range(200):
        x = random_state(rng, scenario)
        u_nom = np.concatenate([[rng.uniform(3, 8)], rng.uniform(-0.1, 0.1, 3)])
        a_nom = rng.uniform(-2, 2, 3)
        A, b, _ = form.rows(x)
        feasible = np.all(A @ a_nom >= b) and np.all(form.G @ a_nom <= form.h)
        out = filt.filter(x, u_nom, a_nom)
        if feasible:
            passed += 1
            np.testing.assert_array_equal(out["u_safe"], u_nom)
            assert out["intervention"] == 0.0
        else:
            assert out["intervention"] > 0.0
            w = out["qp_solution"]
            assert np.all(A @ w - b >= -1e-6) or out["status"] == 1.0
    assert 20 < passed < 200


def test_single_row_closed_form(params, transfer):
    """One active row, inside the thrust set: ``a = a_nom + (b − A a_nom)/‖A‖² Aᵀ``."""
    form = make_acc(transfer, params)
    filt = TcbfFilter(form, config=FilterConfig())
    c, rho = transfer.barrier.centers[0], transfer.barrier.radii[0]
    x = np.zeros(18)
    x[0:3] = c + np.array([-(rho + 0.6), 0.0, 0.0])
    x[3:6] = [1.5, 0.0, 0.0]  # flying at the sphere
    x[6:15] = np.eye(3).reshape(9)
    a_nom = np.array([0.5, 0.2, 0.0])
    A, b, _ = form.rows(x)
    violated = np.flatnonzero(A @ a_nom < b)
    assert list(violated) == [0]
    out = filt.filter(x, np.array([params.mass * params.gravity, 0, 0, 0]), a_nom)
    Ai = A[0]
    want = a_nom + (b[0] - Ai @ a_nom) / (Ai @ Ai) * Ai
    np.testing.assert_allclose(out["qp_solution"], want, atol=1e-9)
    assert out["status"] == 0.0 and out["active_rows"] == 1.0


def test_deadlock_breaking_adds_the_circulation_term(params):
    """κ c_i (e3 × n_i) added to a nominal that pushes straight at a sphere (head-on)."""
    from tcbf_drake.core.instances import paper_instance

    transfer = paper_instance(params, [[5.0, 5.0, 2.0]], [1.2])
    form0 = make_acc(transfer, params)
    form = make_acc(transfer, params, circulation=0.5)
    c, rho = transfer.barrier.centers[0], transfer.barrier.radii[0]
    x = np.zeros(18)
    x[0:3] = c + np.array([-(rho + 0.6), 0.0, 0.0])
    x[3:6] = [1.5, 0.0, 0.0]
    x[6:15] = np.eye(3).reshape(9)
    a_nom = np.array([2.0, 0.0, 0.0])
    A, b, _ = form.rows(x)
    adjusted = form.adjust_nominal(x, a_nom, A, b)
    n = A[0] / np.linalg.norm(A[0])
    c0 = (b[0] - A[0] @ a_nom) / np.linalg.norm(A[0])  # no tangential drive: full κ c_0
    others = [i for i in np.flatnonzero(A @ a_nom < b) if i != 0]
    assert others == []
    np.testing.assert_allclose(adjusted, a_nom + 0.5 * c0 * np.cross(E3, n), atol=1e-12)
    np.testing.assert_array_equal(form0.adjust_nominal(x, a_nom, A, b), a_nom)
    # the filtered thrust vector now has a sideways part; without κ it has none
    f0 = TcbfFilter(form0).filter(x, np.array([5.0, 0, 0, 0]), a_nom)["qp_solution"]
    f1 = TcbfFilter(form).filter(x, np.array([5.0, 0, 0, 0]), a_nom)["qp_solution"]
    assert abs(f0[1]) < 1e-9 and f1 @ np.cross(E3, n) > 0.1
    # the realisation starts from the *unadjusted* a_nom (the one u_nom belongs to)
    u_nom = np.array([5.0, 0.01, -0.02, 0.0])
    out = TcbfFilter(form).filter(x, u_nom, a_nom)
    want, _ = form.realise(x, u_nom, a_nom, out["qp_solution"])
    np.testing.assert_array_equal(out["u_safe"], want)
    # a vehicle already moving around the sphere (tangential drive ≥ κ c_0) gets no push
    x[4] = 0.5 * c0 / transfer.barrier.k_b1 + 1.0
    A, b, _ = form.rows(x)
    np.testing.assert_array_equal(form.adjust_nominal(x, a_nom, A, b), a_nom)


def test_non_finite_inputs_give_a_finite_fallback(scenario, params, transfer):
    filt = TcbfFilter(make_acc(transfer, params))
    x = random_state(np.random.default_rng(8), scenario)
    x[4] = np.nan
    out = filt.filter(x, np.array([5.0, 0, 0, 0]), np.zeros(3))
    assert out["status"] == 2.0
    assert all(np.all(np.isfinite(np.atleast_1d(v))) for v in out.values())


def test_formulation_with_external_polytope_is_rejected(params, transfer):
    with pytest.raises(ValueError, match="carries its own input set"):
        TcbfFilter(make_acc(transfer, params), np.eye(3), np.ones(3))


# ---- builder and scenario -------------------------------------------------------------------


def test_builder_wires_a_nom_and_picks_the_formulation(scenario):
    nav = MakeNavigationDiagram(scenario)
    assert nav.formulation.name == scenario.filter.formulation == "braking"  # the default
    port = nav.filter.get_a_nom_input_port()
    ctx = nav.diagram.CreateDefaultContext()
    assert port.HasValue(nav.filter.GetMyContextFromRoot(ctx))
    sc = load_scenario("forest_demo")
    sc.filter.formulation = "acceleration"
    nav = MakeNavigationDiagram(sc)
    assert nav.formulation.name == "acceleration"
    ctx = nav.diagram.CreateDefaultContext()
    assert nav.filter.get_a_nom_input_port().HasValue(nav.filter.GetMyContextFromRoot(ctx))
    sc = load_scenario("forest_demo")
    sc.filter.formulation = "paper"
    nav = MakeNavigationDiagram(sc)
    assert nav.formulation.name == "paper"
    assert nav.filter.get_a_nom_input_port() is None
    # LQR has no a_nom output: the (braking) filter's a_nom stays unconnected
    nav = MakeNavigationDiagram(scenario, controller="lqr")
    ctx = nav.diagram.CreateDefaultContext()
    assert not nav.filter.get_a_nom_input_port().HasValue(nav.filter.GetMyContextFromRoot(ctx))


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("formulation", "banana", "valid names are"),
        ("epsilon", -0.1, "filter.epsilon"),
        ("epsilon", float("nan"), "filter.epsilon"),
        ("circulation", float("inf"), "filter.circulation"),
        ("max_tilt_deg", 90.0, "filter.max_tilt_deg"),
    ],
)
def test_scenario_rejects_bad_formulation_settings(field, value, match):
    sc = load_scenario("forest_demo")
    setattr(sc.filter, field, value)
    with pytest.raises(ScenarioError, match=match):
        validate_scenario(sc)


def test_make_formulation_uses_the_scenario_settings(scenario, params, transfer):
    sc = load_scenario("forest_demo")
    sc.filter.formulation = "acceleration"  # filter.epsilon and .circulation are its settings
    sc.filter.epsilon, sc.filter.circulation, sc.filter.max_tilt_deg = 0.7, 0.2, 30.0
    form = make_formulation(sc, params, transfer)
    assert form.name == "acceleration"
    assert form.epsilon == 0.7 and form.circulation == 0.2
    assert form.thrust_set.max_tilt_deg == 30.0


@pytest.mark.parametrize("formulation", ["paper", "acceleration", "backstep"])
@pytest.mark.parametrize("thrust", [1e6, 1e12, 1e20, 1e300])
def test_absurd_nominal_thrust_gives_a_safe_bounded_input(formulation, thrust):
    """Issue 17: a nominal thrust of 1e6 N and beyond (a broken controller) used to make the
    QP fail and the fallback break the rows, or pass ``u_nom`` through unprojected. Now the
    filter aims at the input set's box, returns an input inside the rotor box that meets the
    rows (where they can be met), reports the tick as a fallback, and logs the real nominal."""
    from tcbf_drake.safety.filter import STATUS_FALLBACK, rotor_polytope

    sc = load_scenario("head_on")
    sc.filter.formulation = formulation
    params = sc.vehicle_params()
    filt = TcbfFilter(make_formulation(sc, params, make_transfer(sc, params)))
    x = np.zeros(18)
    x[0:3] = (2.5, 5.0, 2.0)  # 2.5 m before the sphere, level, slowly approaching
    x[3] = 0.5
    x[6:15] = np.eye(3).reshape(9)
    u_nom = np.array([thrust, 0.0, 0.0, 0.0])
    out = filt.filter(x, u_nom, np.array([0.0, 0.0, thrust]))
    assert all(np.all(np.isfinite(np.atleast_1d(v))) for v in out.values())
    assert out["status"] == STATUS_FALLBACK
    np.testing.assert_array_equal(out["u_nom_sampled"], u_nom)
    G, h, _ = rotor_polytope(params, 0.0)  # the plain rotor box
    norms = np.linalg.norm(G, axis=1)
    assert np.max((G @ out["u_safe"] - h) / norms) <= 1e-6
    form = filt.formulation
    args = (x, form.initial_input) if getattr(form, "uses_previous_input", False) else (x,)
    A, b, _ = form.rows(*args)
    assert np.min(A @ out["qp_solution"] - b) >= -1e-6
