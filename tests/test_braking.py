"""The ``braking`` formulation (the default): the barrier and its rows against finite
differences and closed forms, validity under the bounded input, the filter's own realisation,
pass-through bit for bit, the engagement weight and the bound on the jump in ``M``, the
attitude envelope, the rotor box, and its scenario validation."""

import dataclasses
import math

import numpy as np
import pytest

from tcbf_drake.core.braking import BrakingBarrier, bounds_half_spaces
from tcbf_drake.factories import make_braking, make_formulation, make_transfer
from tcbf_drake.quadrotor.params import mixer_matrix
from tcbf_drake.safety import braking
from tcbf_drake.safety.braking import BrakingFormulation
from tcbf_drake.safety.filter import TcbfFilter
from tcbf_drake.safety.formulations import DEFAULT_FORMULATION
from tcbf_drake.scenario import ScenarioError, load_scenario, validate_scenario

RNG = np.random.default_rng(7)


@pytest.fixture(scope="module", params=[0.0, 0.1], ids=["no_reaction", "reaction_0.1s"])
def barrier(request):
    """Eight spheres and the box's faces, without and with the reaction time τ_r of (B1)."""
    c = RNG.uniform(0, 10, (8, 3))
    r = RNG.uniform(0.4, 1.2, 8)
    n, o = bounds_half_spaces([0, 0, 0], [10, 10, 4], 0.35, keep_inside=True)
    return BrakingBarrier(c, r, n, o, a_brake=3.0, k=2.0, epsilon=0.5, reaction=request.param)


@pytest.fixture(scope="module")
def head_on():
    return load_scenario("head_on")


@pytest.fixture(scope="module")
def form(head_on):
    return make_braking(head_on, head_on.vehicle_params())


def hover(p, v=(0.0, 0.0, 0.0)):
    x = np.zeros(18)
    x[0:3], x[3:6] = p, v
    x[6:15] = np.eye(3).reshape(9)
    return x


def test_braking_is_the_default_formulation():
    assert DEFAULT_FORMULATION == "braking"
    assert load_scenario("forest_demo").filter.formulation == "braking"


def test_half_spaces_of_the_bounds_box():
    n, o = bounds_half_spaces([0, 0, 0], [10, 8, 4], 0.3)
    np.testing.assert_array_equal(n, [[0, 0, 1]])
    np.testing.assert_allclose(o, [0.3])
    n, o = bounds_half_spaces([0, 0, 0], [10, 8, 4], 0.3, keep_inside=True)
    assert len(n) == 6
    # a point 0.3 m inside every face is on every kept boundary
    for p in ([0.3, 4, 2], [9.7, 4, 2], [5, 0.3, 2], [5, 7.7, 2], [5, 4, 0.3], [5, 4, 3.7]):
        assert np.isclose(np.min(n @ np.array(p, float) - o), 0.0)


def test_value_is_distance_minus_braking_distance(barrier):
    p, v = np.array([5.0, 5.0, 2.0]), np.array([0.3, -1.2, 0.4])
    s, n, u, _ = barrier.geometry(p, v)
    d = p - barrier.centers
    np.testing.assert_allclose(s[:8], np.linalg.norm(d, axis=1) - barrier.radii)
    np.testing.assert_allclose(u[:8], -(d / np.linalg.norm(d, axis=1)[:, None]) @ v)
    Q = 0.5 * (u + np.sqrt(u * u + 0.04))  # σ = 0.2 m/s
    # the distance left minus the stopping distance: τ_r Q (reaction) + Q²/(2 a_b) (braking)
    np.testing.assert_allclose(barrier.value(p, v), s - barrier.reaction * Q - Q**2 / 6.0)
    assert np.all(Q >= np.maximum(0, u)) and np.all(Q - np.maximum(0, u) <= 0.1 + 1e-12)


def test_time_derivative_matches_finite_differences(barrier):
    for _ in range(20):
        p, v, a = RNG.uniform(0, 10, 3), RNG.normal(0, 2, 3), RNG.normal(0, 3, 3)
        h = 1e-6
        fd = (
            barrier.value(p + h * v + 0.5 * h * h * a, v + h * a)
            - barrier.value(p - h * v + 0.5 * h * h * a, v - h * a)
        ) / (2 * h)
        np.testing.assert_allclose(barrier.time_derivative(p, v, a), fd, atol=1e-6)


def test_rows_are_the_tightened_cbf_condition(barrier):
    """A a − b = a_b (ḃ1 + k b1) − G ε for every a (B3): the row holds iff the condition
    does; G = ‖A_i‖ (the rows' normals are unit vectors times G ≥ max(0, u) > 0)."""
    for _ in range(20):
        p, v, a = RNG.uniform(0, 10, 3), RNG.normal(0, 2, 3), RNG.normal(0, 3, 3)
        A, b, b1 = barrier.rows(p, v)
        G = np.linalg.norm(A, axis=1)
        assert np.all(G >= np.maximum(0.0, barrier.geometry(p, v)[2])) and np.all(G > 0)
        lhs = A @ a - b
        rhs = 3.0 * (barrier.time_derivative(p, v, a) + 2.0 * b1) - 0.5 * G
        np.testing.assert_allclose(lhs, rhs, atol=1e-9)


def test_every_row_is_feasible_on_the_ball_of_radius_a_brake_plus_epsilon(barrier):
    """Definition 1 on the bounded input: at states with b1_i ≥ 0, a = (a_b + ε) n_i meets
    row i (and so the CBF condition holds under any error ‖e‖ ≤ ε)."""
    checked = 0
    for _ in range(3000):
        p, v = RNG.uniform(0, 10, 3), RNG.normal(0, 3, 3)
        A, b, b1 = barrier.rows(p, v)
        _, n, _, _ = barrier.geometry(p, v)
        for i in np.flatnonzero(b1 >= 0):
            assert A[i] @ (3.5 * n[i]) >= b[i] - 1e-9
            checked += 1
    assert checked > 1000


def test_bad_barrier_input_is_refused():
    with pytest.raises(ValueError, match="unit vectors"):
        BrakingBarrier(np.zeros((0, 3)), [], [[0, 0, 2.0]], [0.0], a_brake=3.0, k=1.0)
    with pytest.raises(ValueError, match="a_brake"):
        BrakingBarrier([[0, 0, 0]], [1.0], a_brake=0.0, k=1.0)
    with pytest.raises(ValueError, match="2 centres but 1 radii"):
        BrakingBarrier([[0, 0, 0], [1, 1, 1]], [1.0], a_brake=1.0, k=1.0)


def test_the_thrust_set_must_contain_the_braking_ball(head_on):
    params = head_on.vehicle_params()
    barrier = BrakingBarrier(head_on.centers, [1.0], a_brake=4.5, k=2.0, epsilon=1.0)
    with pytest.raises(ValueError, match="exceeds the radius"):
        BrakingFormulation(barrier, params, period=0.002)
    bad = dataclasses.replace(
        head_on,
        filter=dataclasses.replace(
            head_on.filter, braking=dataclasses.replace(head_on.filter.braking, a_brake=6.0)
        ),
    )
    with pytest.raises(ScenarioError, match="filter.braking: a_brake"):
        validate_scenario(bad)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("t_out", 0.0, "t_out must be finite and > 0"),
        ("circulation", -1.0, "circulation must be finite and >= 0"),
        ("tilt_envelope_deg", 95.0, "tilt_envelope_deg must be in"),
        ("k_R", math.nan, "k_R must be finite"),
        ("thrust_floor", 1.5, "thrust_floor: must be in"),
        ("epsilon", 1e9, "epsilon"),
    ],
)
def test_bad_braking_gains_name_the_field(head_on, field, value, message):
    bad = dataclasses.replace(
        head_on,
        filter=dataclasses.replace(
            head_on.filter, braking=dataclasses.replace(head_on.filter.braking, **{field: value})
        ),
    )
    with pytest.raises(ScenarioError, match=message):
        validate_scenario(bad)


def test_the_floor_is_a_row(form, head_on):
    params = head_on.vehicle_params()
    assert form.num_rows == len(head_on.obstacles) + 6  # the floor and, keep_inside, 5 faces
    # falling toward the floor at 2 m/s from 0.8 m: the floor row asks to brake upward
    x = hover([1.0, 1.0, 0.8], [0.0, 0.0, -2.0])
    A, b, b1 = form.rows(x)
    floor_row = len(head_on.obstacles)
    A, b, b1 = A[: floor_row + 1], b[: floor_row + 1], b1[: floor_row + 1]
    floor = params.body_radius + head_on.filter.margin
    Q = 0.5 * (2.0 + np.sqrt(4.0 + 0.04))
    tau = head_on.filter.braking.reaction_time  # the stopping distance τ_r Q + Q²/(2 a_b)
    assert tau > 0
    assert np.isclose(b1[-1], 0.8 - floor - tau * Q - Q**2 / 6.0)
    np.testing.assert_allclose(A[-1], [0, 0, (Q + 3.0 * tau) * Q / np.sqrt(4.04)])
    assert b[-1] > A[-1] @ np.zeros(3)  # free fall's a = 0 (hover thrust) violates it


def test_u_nom_that_meets_every_row_passes_bit_for_bit(form):
    filt = TcbfFilter(form)
    x = hover([1.0, 5.0, 2.0], [0.2, 0.0, 0.0])
    u_nom = np.array([0.5 * 9.81 + 1e-13, 1e-4, -2e-4, 3e-5])
    out = filt.filter(x, u_nom)
    assert out["u_safe"].tobytes() == u_nom.tobytes()
    assert out["intervention"] == 0.0 and out["memory"][0] == 0.0


def _approach(form):
    """A state flying at the head_on sphere at 3 m/s, 0.9 m from its inflated surface."""
    c, rho = form.barrier.centers[0], form.barrier.radii[0]
    return hover(c - np.array([rho + 0.9, 0.0, 0.0]), [3.0, 0.0, 0.0])


def test_engaging_owns_the_realisation_and_hands_back_continuously(head_on):
    # the observer off: this test holds the state fixed and then jumps it, which an observer
    # reads as an enormous disturbance (tested on its own below)
    sc = dataclasses.replace(head_on)
    sc.filter = dataclasses.replace(
        head_on.filter,
        braking=dataclasses.replace(
            head_on.filter.braking, disturbance_tau=0.0, feedforward_tau=0.0
        ),
    )  # and the feed-forward unfiltered: the jump of the command is fed forward in one tick
    form = make_braking(sc, sc.vehicle_params())
    filt = TcbfFilter(form)
    m, g = form.params.mass, form.params.gravity
    x = _approach(form)
    # a nominal that pushes on into the obstacle, its moments far from the filter's own
    u_nom = np.array([m * g, 0.3, -0.2, 0.05])
    a_push = np.array([4.0, 0.0, 0.0])
    mem = None
    lams = []
    for _ in range(8):
        before = mem
        out = filt.filter(x, u_nom, a_nom=a_push, memory=mem)
        mem = out["memory"]
        lams.append(mem[0])
    # λ rises by Δt/T_in per tick: 0.2, 0.4, ... then 1
    np.testing.assert_allclose(lams[:5], [0.2, 0.4, 0.6, 0.8, 1.0])
    assert out["intervention"] > 0.1 and out["status"] == 0.0
    a_star = out["qp_solution"]
    A, b, _ = form.rows(x)
    assert np.all(A @ a_star >= b - 1e-9)
    # the applied input is the owned one (λ = 1), whatever M_nom was
    own = form.fit_rotor_box(form.own_input(x, a_star, A, b, before[4:7]))
    np.testing.assert_allclose(out["u_safe"][1:], own[1:], atol=1e-9)
    # far from everything the nominal meets every row: λ falls by Δt/T_out per tick, and the
    # applied moments move by at most (Δt/T_out)‖M_nom − M_own‖ per tick at a fixed state
    far = hover([1.0, 5.0, 2.0])
    u_far = np.array([m * g, 0.02, -0.01, 0.0])
    prev, lam_prev, ticks = None, mem[0], 0
    while True:
        out = filt.filter(far, u_far, memory=mem)
        mem = out["memory"]
        ticks += 1
        if out["u_safe"].tobytes() == u_far.tobytes():
            break
        assert np.isclose(mem[0], max(0.0, lam_prev - 0.002 / 0.3))
        # the own law toward this tick's decision (the nominal's intent: it meets every row)
        own = form.own_input(far, u_far_a := out["qp_solution"], *form.rows(far)[:2])
        gap = np.linalg.norm(u_far[1:] - own[1:])
        if ticks > 2:  # (tick 1 feeds forward the jump of the command from the old state)
            assert np.linalg.norm(out["u_safe"][1:] - prev) <= 0.002 / 0.3 * gap + 1e-9
        prev, lam_prev = out["u_safe"][1:].copy(), mem[0]
        assert ticks < 200 and u_far_a is not None
    assert 140 <= ticks <= 152  # T_out / Δt = 150 ticks, then bit for bit


def test_a_flipping_moment_command_is_held_in_the_attitude_envelope(form):
    """A nominal whose moments would roll the vehicle past the envelope (the LQR after an
    override, README) engages the filter, and the applied moments meet the envelope rows."""
    filt = TcbfFilter(form)
    x = hover([1.0, 5.0, 2.0])
    th = math.radians(50.0)  # rolled 50°, rolling on at 3 rad/s
    R = np.array([[1, 0, 0], [0, math.cos(th), -math.sin(th)], [0, math.sin(th), math.cos(th)]])
    x[6:15], x[15:18] = R.reshape(9), [3.0, 0.0, 0.0]
    u_nom = np.array([8.0, 10.9, -12.7, 0.06])
    C, d = form.envelope_rows(x)
    assert np.max(d - C @ u_nom[1:]) > 0
    out = filt.filter(x, u_nom)
    assert out["intervention"] > 1.0
    assert np.all(C @ out["u_safe"][1:] >= d - 1e-6)
    w2 = np.linalg.inv(mixer_matrix(form.params)) @ out["u_safe"]
    assert np.all(w2 >= form._w2_lo - 1e-6) and np.all(w2 <= form._w2_hi + 1e-6)


def test_the_owned_input_stays_in_the_rotor_box(form):
    G = np.linalg.inv(mixer_matrix(form.params))
    for _ in range(200):
        u = np.concatenate([[RNG.uniform(-5, 80)], RNG.normal(0, 3, 3)])
        w2 = G @ form.fit_rotor_box(u)
        assert np.all(w2 >= form._w2_lo - 1e-9) and np.all(w2 <= form._w2_hi + 1e-9)


def test_the_intent_of_a_controller_without_a_nom(form):
    """Without moments the intent is the acceleration u_nom realises now; a moment that tilts
    the body toward +x gives an intent with a +x component."""
    m, g = form.params.mass, form.params.gravity
    x = hover([1.0, 5.0, 2.0])
    np.testing.assert_allclose(form.nominal(x, np.array([m * g, 0, 0, 0])), 0.0, atol=1e-12)
    a = form.nominal(x, np.array([m * g, 0.0, 0.02, 0.0]))  # +M_y pitches the thrust to +x
    assert a[0] > 0.1 and abs(a[1]) < 1e-12
    hint = np.array([0.3, -0.2, 0.1])
    np.testing.assert_array_equal(form.nominal(x, np.array([m * g, 0, 0, 0]), hint), hint)


def test_the_other_formulations_have_the_floor(head_on):
    params = head_on.vehicle_params()
    transfer = make_transfer(head_on, params)
    assert transfer.num_constraints == len(head_on.obstacles)
    assert make_transfer(head_on, params, floor=True).num_constraints == 2
    # the spheres' rows and the floor's (backstep: and the attitude envelope's two)
    for name, extra in (("paper", 1), ("acceleration", 1), ("backstep", 3)):
        sc = dataclasses.replace(
            head_on, filter=dataclasses.replace(head_on.filter, formulation=name)
        )
        assert make_formulation(sc, params, transfer).num_rows == len(head_on.obstacles) + extra


@pytest.fixture(scope="module")
def not_escalating(form):
    """The default formulation with the escalation of its deadlock breaking off."""
    assert form.gains.escalation_time == 2.0  # on by default
    gains = dataclasses.replace(form.gains, escalation_time=0.0)
    return BrakingFormulation(form.barrier, form.params, period=form.period, gains=gains)


@pytest.mark.skipif(not __import__("tcbf_drake").kernels.ENABLED, reason="kernels disabled")
@pytest.mark.parametrize("escalation", [True, False], ids=["default", "not_escalating"])
def test_the_compiled_tick_equals_the_reference_tick(form, not_escalating, escalation):
    """:func:`braking_tick` against the general Python path (``fast_paths=False``, every stage
    solved in full) on random ticks near the obstacle and the floor: same input and telemetry
    to 1e-6, and it must take the common cases (the kernel's ticks are counted)."""
    from tcbf_drake.safety.filter import FilterConfig

    form = form if escalation else not_escalating
    fused = TcbfFilter(form)
    ref = TcbfFilter(form, config=FilterConfig(fast_paths=False))
    assert fused._fused is not None and ref._fused is None
    m, g = form.params.mass, form.params.gravity
    c = form.barrier.centers[0]
    taken, rose, escaping, flagged = 0, 0, 0, 0
    for _ in range(400):
        slow = RNG.random() < 0.3  # below escalation_speed: the stuck measure rises
        v = RNG.normal(0, 1.5, 3) * (0.03 if slow else 1.0)
        x = hover(c + RNG.normal(0, 1, 3) * [1.5, 1.5, 0.6], v)
        if RNG.random() < 0.25:  # at the box's wall x = 10 (its row, 0.35 m inflated)
            x[0] = 10.0 - 0.35 - RNG.uniform(0.0, 0.3)
        x[2] = max(x[2], 0.4)
        ax = RNG.normal(0, 0.3, 3)
        th = np.linalg.norm(ax)
        K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]]) / th
        x[6:15] = (np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K).reshape(9)
        x[15:18] = RNG.normal(0, 1.0, 3)
        u_nom = np.concatenate([[m * g * RNG.uniform(0.7, 1.5)], RNG.normal(0, 0.05, 3)])
        a = RNG.normal(0, 2, 3) if RNG.random() < 0.5 else None
        f_prev = RNG.choice([0.0, m * g * RNG.uniform(0.5, 2.0)])  # 0: the observer's 1st tick
        mem = np.concatenate(
            [
                [RNG.choice([0.0, 0.5, 1.0])],
                RNG.normal(0, 1, 6),
                x[3:6] - 0.002 * RNG.normal(0, 3, 3),  # the previous velocity
                x[[8, 11, 14]] + RNG.normal(0, 0.01, 3),  # the previous body axis
                [f_prev],
                RNG.normal(0, 2, 3) * RNG.choice([0.0, 1.0, 10.0]),  # d̂ (10: above the cap)
                [RNG.choice([0.0, 0.5, 0.999, 1.0, 1.5])],  # σ: the push, then the roundabout
                [RNG.choice([0.0, 1.0, -1.0])],  # the roundabout's sense (0: not escalated)
            ]
        )
        u1, t1 = fused.step(x, u_nom, a, None, mem)
        u2, t2 = ref.step(x, u_nom, a, None, mem)
        np.testing.assert_allclose(u1, u2, atol=1e-6, rtol=1e-6)
        np.testing.assert_allclose(t1, t2, atol=1e-6, rtol=1e-6)
        code = fused._run_fused(x, u_nom, a, mem)
        taken += code is not None
        rose += t2[-2] > mem[17]
        escaping += mem[17] >= 1.0 and t2[-2] > 0.0
        flagged += t2[-1] != 0.0 and mem[18] == 0.0
    assert taken > 300
    if escalation:
        assert rose > 20 and escaping > 20 and flagged > 5
    else:
        assert rose == escaping == flagged == 0


def test_the_fed_forward_rate_follows_the_low_passed_command(head_on):
    """A command that jitters by ±0.2 m/s² per tick (velocity noise through the rows) moves the
    raw feed-forward by rad/s per tick; low-passed with τ_ff it moves by ~Δt/τ_ff of that."""
    x = hover([1.5, 5.0, 2.0])
    spread = {}
    for tau in (0.0, 0.05):
        sc = dataclasses.replace(head_on)
        sc.filter = dataclasses.replace(
            head_on.filter,
            braking=dataclasses.replace(
                head_on.filter.braking, feedforward_rate=5.0, feedforward_tau=tau
            ),
        )
        form = make_braking(sc, sc.vehicle_params())
        A, b, _ = form.rows(x)
        a_ff, moments = np.zeros(3), []
        for k in range(200):
            a = np.array([0.2 * (-1) ** k, 0.0, 0.0])
            moments.append(form.own_input(x, a, A, b, a_ff)[1:3])
            a_ff = form.smoothed_command(a, a_ff)
        spread[tau] = np.ptp(np.array(moments[100:]), axis=0).max()
        if tau:  # the closed form of the filter: a_ff ← a_ff + β (a − a_ff)
            beta = 1 - math.exp(-form.period / tau)
            np.testing.assert_allclose(form.smoothed_command([1, 0, 0], [0, 0, 0]), [beta, 0, 0])
    assert spread[0.05] < 0.2 * spread[0.0]


def _observed_flight(form, d, ticks, u_of):
    """Ticks of the filter on states that move as the plant does under the realised thrust and
    a constant disturbance acceleration ``d``, the vehicle level: returns the last output."""
    filt = TcbfFilter(form)
    dt, m, g = form.period, form.params.mass, form.params.gravity
    x = hover([1.5, 5.0, 2.0])  # 2.35 m from the head_on sphere's inflated surface
    mem, out = None, None
    for _ in range(ticks):
        out = filt.filter(x, u_of(x), memory=mem)
        mem = out["memory"]
        f = form.realised_thrust(out["u_safe"])
        x = x.copy()
        x[3:6] += dt * (np.array([0.0, 0.0, f / m - g]) + d)
        x[0:3] += dt * x[3:6]
    return out


def test_the_observer_estimates_a_constant_disturbance(form):
    """Far from every row the nominal passes; the observer's ``d̂`` converges to the constant
    disturbance of the plant model (closed form: a first-order filter, ``e^{−t/τ}``)."""
    m, g = form.params.mass, form.params.gravity
    d = np.array([1.5, -2.0, 0.5])
    out = _observed_flight(form, d, 250, lambda x: np.array([m * g, 0.0, 0.0, 0.0]))
    tau, t = form.gains.disturbance_tau, 249 * form.period
    np.testing.assert_allclose(out["memory"][14:17], d * (1 - math.exp(-t / tau)), atol=1e-6)
    assert out["u_safe"].tobytes() == np.array([m * g, 0.0, 0.0, 0.0]).tobytes()


def test_a_mixer_clip_is_not_read_as_a_disturbance(form):
    """A nominal thrust above the rotors' total passes unclipped; the observer models the
    mixer's clip, so the estimate stays at the true disturbance (0)."""
    f_max = form.params.max_thrust
    out = _observed_flight(form, np.zeros(3), 100, lambda x: np.array([1.3 * f_max, 0, 0, 0]))
    np.testing.assert_allclose(out["memory"][14:17], 0.0, atol=1e-9)


def test_the_owned_realisation_compensates_the_estimate(form):
    """With ``d̂`` in memory the owned thrust vector is ``a* + g e3 − d̂``: at a level state and
    a vertical ``a*`` the owned thrust is ``m (a*_z + g − d̂_z)``, and the owned thrust may
    exceed the QP set's ceiling by ``m ‖d̂‖``."""
    m, g = form.params.mass, form.params.gravity
    x = hover([1.5, 5.0, 2.0])
    A, b, _ = form.rows(x)
    a = np.array([0.0, 0.0, 9.0])
    dc = np.array([0.0, 0.0, -1.5])
    u = form.own_input(x, a, A, b, None, dc)
    assert u[0] == pytest.approx(m * (9.0 + g + 1.5))
    assert form._f_hi < u[0] <= form.thrust_limit(dc)
    a_high = np.array([0.0, 0.0, 12.0])
    assert form.own_input(x, a_high, A, b)[0] == pytest.approx(form._f_hi)  # capped, no d̂
    assert form.own_input(x, a_high, A, b, None, dc)[0] == pytest.approx(form.thrust_limit(dc))


def test_certify_finds_no_violation_of_the_braking_rows(head_on):
    """Definition 1 on the bounded thrust-vector set, sampled on b1 = 0 of the sphere and the
    floor (closed form) and by the falsifier: no row fails (by construction: the set contains
    the ball of radius a_b + ε, and a = (a_b + ε) n meets a row on its boundary)."""
    from tcbf_drake.certify import certify

    report, doc = certify(head_on, "braking", samples=3000, seed=3, tilt_max_deg=80.0)
    assert not report.violated and doc["violations"] == 0
    assert doc["rows"] == {"spheres": 1, "half_spaces": 6}  # the floor, and keep_inside's 5


def test_certify_samples_lie_on_the_braking_level_sets(head_on):
    """Every sample is on b1_i = 0 of its drawn row (sphere or face) to rounding, inside the
    safe set of the others, and every row is drawn."""
    from tcbf_drake.certify import braking_rows

    problem = braking_rows(head_on, head_on.vehicle_params(), "rotor")
    bar = make_braking(head_on, head_on.vehicle_params()).barrier
    box = {"speed_max": 3.0, "tilt_max_deg": 60.0, "rate_max": 2.0, "safe_only": True}
    X, _, rows = problem.sample(500, np.random.default_rng(1), box)
    b1 = np.array([bar.value(x[0:3], x[3:6]) for x in X])
    np.testing.assert_allclose(b1[np.arange(len(X)), rows], 0.0, atol=1e-9)
    assert np.all(np.delete(b1, rows + b1.shape[1] * np.arange(len(X))) >= -1e-9)
    assert set(rows.tolist()) == set(range(bar.num_rows))


def test_certify_does_find_violations_of_a_braking_budget_the_set_cannot_give(head_on):
    """The same sampler and rows over a set that does not contain the ball (a 10° tilt limit
    instead of 45°): the check must find the states where braking fails."""
    from tcbf_drake import certify as cert
    from tcbf_drake.safety.formulations import ThrustVectorSet

    def narrow(scenario, params, input_set, *, rotor_floor=None):
        problem = cert.braking_rows(scenario, params, input_set)
        tvs = ThrustVectorSet(floor_fraction=0.5, max_tilt_deg=10.0)
        problem.G, problem.h, _ = tvs.polytope(params.mass, params.gravity, params.max_thrust)
        return problem

    cert.register_certify_formulation("braking_narrow_test", narrow)
    try:
        report, doc = cert.certify(head_on, "braking_narrow_test", samples=2000, seed=3)
    finally:
        del cert.CERTIFY_FORMULATIONS["braking_narrow_test"]
    assert report.violated and doc["violations"] > 0


def test_certify_reports_a_floor_row_in_words(head_on):
    """The report of a worst case on a half-space row (no centre) prints without error."""
    from tcbf_drake.certify import format_report, json_safe
    from tcbf_drake.certify.run import _describe_state

    x = hover([2.0, 2.0, 0.4])
    d = json_safe(_describe_state(x, head_on, head_on.vehicle_params(), 1, 1.0))
    assert d["half_space"] and d["speed"] == 0.0
    _, doc = __import__("tcbf_drake.certify").certify.certify(head_on, "braking", samples=200)
    doc["worst"].update(d)
    doc["worst"].pop("b1", None)
    assert "a half-space or shape row" in format_report(doc)


@pytest.mark.parametrize(
    "start, keep, message",
    [
        ([1.0, 5.0, 0.2], True, "within the inflated ground"),
        ([0.2, 5.0, 2.0], True, "of a face of the bounds box"),
        ([0.2, 5.0, 2.0], False, None),  # keep_inside off: only the ground is an obstacle
    ],
)
def test_a_start_inside_an_inflated_face_is_refused(head_on, start, keep, message):
    sc = dataclasses.replace(
        head_on,
        start=start,
        bounds=dataclasses.replace(head_on.bounds, keep_inside=keep),
    )
    if message is None:
        validate_scenario(sc)
    else:
        with pytest.raises(ScenarioError, match=message):
            validate_scenario(sc)


@pytest.mark.parametrize("field", ["center", "radius"])
def test_huge_obstacles_are_refused_not_silently_unfiltered(head_on, field):
    """An obstacle centre or radius of 1e160 m used to overflow the barriers and make the filter
    fall back on every tick while `fly` exited 0 (issue 28): now refused with the field."""
    from tcbf_drake.scenario import Obstacle

    ob = Obstacle([5.0, 5.0, 1e160], 0.8) if field == "center" else Obstacle([5.0, 5.0, 2.0], 1e160)
    sc = dataclasses.replace(head_on, obstacles=[ob])
    with pytest.raises(ScenarioError, match=rf"obstacles\[0\]\.{field}"):
        validate_scenario(sc)


def test_the_stuck_measure_rises_only_while_stuck(form):
    """σ (the push's escalation, memory[17]) rises by Δt/escalation_time on a tick where a_nom
    violates a row with a horizontal normal and the progress along a_nom is slow, falls by as
    much on a tick with progress, and drops below 1 at once on a tick where a_nom meets the
    rows (also when it violates only a level row: the floor); it stays in [0, 2]. The sense
    (memory[18]) is 0 below σ = 1, chosen when σ reaches 1, kept while σ falls, 0 again at 0."""
    step = form.period / form.gains.escalation_time
    A = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # a face ahead (+x), the floor
    b = np.array([-1.0, -5.0])  # a_x ≤ 1 toward the face, a_z ≥ −5
    push = np.array([3.0, 0.0, 0.0])  # into the face: violates row 0
    at_rest = hover([4.0, 5.0, 1.5])
    sliding = hover([4.0, 5.0, 1.5], [0.0, -1.0, 0.0])  # along the face: no progress
    creeping = hover([4.0, 5.0, 1.5], [0.3, 0.0, 0.0])  # forward along a_nom: progress

    def esc(s, met, x, sense=0.0):
        return form.escalation(s, sense, met, x, push, A, b)

    assert esc(0.5, False, at_rest)[0] == pytest.approx(0.5 + step)
    assert esc(0.5, False, sliding)[0] == pytest.approx(0.5 + step)
    assert esc(0.5, False, creeping)[0] == pytest.approx(0.5 - step)
    assert esc(0.5, True, at_rest)[0] == pytest.approx(0.5 - step)
    assert esc(1.5, True, at_rest, 1.0) == (pytest.approx(1.0 - step), 1.0)  # below 1 at once
    assert esc(1.5, False, creeping, 1.0) == (pytest.approx(1.5 - step), 1.0)  # still escaping
    assert esc(2.0, False, at_rest, 1.0) == (2.0, 1.0)
    assert esc(0.0, True, at_rest) == (0.0, 0.0)
    # the sense: none below σ = 1, chosen at 1 (a lone face: either way, +1), kept, gone at 0
    assert esc(0.5, False, at_rest) == (pytest.approx(0.5 + step), 0.0)
    assert esc(1.0 - step / 2, False, at_rest)[1] == 1.0
    assert esc(0.5, False, creeping, -1.0) == (pytest.approx(0.5 - step), -1.0)
    assert esc(step / 2, False, creeping, -1.0) == (0.0, 0.0)
    down = np.array([0.0, 0.0, -9.0])  # into the floor only: a level row, no circulation
    assert braking._turns(down, A, b) is False and braking._turns(push, A, b) is True
    off = BrakingFormulation(
        form.barrier,
        form.params,
        period=form.period,
        gains=dataclasses.replace(form.gains, escalation_time=0.0),
    )
    assert off.escalation(0.5, 1.0, False, at_rest, push, A, b) == (0.0, 0.0)


def test_a_wall_of_the_box_is_not_turned_around(form):
    """The world box's faces are left out of the escalation (``escalation_rows``): a nominal
    pushing into the wall ``x = 10`` (and along it, +y) is not stuck, σ falls; and once
    escalated at an obstacle (σ = 1.5, sense +1), the roundabout does not slide the vehicle
    along the wall the counter-clockwise way (−y) against the nominal: the QP's projection of
    ``a_nom`` slides it +y, in both the compiled and the reference tick (campaign
    ``world_0021``, the LQR: the roundabout had slid it into the box's corner)."""
    from tcbf_drake.safety.filter import FilterConfig

    x = hover([10.0 - 0.35 - 0.05, 5.0, 2.0])  # 5 cm from the wall's inflated face
    a_nom = np.array([3.0, 2.0, 0.0])
    A, b, _ = form.rows(x)
    n, S = form.barrier.num_rows, form.barrier.num_spheres
    violated = np.flatnonzero(A[:n] @ a_nom < b[:n])
    wall = S + 2  # the faces after the floor (bounds_half_spaces): x ≥ 0.35, then x ≤ 9.65
    assert np.allclose(A[wall] / np.linalg.norm(A[wall]), [-1.0, 0.0, 0.0])
    assert list(violated) == [wall]
    b_esc = form.escalation_rows(b)
    assert np.isneginf(b_esc[S : S + len(form.barrier.offsets)]).all()
    np.testing.assert_array_equal(b_esc[:S], b[:S])
    assert braking._turns(a_nom, A[:n], b[:n]) and not braking._turns(a_nom, A[:n], b_esc)
    step = form.period / form.gains.escalation_time
    m, g = form.params.mass, form.params.gravity
    u_nom = np.array([m * g, 0.0, 0.0, 0.0])
    fused, ref = TcbfFilter(form), TcbfFilter(form, config=FilterConfig(fast_paths=False))
    qp = fused.telemetry_layout["qp_solution"]
    for sigma, sense in ((0.5, 0.0), (1.5, 1.0)):
        mem = np.array(form.initial_memory, dtype=float)
        mem[7:10], mem[10:13] = x[3:6], x[[8, 11, 14]]
        mem[17], mem[18] = sigma, sense
        for filt in (fused, ref):
            _, tel = filt.step(x, u_nom, a_nom, None, mem)
            assert tel[-2] == pytest.approx(min(sigma, 1.0) - step)  # not stuck: σ falls
            # along the wall toward the nominal's side (the target moves by target_rate Δt a
            # tick from the memory's, 0 here: a small step, but +y)
            assert tel[qp][1] > 0.01
    assert fused._run_fused(x, u_nom, a_nom, mem) is not None  # the kernel took it


def test_the_roundabout_turns_the_way_the_rows_let_it(form):
    """In a wedge between two faces the counter-clockwise roundabout along the one that a_nom
    violates runs into the other: the sense chosen when the push escalates is the clockwise
    one, which the rows admit (the way out of campaign world_0074's wedge); along a lone face
    either sense is admitted and the sense is +1. Checked against the two targets' violations
    computed here."""
    v = np.zeros(3)
    n1 = np.array([-1.0, 0.0, 0.0])  # the face a_nom drives into (+x), outward normal −x
    n2 = np.array([0.0, 1.0, 0.0])  # a second face on the vehicle's −y side, normal +y
    A = np.vstack([n1, n2])
    b = np.array([-0.5, -0.1])  # n·a ≥ b: toward either face at most 0.5 resp. 0.1 m/s²
    a_nom = np.array([2.0, 0.0, 0.0])  # violates row 0 only
    ccw = np.cross([0.0, 0.0, 1.0], n1)  # e3 × n1 = (0, −1, 0): into the second face
    assert ccw @ n2 < 0
    worse = {}
    for sense in (1.0, -1.0):
        tgt = form._roundabout(form._escape_nominal(a_nom), v, A, b, sense)
        worse[sense] = float(np.clip(b - A @ tgt, 0.0, None).sum())
    assert worse[-1.0] < worse[1.0]
    assert form.escalation_sense(a_nom, v, A, b) == -1.0
    tgt = form._roundabout(form._escape_nominal(a_nom), v, A, b, -1.0)
    assert tgt @ ccw < 0  # clockwise: along +y, away from the second face
    assert form.escalation_sense(a_nom, v, A[:1], b[:1]) == 1.0  # a lone face: the tie, +1


def test_once_stuck_the_target_is_the_roundabout_not_the_weakened_push(form):
    """At rest at a face with a nominal that pulls into it and back along it (the balance that
    held an LQR at the bench of shapes_low_ceiling): below σ = 1 the push is cancelled by the
    pull; from σ = 1 the target slides along the face against it, in the sense memory[18]
    holds. a_nom is cut to a_b only once escalated (a sense is set), not while σ first rises
    (a vehicle still creeping past)."""
    x = hover(form.barrier.centers[0] + [-(form.barrier.radii[0] + 0.05), 0.0, 0.0])
    A, b, _ = form.rows(x, t=0.0)
    d = x[0:3] - form.barrier.centers[0]
    n = d / np.linalg.norm(d)
    t = np.array([-n[1], n[0], 0.0]) / math.hypot(n[0], n[1])  # e3 × n: the circulation
    a_nom = -6.0 * n - 3.0 * t  # into the sphere and back along it
    assert (A @ a_nom < b).any()
    mem = np.zeros(19)
    mem[1:4] = a_nom  # no rate limit in the way
    gains = dataclasses.replace(form.gains, realisable_weight=0.0, target_rate=0.0)
    f = BrakingFormulation(form.barrier, form.params, period=form.period, gains=gains)
    weak = f.adjust_nominal(x, a_nom, A, b, memory=mem)
    mem[17] = 0.5  # rising, not escalated: neither the roundabout nor the cut
    np.testing.assert_array_equal(f.adjust_nominal(x, a_nom, A, b, memory=mem), weak)
    mem[17] = mem[18] = 1.0
    stuck = f.adjust_nominal(x, a_nom, A, b, memory=mem)
    mem[18] = -1.0
    clockwise = f.adjust_nominal(x, a_nom, A, b, memory=mem)
    assert clockwise @ t <= -gains.escalation_slide + 1e-9  # the pull already goes that way
    mem[17] = 0.5  # falling, still escalated: the push on the cut a_nom
    cut = a_nom * (f.barrier.a_brake / np.linalg.norm(a_nom))
    np.testing.assert_allclose(
        f.adjust_nominal(x, a_nom, A, b, memory=mem), f._push(x, cut, A, b), rtol=1e-12
    )
    assert weak @ t < 0.0  # the pull wins: the vehicle would not move along the face
    assert stuck @ t == pytest.approx(gains.escalation_slide, rel=1e-9)  # k_b1 (slide − v·t)
    assert stuck @ n >= -1e-12  # the drive into the sphere is taken out


def test_a_memory_of_the_wrong_size_is_refused(form):
    """The memory a tick is given must be the formulation's (19 numbers): a shorter one (an
    earlier version's 18) is a typed error naming both sizes, not a read past its end in the
    compiled tick."""
    f = TcbfFilter(form)
    x = hover([1.5, 5.0, 2.0])
    u_nom = np.array([form.params.mass * form.params.gravity, 0.0, 0.0, 0.0])
    f.step(x, u_nom, None, None, np.zeros(19))
    with pytest.raises(ValueError, match=r"19 numbers.*got shape \(18,\)"):
        f.step(x, u_nom, None, None, np.zeros(18))
