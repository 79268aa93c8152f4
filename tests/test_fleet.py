"""Fleets (tcbf_drake.fleet): the reciprocal pair barrier against finite differences and its
split identity, the fleet scenarios' validation, K = 1 against the single-vehicle flight, and
fleets flown through each other and through a pillar."""

import dataclasses

import numpy as np
import pytest

from tcbf_drake.core.braking import ReciprocalPairs, speed_limit_rows
from tcbf_drake.fleet import MakeFleetDiagram, fly_fleet, simulate_fleet
from tcbf_drake.scenario import (
    FleetSection,
    FleetVehicle,
    ScenarioError,
    load_scenario,
    validate_scenario,
)
from tcbf_drake.simulate import fly

PAIRS = dict(a_brake=3.0, k=2.0, sigma=0.2, reaction=0.1)


def _states(rng, n):
    """Random pair states: positions 0.7–3 m apart, velocities up to 2 m/s each."""
    out = []
    while len(out) < n:
        p, pj = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
        if 0.7 < np.linalg.norm(p - pj) < 3.0:
            out.append((p, rng.uniform(-2, 2, 3), pj, rng.uniform(-2, 2, 3)))
    return out


def test_pair_barrier_is_symmetric_and_its_derivative_matches_finite_differences():
    pairs = ReciprocalPairs(1, 0.6, **PAIRS)
    rng = np.random.default_rng(0)
    for p, v, pj, vj in _states(rng, 50):
        a, aj = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        b = pairs.value(p, v, pj[None], vj[None])[0]
        assert b == pytest.approx(pairs.value(pj, vj, p[None], v[None])[0], abs=1e-12)
        h = 1e-6

        def at(s, p=p, v=v, a=a, pj=pj, vj=vj, aj=aj):
            return pairs.value(
                p + s * v + 0.5 * s * s * a, v + s * a,
                (pj + s * vj + 0.5 * s * s * aj)[None], (vj + s * aj)[None],
            )[0]  # fmt: skip

        fd = (at(h) - at(-h)) / (2 * h)
        assert pairs.time_derivative(p, v, a, pj[None], vj[None], aj[None])[0] == pytest.approx(
            fd, rel=1e-5, abs=1e-6
        )


def test_the_two_halves_add_up_to_the_pair_condition():
    """Each vehicle meeting its row with equality gives ḃ = −k b (ε = 0): the split is
    exactly half and half (a full-responsibility row would not add up)."""
    pairs = ReciprocalPairs(1, 0.6, **PAIRS)
    rng = np.random.default_rng(1)
    for p, v, pj, vj in _states(rng, 50):
        Ai, bi, b1 = pairs.rows(p, v, pj[None], vj[None])
        Aj, bj, _ = pairs.rows(pj, vj, p[None], v[None])
        # the least-norm accelerations meeting each row with equality
        ai = Ai[0] * bi[0] / (Ai[0] @ Ai[0])
        aj = Aj[0] * bj[0] / (Aj[0] @ Aj[0])
        bdot = pairs.time_derivative(p, v, ai, pj[None], vj[None], aj[None])[0]
        assert bdot == pytest.approx(-PAIRS["k"] * b1[0], rel=1e-9, abs=1e-9)


def test_each_row_is_met_by_the_vehicles_own_braking_on_the_safe_set():
    eps = 1.0
    pairs = ReciprocalPairs(1, 0.6, epsilon=eps, **PAIRS)
    rng = np.random.default_rng(2)
    met = 0
    for p, v, pj, vj in _states(rng, 400):
        A, b, b1 = pairs.rows(p, v, pj[None], vj[None])
        if b1[0] < 0:
            continue
        n = (p - pj) / np.linalg.norm(p - pj)
        assert A[0] @ ((PAIRS["a_brake"] + eps) * n) >= b[0] - 1e-9
        met += 1
    assert met > 50


def test_the_speed_limit_row_is_a_cbf_met_by_braking_along_the_velocity():
    rng = np.random.default_rng(3)
    for _ in range(100):
        v, a = rng.uniform(-3, 3, 3), rng.uniform(-5, 5, 3)
        A, b, b1 = speed_limit_rows(v, 2.5, a_brake=3.0, k=2.0, epsilon=1.0)
        assert b1[0] == pytest.approx((2.5**2 - v @ v) / 6.0)
        h = 1e-6  # ḃ_v along v̇ = a, by central differences, against the row's coefficient
        fd = (
            speed_limit_rows(v + h * a, 2.5, a_brake=3.0, k=2.0)[2][0]
            - speed_limit_rows(v - h * a, 2.5, a_brake=3.0, k=2.0)[2][0]
        ) / (2 * h)
        assert 3.0 * fd == pytest.approx(A[0] @ a, rel=1e-6, abs=1e-6)
        if b1[0] >= 0 and v @ v > 0:
            assert A[0] @ (-4.0 * v / np.linalg.norm(v)) >= b[0] - 1e-9


def test_pairs_reject_bad_arguments():
    with pytest.raises(ValueError, match="separation"):
        ReciprocalPairs(1, 0.0, **PAIRS)
    with pytest.raises(ValueError, match="count"):
        ReciprocalPairs(-1, 0.6, **PAIRS)


def _fleet(K=4, **kw):
    s = load_scenario("head_on")
    s = dataclasses.replace(s, obstacles=[], duration=kw.pop("duration", 12.0))
    s.bounds.lower, s.bounds.upper = [0.0, 0.0, 0.0], [12.0, 12.0, 4.0]
    s.fleet = FleetSection(count=K, radius=kw.pop("radius", 4.0), center=[6.0, 6.0, 2.0], **kw)
    return validate_scenario(s)


def test_generated_fleets_and_their_endpoints():
    s = _fleet(4)
    starts, goals = s.fleet_endpoints()
    assert s.fleet_size == 4 and starts.shape == (4, 3)
    np.testing.assert_allclose(starts + goals - [12.0, 12.0, 4.0], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(starts - [6, 6, 2], axis=1), 4.0)
    assert s.start == starts[0].tolist() and s.vehicle_scenario(2).start == starts[2].tolist()
    g = _fleet(5, pattern="grid_swap", spacing=1.0)
    starts, goals = g.fleet_endpoints()
    assert len(starts) == 5
    np.testing.assert_allclose(starts + goals - [12.0, 12.0, 4.0], 0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(pattern="spiral"), "fleet.pattern"),
        (dict(count=0), "fleet.count"),
        (dict(count=300), "fleet.count"),
        (dict(radius=-1.0), "fleet.radius"),
        (dict(radius=20.0), "outside the bounds"),
        (dict(count=64, radius=2.0), "pair separation"),
    ],
)
def test_bad_fleets_are_refused_naming_the_field(change, message):
    with pytest.raises(ScenarioError, match=message):
        _fleet(change.pop("count", 4), **change)


def test_a_fleet_needs_the_braking_formulation_and_one_of_fleet_or_vehicles():
    s = _fleet(4)
    s.filter.formulation = "acceleration"
    with pytest.raises(ScenarioError, match="braking formulation only"):
        validate_scenario(s)
    s = _fleet(4)
    s.vehicles = [FleetVehicle(start=[1, 1, 1], goal=[2, 2, 1])]
    with pytest.raises(ScenarioError, match="not both"):
        validate_scenario(s)


def test_a_listed_vehicle_inside_an_obstacle_is_named():
    s = load_scenario("crossing_4")
    s.vehicles[2].start = [6.0, 6.0, 1.5]  # inside the pillar
    with pytest.raises(ScenarioError, match="vehicle 2: start"):
        validate_scenario(s)


def test_fly_refuses_a_fleet_and_the_fleet_diagram_refuses_one_controller_for_all():
    s = _fleet(4)
    with pytest.raises(ValueError, match="fly_fleet"):
        fly(s)
    from tcbf_drake.nominal.se3 import SE3Controller

    with pytest.raises(TypeError, match="one controller per vehicle"):
        MakeFleetDiagram(s, controller=SE3Controller(s.vehicle_params()))


def test_each_filter_sees_the_fleet_and_skips_itself():
    fd = MakeFleetDiagram(_fleet(3))
    for k, nav in enumerate(fd.vehicles):
        form = nav.filter.formulation
        assert form.fleet_index == k and form.num_x2 == 18 + 6 * 3
        assert form.num_rows == form.barrier.num_rows + 2 + 1  # the pairs, the speed limit
        assert nav.diagram.HasInputPort("fleet")
        x2 = np.zeros(form.num_x2)
        x2[:18] = nav.initial_state()
        x2[18:] = np.concatenate([np.r_[v.initial_state()[0:3], 0, 0, 0] for v in fd.vehicles])
        A, b, b1 = form.rows(x2, t=0.0)
        starts = np.array([v.scenario.start for v in fd.vehicles])
        others = np.delete(starts, k, axis=0)
        np.testing.assert_allclose(
            b1[form.barrier.num_rows : -1],
            np.linalg.norm(others - starts[k], axis=1) - 0.6 - 0.1 * 0.2 / 2 - 0.2**2 / 48,
            atol=1e-3,
        )


@pytest.mark.slow
def test_a_fleet_of_one_is_the_single_vehicle_flight():
    s = load_scenario("head_on")
    single = fly(s, duration=2.0, reuse=False)
    fd = MakeFleetDiagram(s)
    fleet = simulate_fleet(fd, 2.0)
    np.testing.assert_array_equal(fleet.vehicles[0].logs.state, single.logs.state)
    np.testing.assert_array_equal(fleet.vehicles[0].logs.u_applied, single.logs.u_applied)


@pytest.mark.slow
def test_a_crossing_fleet_is_safe_and_arrives_where_the_nominal_collides():
    s = load_scenario("crossing_4")
    nominal = fly_fleet(s, use_filter=False)
    assert nominal.metrics.vehicle_collisions > 0 and nominal.metrics.obstacle_collisions > 0
    filtered = fly_fleet(s)
    m = filtered.metrics
    assert m.safe and m.vehicle_collisions == 0 and m.obstacle_collisions == 0
    assert m.min_pair_clearance_inflated >= -1e-3
    assert m.qp_failures == 0 and m.slack_ticks == 0
    assert m.goals_reached == 4


@pytest.mark.slow
def test_an_antipodal_swap_passes_the_centre():
    """Four vehicles aimed at one point: without the pairs' roundabout they stop in a ring
    around it (measured); with it every one arrives."""
    m = fly_fleet(_fleet(4)).metrics
    assert m.vehicle_collisions == 0 and m.unsafe == 0
    assert m.min_pair_clearance_inflated >= -1e-3
    assert m.goals_reached == 4 and m.qp_failures == 0


def test_the_roundabout_push_cancels_the_opposing_drive_once_for_all_rows():
    """Three violated pair rows with nearby normals and a nominal that pulls against the
    circulation and into the neighbours: the target's speed-up along the circulation is
    k_b1 slide (not three times the cancelled drive), and its drive into them is taken out."""
    from tcbf_drake.safety.formulations import circulation_push

    normals = np.array([[-1.0, 0.0, 0.0], [-0.9, 0.3, 0.0], [-0.9, -0.3, 0.0]])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    corrections = np.array([4.0, 3.0, 3.0])
    a_nom = np.array([2.0, 3.0, 0.0])  # into the rows (+x) and along +y; e3 × n is −y here
    push = circulation_push(a_nom, np.zeros(3), 1.0, 0.5, normals, corrections, slide=0.5)
    t = -np.array([0.0, 1.0, 0.0])
    assert (a_nom + push) @ t == pytest.approx(0.5)
    assert (a_nom + push) @ np.array([1.0, 0.0, 0.0]) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(push, [-2.0, -3.5, 0.0], atol=1e-12)
    # circulating fast enough that the drive a_nom + k_b1 v points along t: no tangential push
    push = circulation_push(a_nom, 4.0 * t, 1.0, 0.5, normals, corrections, slide=0.5)
    np.testing.assert_allclose(push, [-2.0, 0.0, 0.0], atol=1e-12)


def test_tcbf_drake_fly_flies_a_fleet_scenario(tmp_path, capsys):
    import json

    from tcbf_drake.cli import main

    out = tmp_path / "c4"
    code = main(["fly", "--scenario", "crossing_4", "--no-filter", "--duration", "1.5",
                 "--out", str(out)])  # fmt: skip
    assert code == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["vehicles"] == 4 and len(doc["nominal"]["vehicles"]) == 4
    assert doc["nominal"]["fleet"]["vehicles"] == 4
    html = (out / "replay.html").read_text()
    assert "tcbf-legend" in html and "fleet crossing_4 (4 vehicles)" in html
    printed = capsys.readouterr().out
    assert "fleet of 4" in printed and "min_separation [m]" in printed
    assert main(["fly", "--scenario", "crossing_4", "--serve", "--out", str(tmp_path / "s")]) == 2


def test_certify_of_a_fleet_with_another_formulation_is_one_line(capsys):
    from tcbf_drake.cli import main

    assert main(["certify", "--scenario", "antipodal_8", "--formulation", "paper"]) == 2
    err = capsys.readouterr().err
    assert "is a fleet of 8 vehicles" in err and "braking" in err and "Traceback" not in err


def test_certify_covers_a_pair_of_vehicles():
    """``certify`` on a fleet samples one vehicle's 30-state filter input, half of it on the
    pair's zero level set: no row fails, and every pair sample is on ``b_ij = 0`` with the
    fleet block holding the vehicle's own (p, v)."""
    from tcbf_drake import certify as C

    s = load_scenario("crossing_4")
    report, doc = C.certify(s, "braking", samples=400, falsify_starts=2, falsify_evals=100)
    assert not report.violated and doc["violations"] == 0
    pair = doc["pair"]
    problem = C.braking_fleet_rows(s, s.vehicle_params(), "rotor")
    X, _, rows = problem.sample(
        400,
        np.random.default_rng(1),
        {"speed_max": 3.0, "tilt_max_deg": 60.0, "rate_max": 2.0, "safe_only": True},
    )
    on_pair = rows == pair["row"]
    assert 150 <= on_pair.sum() <= 250
    from tcbf_drake.core.braking import ReciprocalPairs

    rp = ReciprocalPairs(1, pair["separation"], a_brake=pair["a_pair"] / 2,
                         k=s.filter.braking.k_brake, sigma=s.filter.braking.speed_smoothing,
                         reaction=s.filter.braking.reaction_time)  # fmt: skip
    for x in X[on_pair]:
        assert abs(rp.value(x[0:3], x[3:6], x[24:27], x[27:30])[0]) < 1e-9
    np.testing.assert_array_equal(X[:, 18:24], X[:, 0:6])


def test_certify_tells_the_reciprocal_split_from_a_vehicle_taking_the_whole_condition(
    monkeypatch,
):
    """The check can fail: with a thrust-vector set just wider than the braking ball (tilt
    27°: inscribed radius 4.18 m/s² against a_b + ε = 4), the half rows (R2) certify, and a
    pair row that asks one vehicle for the pair's whole condition does not (closing fast)."""
    from tcbf_drake import certify as C
    from tcbf_drake.core.braking import ReciprocalPairs

    s = load_scenario("crossing_4")
    s.filter.max_tilt_deg = 27.0
    _, doc = C.certify(s, "braking", samples=1000, falsify_starts=0)
    assert doc["violations"] == 0 and 4.0 < doc["inscribed_radius"] < 4.3
    half = ReciprocalPairs.rows

    def whole(self, p, v, P, V):
        A, b, b1 = half(self, p, v, P, V)
        G = self._smooth(self.geometry(p, v, P, V)[2])[1]
        return A, 2.0 * (b - G * self.epsilon) + G * self.epsilon, b1

    monkeypatch.setattr(ReciprocalPairs, "rows", whole)
    report, doc = C.certify(s, "braking", samples=1000, falsify_starts=0)
    assert report.violated and doc["violations"] > 0


def test_a_listed_vehicle_may_name_its_own_controller():
    s = load_scenario("crossing_4")
    s.vehicles[1].controller = "lqr"
    fd = MakeFleetDiagram(validate_scenario(s))
    names = [type(nav.controller).__name__ for nav in fd.vehicles]
    assert names == ["SE3Controller", "LqrController", "SE3Controller", "SE3Controller"]
    s.vehicles[2].controller = "no_such_controller"
    with pytest.raises(ValueError, match=r"vehicles\[2\].controller: unknown controller"):
        MakeFleetDiagram(validate_scenario(s))
    s.vehicles[2].controller = "bad name!"
    with pytest.raises(ScenarioError, match=r"vehicles\[2\].controller: must be a registered"):
        validate_scenario(s)


def test_tcbf_drake_fly_refuses_a_fleet_with_an_unknown_controller_in_one_line(tmp_path, capsys):
    from tcbf_drake import cli

    path = tmp_path / "mixed.yaml"
    src = load_scenario("crossing_4")
    lines = [
        "name: mixed",
        "bounds: {lower: [0, 0, 0], upper: [12, 12, 4]}",
        "vehicles:",
        *(
            f"  - {{start: {v.start}, goal: {v.goal}"
            + (", controller: nope" if k == 3 else "")
            + "}"
            for k, v in enumerate(src.vehicles)
        ),
        "obstacles: []",
        "planner: {algorithm: straight}",
        "duration: 1.0",
    ]
    path.write_text("\n".join(lines) + "\n")
    code = cli.main(["fly", "--scenario", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    assert "vehicles[3].controller: unknown controller 'nope'" in err
    assert "Traceback" not in err


@pytest.mark.slow
def test_a_fleet_of_mixed_controllers_is_safe_and_arrives(monkeypatch):
    """crossing_4 with the SE(3), the LQR and a cascaded PD that has no a_nom (written in the
    test suite, registered here): the filters keep every vehicle apart and off the pillar,
    whatever controller each one flies."""
    from pd_controller import CascadedPd

    from tcbf_drake.builder import CONTROLLERS

    monkeypatch.setitem(CONTROLLERS, "pd_test", lambda params, scenario: CascadedPd(params))
    s = load_scenario("crossing_4")
    for v, name in zip(s.vehicles, ("se3", "lqr", "pd_test", "lqr"), strict=True):
        v.controller = name
    fd = MakeFleetDiagram(validate_scenario(s))
    names = [type(nav.controller).__name__ for nav in fd.vehicles]
    assert names == ["SE3Controller", "LqrController", "CascadedPd", "LqrController"]
    m = simulate_fleet(fd, s.duration).metrics
    assert m.safe and m.vehicle_collisions == 0 and m.obstacle_collisions == 0
    assert m.min_pair_clearance_inflated >= -1e-3
    assert m.qp_failures == 0 and m.slack_ticks == 0
    assert m.goals_reached == 4


def test_the_roundabout_widens_a_ring_up_to_the_release_speed():
    """The release term drives the speed along the horizontal mean normal (away from the
    neighbours) up to ``release``: ``k_b1 (release − v·n̄_h) n̄_h`` on top of the roundabout,
    nothing once the vehicle moves away that fast, nothing with ``release = 0``."""
    from tcbf_drake.safety.formulations import circulation_push

    normals = np.array([[0.8, 0.6, 0.0], [0.6, 0.8, 0.0], [0.7, 0.7, 0.14]])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    corrections = np.array([1.0, 2.0, 0.5])
    nbar = (corrections[:, None] * normals).sum(0)
    nbar /= np.linalg.norm(nbar)
    nh = np.array([nbar[0], nbar[1], 0.0]) / np.hypot(nbar[0], nbar[1])
    a_nom = np.array([-3.0, -2.0, 0.0])
    for v, k_b1 in ((np.zeros(3), 1.0), (0.2 * nh, 2.0)):
        base = circulation_push(a_nom, v, k_b1, 1.0, normals, corrections, 0.5)
        wide = circulation_push(a_nom, v, k_b1, 1.0, normals, corrections, 0.5, release=0.6)
        np.testing.assert_allclose(wide - base, k_b1 * (0.6 - v @ nh) * nh, atol=1e-12)
    v = 0.7 * nh  # already moving away faster than the release speed
    np.testing.assert_array_equal(
        circulation_push(a_nom, v, 1.0, 1.0, normals, corrections, 0.5, release=0.6),
        circulation_push(a_nom, v, 1.0, 1.0, normals, corrections, 0.5),
    )


@pytest.mark.skipif(not __import__("tcbf_drake").kernels.ENABLED, reason="kernels disabled")
@pytest.mark.parametrize("index", [0, 2])
def test_the_compiled_tick_of_a_fleet_vehicle_equals_the_reference_tick(index):
    """A fleet vehicle's filter runs the compiled braking tick with its pair rows, the speed
    limit and the roundabout (braking_tick.pair_rows, pair_push): against the general Python
    path (``fast_paths=False``) on random ticks among three partners closing in, the same
    input and telemetry to 1e-6; the kernel takes most of them."""
    import math

    from tcbf_drake.factories import make_braking
    from tcbf_drake.safety.filter import FilterConfig, TcbfFilter

    rng = np.random.default_rng(11 + index)
    s = validate_scenario(load_scenario("crossing_4"))
    s.filter.braking.pair_release_speed = 0.6  # the release branch of the push too
    sc = s.vehicle_scenario(index)
    params = sc.vehicle_params()
    form = make_braking(sc, params)
    assert form.fleet_index == index and form.pairs.count == 3
    fused = TcbfFilter(form)
    ref = TcbfFilter(form, config=FilterConfig(fast_paths=False))
    assert fused._fused is not None and ref._fused is None
    m, g = params.mass, params.gravity
    taken = pushed = 0
    for _ in range(300):
        x = np.zeros(18 + 6 * 4)
        x[0:3] = rng.uniform([3.0, 3.0, 1.0], [7.0, 7.0, 2.0])
        x[3:6] = rng.normal(0, 1.2, 3)
        ax = rng.normal(0, 0.3, 3)
        th = np.linalg.norm(ax)
        K = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]]) / th
        x[6:15] = (np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K).reshape(9)
        x[15:18] = rng.normal(0, 1.0, 3)
        for j in range(4):  # the partners within a metre or two, this vehicle in its slot
            o = 18 + 6 * j
            if j == index:
                x[o : o + 6] = x[0:6]
            else:
                x[o : o + 3] = x[0:3] + rng.normal(0, 1.0, 3)
                x[o + 3 : o + 6] = rng.normal(0, 1.2, 3)
        u_nom = np.concatenate([[m * g * rng.uniform(0.7, 1.5)], rng.normal(0, 0.05, 3)])
        a = rng.normal(0, 2, 3) if rng.random() < 0.5 else None
        mem = np.concatenate([[rng.choice([0.0, 0.5, 1.0])], rng.normal(0, 1, 6),
                              x[3:6] - 0.002 * rng.normal(0, 3, 3), x[[8, 11, 14]],
                              [m * g], np.zeros(3), [rng.choice([0.0, 0.5, 1.5])],
                              [rng.choice([0.0, 1.0, -1.0])]])  # fmt: skip
        u1, t1 = fused.step(x, u_nom, a, None, mem)
        u2, t2 = ref.step(x, u_nom, a, None, mem)
        np.testing.assert_allclose(u1, u2, atol=1e-6, rtol=1e-6)
        np.testing.assert_allclose(t1, t2, atol=1e-6, rtol=1e-6)
        taken += fused._run_fused(x, u_nom, a, mem) is not None
        A, b, _ = form.rows(x)
        target = a if a is not None else form.nominal(x, u_nom)
        pushed += bool(np.any(A[-4:-1] @ target < b[-4:-1]))  # a pair row the nominal breaks
    assert taken > 200 and pushed > 50


def test_a_vehicle_held_by_another_is_not_stuck_on_an_obstacle():
    """The escalation of the deadlock breaking counts a tick as stuck when ``a_nom`` drives
    into an obstacle and the vehicle makes no progress; when ``a_nom`` drives into another
    vehicle too, the jam is the pairs' (their roundabout), and σ falls instead of rising
    (measured: with the spheres in the middle of an antipodal swap, counting such ticks cost
    arrivals, 2 of 4 SE(3) vehicles instead of 3 and 7 of 8 LQR vehicles instead of 8). The
    compiled and the reference tick agree."""
    from tcbf_drake.factories import make_braking
    from tcbf_drake.safety.filter import FilterConfig, TcbfFilter

    s = validate_scenario(load_scenario("crossing_4"))
    sc = s.vehicle_scenario(0)
    params = sc.vehicle_params()
    form = make_braking(sc, params)
    fused, ref = TcbfFilter(form), TcbfFilter(form, config=FilterConfig(fast_paths=False))
    step = form.period / form.gains.escalation_time
    m, g = params.mass, params.gravity
    a_nom = np.array([3.0, 3.0, 0.0])  # toward the pillar at (6, 6)
    n = form.barrier.num_rows
    for near, expected in ((False, 0.5 + step), (True, 0.5 - step)):
        x = np.zeros(18 + 6 * 4)
        x[0:3] = [5.434, 5.434, 1.5]  # at rest, 0.8 m from the pillar's axis
        x[6:15] = np.eye(3).reshape(9)
        far = [[1.0, 1.0, 1.5], [11.0, 1.0, 1.5], [11.0, 11.0, 1.5]]
        beside = [5.434 + 0.72, 5.434 - 0.21, 1.5]  # 0.75 m away, ahead along a_nom
        others = [beside] + far[1:] if near else far
        x[18:21] = x[0:3]
        for j, q in enumerate(others):
            x[24 + 6 * j : 27 + 6 * j] = q
        A, b, _ = form.rows(x)
        assert np.any(A[:n] @ a_nom < b[:n])  # into the pillar
        assert np.any(A[n : n + 3] @ a_nom < b[n : n + 3]) == near  # into the partner
        mem = np.array(form.initial_memory, dtype=float)
        mem[7:10], mem[10:13], mem[13] = x[3:6], x[[8, 11, 14]], m * g
        mem[17] = 0.5
        u_nom = np.array([m * g, 0.0, 0.0, 0.0])
        for filt in (fused, ref):
            _, tel = filt.step(x, u_nom, a_nom, None, mem)
            assert tel[-2] == pytest.approx(expected), (near, filt is fused)
