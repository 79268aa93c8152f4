"""CBF validity check (Definition 1): LP margins against closed forms, the level-set sampler,
the paper's rows on the rotor box (violations at d ⟂ R e3, checked independently), the
acceleration rows, the falsifier and ``tcbf-drake certify``."""

import dataclasses
import itertools
import json

import numpy as np
import pytest

from tcbf_drake.certify import (
    BACKSTEP_THRUST_BOX,
    CERTIFY_FORMULATIONS,
    CertifyProblem,
    LevelSetPerturbation,
    barrier_values,
    certify,
    sample_states,
    tilt_deg,
)
from tcbf_drake.cli import main
from tcbf_drake.core.validity import JSON_INF, check_cbf_validity
from tcbf_drake.quadrotor.params import mixer_matrix

KEYS = (
    "formulation",
    "input_set",
    "scenario",
    "samples",
    "seed",
    "violations",
    "fraction",
    "joint_fraction",
    "worst",
    "histogram",
    "falsified",
)


def _strict_json(text):
    def reject(token):
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(text, parse_constant=reject)


def _const_rows(A, b):
    A, b = np.asarray(A, dtype=float), np.asarray(b, dtype=float)
    return lambda x: (A, b)


# ---------------------------------------------------------------------------------------------
# margins and joint feasibility against closed forms
# ---------------------------------------------------------------------------------------------
def test_unbounded_margins_closed_form():
    rep = check_cbf_validity(_const_rows([[1.0, 0.0], [0.0, 0.0]], [2.0, 3.0]), np.zeros((3, 1)))
    assert rep.margins.shape == (3, 2)
    assert np.all(np.isposinf(rep.margins[:, 0]))  # A_0 ≠ 0: sup over R^m is +∞
    np.testing.assert_array_equal(rep.margins[:, 1], -3.0)  # A_1 = 0: sup is −b_1
    assert rep.violations == 3 and rep.fraction == 1.0
    np.testing.assert_array_equal(rep.per_row_fraction, [0.0, 1.0])
    np.testing.assert_array_equal(rep.violations_per_state, [1, 1, 1])
    # τ = max t s.t. u1 − 2 ≥ t, −3 ≥ t  →  −3 (an upper bound in auto mode, exact with "lp")
    rep_lp = check_cbf_validity(
        _const_rows([[1.0, 0.0], [0.0, 0.0]], [2.0, 3.0]), np.zeros((3, 1)), joint="lp"
    )
    np.testing.assert_allclose(rep_lp.joint_margins, -3.0, atol=1e-9)
    assert rep_lp.joint_exact.all() and rep_lp.joint_violations == 3


def test_unbounded_joint_certificate_is_infinite():
    rep = check_cbf_validity(_const_rows(np.eye(2), [5.0, -7.0]), np.zeros((2, 4)))
    assert np.all(np.isposinf(rep.joint_margins)) and rep.joint_exact.all()
    rep_lp = check_cbf_validity(_const_rows(np.eye(2), [5.0, -7.0]), np.zeros((2, 4)), joint="lp")
    assert np.all(np.isposinf(rep_lp.joint_margins))  # the LP reaches the cap: +∞
    d = rep.to_dict(per_state=True)
    json.dumps(d, allow_nan=False)
    assert d["joint_margins"] == [JSON_INF, JSON_INF]
    assert d["worst"]["margin"] == JSON_INF


def test_box_margins_match_vertex_brute_force():
    rng = np.random.default_rng(3)
    lo, hi = np.array([-1.0, 0.0, -0.5]), np.array([2.0, 3.0, 0.5])
    G = np.vstack([np.eye(3), -np.eye(3)])
    h = np.concatenate([hi, -lo])
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))))
    S, N = 40, 4
    As = rng.standard_normal((S, N, 3))
    As[0, 1] = 0.0  # a row without input
    bs = rng.standard_normal((S, N)) * 3
    X = np.arange(S, dtype=float)[:, None]

    def rows(x):
        s = int(x[0])
        return As[s], bs[s]

    brute = (np.einsum("snm,vm->snv", As, corners)).max(axis=2) - bs
    for method in ("auto", "lp"):
        rep = check_cbf_validity(rows, X, G, h, method=method, joint="lp")
        np.testing.assert_allclose(rep.margins, brute, atol=1e-9)
        assert rep.violations == int((brute < -1e-9).sum())
    rep = check_cbf_validity(rows, X, G, h)
    assert rep.input_vertices == 8 and rep.input_set == "polytope"
    # joint margin: the LP optimum over (u, t) is at least the best vertex and at most min μ_i
    rep_lp = check_cbf_validity(rows, X, G, h, joint="lp")
    best_vertex = (np.einsum("snm,vm->snv", As, corners) - bs[:, :, None]).min(1).max(1)
    assert np.all(rep_lp.joint_margins >= best_vertex - 1e-9)
    assert np.all(rep_lp.joint_margins <= brute.min(axis=1) + 1e-9)
    assert rep.joint_violations == rep_lp.joint_violations


def test_joint_infeasible_pair():
    # u ≥ 1 and u ≤ 0 (−u ≥ 0): each row alone is satisfiable, together they are not.
    rows = _const_rows([[1.0], [-1.0]], [1.0, 0.0])
    box = (np.array([[1.0], [-1.0]]), np.array([5.0, 5.0]))  # U = [−5, 5]
    for G, h in ((None, None), box):
        rep = check_cbf_validity(rows, np.zeros((2, 1)), G, h)
        assert rep.violations == 0 and rep.fraction == 0.0
        assert rep.joint_violations == 2 and rep.joint_fraction == 1.0
        # τ = max_u min(u − 1, −u) = −1/2 at u = 1/2
        np.testing.assert_allclose(rep.joint_margins, -0.5, atol=1e-9)
        assert rep.joint_exact.all()
    np.testing.assert_allclose(rep.margins, [[4.0, 5.0], [4.0, 5.0]], atol=1e-9)
    assert rep.input_vertices == 2  # the interval's end points
    feasible = check_cbf_validity(_const_rows([[1.0], [-1.0]], [0.0, -1.0]), np.zeros((1, 1)))
    assert feasible.joint_violations == 0
    np.testing.assert_allclose(feasible.joint_margins, 0.5, atol=1e-9)


def test_histogram_and_worst_angle():
    # margin(x) = 1 − x0 on U = [−1, 1] (row u ≥ x0): violated for x0 > 1
    X = np.array([[0.0], [2.0], [3.0], [0.5]])
    rows = lambda x: (np.array([[1.0]]), np.array([x[0]]))  # noqa: E731
    G, h = np.array([[1.0], [-1.0]]), np.array([1.0, 1.0])
    rep = check_cbf_validity(rows, X, G, h, angles=np.array([5.0, 95.0, 180.0, 91.0]))
    assert rep.violations == 2 and rep.fraction == 0.5
    hist = rep.histogram
    assert len(hist.counts) == 18 and hist.edges_deg[-1] == 180.0
    assert hist.counts[0] == 1 and hist.violations[0] == 0
    assert hist.counts[9] == 2 and hist.violations[9] == 1 and hist.fraction[9] == 0.5
    assert hist.counts[17] == 1 and hist.violations[17] == 1  # 180° is in the last bin
    assert np.isnan(hist.fraction[5])
    assert rep.worst.index == 2 and rep.worst.margin == pytest.approx(-2.0)
    assert rep.worst.angle_deg == 180.0
    d = rep.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["histogram"]["fraction"][5] is None


def test_falsifier_finds_the_minimum():
    # margin(x) = 1 − b(x) with b(x) = 2 − (x0 − 0.3)²: the worst state is x0 = 0.3 (margin −1)
    rows = lambda x: (np.array([[1.0]]), np.array([2.0 - (x[0] - 0.3) ** 2]))  # noqa: E731
    G, h = np.array([[1.0], [-1.0]]), np.array([1.0, 1.0])
    X = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    rep = check_cbf_validity(
        rows, X, G, h, perturb=lambda x0, z: x0 + z, perturb_dim=2, falsify_starts=2
    )
    f = rep.falsified
    assert f.sampled_worst == pytest.approx(rep.worst.margin) == pytest.approx(-0.91)
    assert f.margin <= rep.worst.margin and f.improved and f.violated
    assert f.margin == pytest.approx(-1.0, abs=1e-6)
    assert f.state[0] == pytest.approx(0.3, abs=1e-3) and f.starts == 2
    assert 0 < f.evaluations <= 2 * 400 + 2
    none = check_cbf_validity(rows, X, G, h, perturb=None)
    assert none.falsified is None


def test_bad_input_is_named():
    rows = _const_rows([[1.0]], [0.0])
    with pytest.raises(TypeError, match="rows: expected a callable"):
        check_cbf_validity("rows", np.zeros((1, 1)))
    with pytest.raises(ValueError, match=r"states: expected an array of shape \(S, n\)"):
        check_cbf_validity(rows, np.zeros(3))
    with pytest.raises(ValueError, match="G, h: expected both"):
        check_cbf_validity(rows, np.zeros((1, 1)), G=np.eye(1))
    with pytest.raises(ValueError, match=r"angles: expected shape \(2,\) or \(2, 1\)"):
        check_cbf_validity(rows, np.zeros((2, 1)), angles=np.zeros(3))
    with pytest.raises(ValueError, match="A has 1 columns but the input set is in R\\^2"):
        check_cbf_validity(rows, np.zeros((1, 1)), np.eye(2), np.ones(2))
    with pytest.raises(ValueError, match="is empty"):
        check_cbf_validity(rows, np.zeros((1, 1)), np.array([[1.0], [-1.0]]), np.array([-1.0, 0]))
    with pytest.raises(ValueError, match=r"rows\(states\[1\]\): expected 2 rows as at the first"):
        check_cbf_validity(
            lambda x: (np.ones((1 + int(x[0]), 1)), np.zeros(1 + int(x[0]))), np.eye(2)[:, :1]
        )
    with pytest.raises(TypeError, match="perturb_dim: expected a positive integer"):
        check_cbf_validity(rows, np.zeros((1, 1)), perturb=lambda x0, z: x0)
    with pytest.raises(ValueError, match="method: expected one of"):
        check_cbf_validity(rows, np.zeros((1, 1)), method="simplex")


# ---------------------------------------------------------------------------------------------
# the level-set sampler
# ---------------------------------------------------------------------------------------------
def test_sampler_on_level_set_and_in_box(scenario, params):
    X, angles, obst = sample_states(
        scenario, params, 3000, np.random.default_rng(7), speed_max=2.5, tilt_max_deg=40.0
    )
    assert X.shape == (3000, 18) and angles.shape == (3000,) and obst.shape == (3000,)
    C, rho, k = scenario.centers, scenario.inflated_radii(params), scenario.gains.k_b1
    b1 = barrier_values(X, C, rho, k)
    drawn = b1[np.arange(len(X)), obst]
    assert np.abs(drawn).max() < 1e-9  # on b1 = 0 of its obstacle
    others = b1.copy()
    others[np.arange(len(X)), obst] = 0.0
    assert others.min() >= -1e-9  # safe_only: inside every other obstacle's safe set
    R = X[:, 6:15].reshape(-1, 3, 3)
    np.testing.assert_allclose(
        R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    assert tilt_deg(X).max() <= 40.0 + 1e-9
    assert np.linalg.norm(X[:, 3:6], axis=1).max() <= 2.5 + 1e-12
    assert np.abs(X[:, 15:18]).max() <= 2.0
    d = X[:, 0:3] - C[obst]
    cosang = np.einsum("ij,ij->i", d, X[:, [8, 11, 14]]) / np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(np.cos(np.radians(angles)), cosang, atol=1e-9)
    assert len(np.unique(obst)) == len(C)
    # hover attitude: R e3 = e3 exactly
    Xh, _, _ = sample_states(scenario, params, 200, 1, tilt_max_deg=0.0)
    np.testing.assert_array_equal(Xh[:, [8, 11, 14]], np.tile([0.0, 0.0, 1.0], (200, 1)))


def test_sampler_seeded_and_near_band(scenario, params):
    a = sample_states(scenario, params, 500, np.random.default_rng(11))
    b = sample_states(scenario, params, 500, np.random.default_rng(11))
    c = sample_states(scenario, params, 500, np.random.default_rng(12))
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a[0], c[0])
    X, _, obst = sample_states(scenario, params, 500, 4, near=0.2)
    drawn = barrier_values(X, scenario.centers, scenario.inflated_radii(params), 1.5)
    drawn = drawn[np.arange(500), obst]
    assert np.abs(drawn).max() <= 0.2 + 1e-9 and np.abs(drawn).max() > 0.1
    with pytest.raises(ValueError, match="tilt_max_deg must be in"):
        sample_states(scenario, params, 5, 0, tilt_max_deg=200.0)
    with pytest.raises(ValueError, match="n must be an integer >= 1, got 0"):
        sample_states(scenario, params, 0, 0)


def test_level_set_perturbation_stays_on_the_set(scenario, params):
    X, _, obst = sample_states(scenario, params, 50, 2, tilt_max_deg=30.0, speed_max=2.0)
    pert = LevelSetPerturbation(scenario, params, tilt_max_deg=30.0, speed_max=2.0)
    np.testing.assert_allclose(pert(X[0], np.zeros(12)), X[0], atol=1e-12)
    rng = np.random.default_rng(0)
    C, rho = scenario.centers, scenario.inflated_radii(params)
    kept = 0
    for s in range(50):
        x = pert(X[s], rng.standard_normal(12))
        if x is None:  # left another obstacle's safe set
            continue
        kept += 1
        b1 = barrier_values(x, C, rho, 1.5)[0]
        assert abs(b1[obst[s]]) < 1e-9
        R = x[6:15].reshape(3, 3)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert tilt_deg(x)[0] <= 30.0 + 1e-9 and np.linalg.norm(x[3:6]) <= 2.0 + 1e-12
    assert kept > 10


# ---------------------------------------------------------------------------------------------
# the formulations
# ---------------------------------------------------------------------------------------------
def _paper_closed_form(X, scenario, params, obst, f_values):
    """Margin of the drawn obstacle's paper row, sup over f of A_f f − b (independent of the
    package's rows): A_f = 2 d·R e3/m, b = −k_b2 b1 − 2‖v‖² − 2 k_b1 d·v + 2 g d_z."""
    m, g = params.mass, params.gravity
    k1, k2 = scenario.gains.k_b1, scenario.gains.k_b2
    c, rho = scenario.centers[obst], scenario.inflated_radii(params)[obst]
    p, v, z = X[:, 0:3], X[:, 3:6], X[:, [8, 11, 14]]
    d = p - c
    dv = np.einsum("ij,ij->i", d, v)
    b1 = 2 * dv + k1 * (np.einsum("ij,ij->i", d, d) - rho**2)
    A_f = 2 * np.einsum("ij,ij->i", d, z) / m
    b = -k2 * b1 - 2 * np.einsum("ij,ij->i", v, v) - 2 * k1 * dv + 2 * g * d[:, 2]
    return (A_f[:, None] * np.asarray(f_values)[None]).max(axis=1) - b


def test_paper_rows_on_rotor_box_fail_only_near_perpendicular(scenario, params):
    rows, G, h = CERTIFY_FORMULATIONS["paper"](scenario, params, "rotor")
    X, angles, obst = sample_states(scenario, params, 2000, np.random.default_rng(0))
    per_row = np.full((2000, len(scenario.centers)), np.nan)
    per_row[np.arange(2000), obst] = angles
    rep = check_cbf_validity(rows, X, G, h, angles=per_row, falsify=False)
    assert rep.violations > 0 and 0.02 < rep.fraction < 0.4
    drawn = rep.margins[np.arange(2000), obst]
    bad = drawn < -1e-9
    assert bad.sum() > 20
    assert angles[bad].min() >= 80.0  # never where ∠(p − c, R e3) < 80°
    assert sum(rep.histogram.violations[:8]) == 0 and sum(rep.histogram.violations[8:]) > 0
    # independent check: rotor box vertices through the mixer give the achievable f values
    corners = np.array(list(itertools.product([0.0, params.omega2_max], repeat=4)))
    f_values = (corners @ mixer_matrix(params).T)[:, 0]
    closed = _paper_closed_form(X, scenario, params, obst, f_values)
    np.testing.assert_allclose(drawn, closed, rtol=1e-9, atol=1e-9)
    s = int(np.argmin(closed))
    assert closed[s] < 0 and bad[s]
    # the LP (not the vertex enumeration) agrees at the violating states
    idx = np.flatnonzero(bad)[:10]
    rep_lp = check_cbf_validity(rows, X[idx], G, h, method="lp", falsify=False)
    np.testing.assert_allclose(rep_lp.margins[np.arange(len(idx)), obst[idx]], closed[idx])
    # joint screening is exact in its counts
    sub = check_cbf_validity(rows, X[:300], G, h, falsify=False)
    sub_lp = check_cbf_validity(rows, X[:300], G, h, falsify=False, joint="lp")
    assert sub.joint_violations == sub_lp.joint_violations
    exact = sub.joint_exact
    np.testing.assert_allclose(sub.joint_margins[exact], sub_lp.joint_margins[exact], atol=1e-7)


def test_paper_rows_at_hover_attitude(scenario, params):
    rows, G, h = CERTIFY_FORMULATIONS["paper"](scenario, params, "rotor")
    X, angles, obst = sample_states(scenario, params, 2000, 5, tilt_max_deg=0.0, pair_fraction=0)
    rep = check_cbf_validity(rows, X, G, h, falsify=False)
    bad = rep.margins[np.arange(2000), obst] < -1e-9
    assert bad.any() and angles[bad].min() >= 80.0
    # at hover ∠(p − c, e3) is the elevation of d: failures near d horizontal
    assert np.all(np.abs(angles[bad] - 90.0) < 40.0)


def test_acceleration_unbounded_has_no_single_row_violation(scenario, params):
    rows, G, h = CERTIFY_FORMULATIONS["acceleration"](scenario, params, "unbounded")
    assert G is None and h is None
    X, _, _ = sample_states(scenario, params, 1000, 9)
    rep = check_cbf_validity(rows, X, G, h, falsify=False)
    assert rep.violations == 0 and np.all(np.isposinf(rep.margins))  # L_g b1 = 2d ≠ 0
    rows_r, G_r, h_r = CERTIFY_FORMULATIONS["acceleration"](scenario, params, "rotor")
    assert (
        G_r.shape[1] == 3
        and np.isfinite(check_cbf_validity(rows_r, X[:50], G_r, h_r).margins).all()
    )
    with pytest.raises(ValueError, match="unknown input set 'box'"):
        CERTIFY_FORMULATIONS["acceleration"](scenario, params, "box")


def _backstep_barrier(scenario, params):
    from tcbf_drake.factories import make_formulation, make_transfer

    sc = dataclasses.replace(
        scenario, filter=dataclasses.replace(scenario.filter, formulation="backstep")
    )
    return make_formulation(sc, params, make_transfer(sc, params)).barrier


def test_backstep_samples_on_its_level_set_and_unbounded_has_no_violation(scenario, params):
    """The backstep problem samples extended states ``(x2, f)`` on ``b3_i = 0`` (in the safe
    set of the other obstacles, inside the box), and with unbounded inputs no row fails there
    (validity by construction); the rows are the filter's own."""
    prob = CERTIFY_FORMULATIONS["backstep"](scenario, params, "unbounded")
    assert isinstance(prob, CertifyProblem) and prob.G is None
    rng = np.random.default_rng(3)
    box = dict(speed_max=3.0, tilt_max_deg=60.0, rate_max=2.0, safe_only=True)
    X, angles, obst = prob.sample(400, rng, box)
    assert X.shape == (400, 19) and angles.shape == (400,)
    bar = _backstep_barrier(scenario, params)
    b3 = bar.b3(X)
    assert np.abs(b3[np.arange(400), obst]).max() < 1e-9
    assert b3.min() >= -1e-9
    mg = params.mass * params.gravity
    assert X[:, 18].min() >= BACKSTEP_THRUST_BOX[0] * mg and X[:, 18].max() <= 1.5 * mg
    assert tilt_deg(X[:, :18]).max() <= 60.0 + 1e-9 and np.abs(X[:, 15:18]).max() <= 2.0
    rep = check_cbf_validity(prob.rows, X, None, None, falsify=False)
    assert rep.violations == 0 and np.all(np.isposinf(rep.margins))
    A, b = prob.rows(X[0])
    A2, b2, _ = bar.filter_rows(X[0, :18], X[0, 18], 1.0 / scenario.filter.rate)
    np.testing.assert_array_equal(A, A2)
    np.testing.assert_array_equal(b, b2)
    # the falsifier's move stays on the level set and in the box
    perturb = prob.perturb(box)
    z = np.random.default_rng(4).normal(scale=0.2, size=13)
    x = perturb(X[0], z)
    assert x is not None and np.abs(bar.b3(x)).min() < 1e-9
    np.testing.assert_allclose(perturb(X[0], np.zeros(13)), X[0], atol=1e-9)


def test_backstep_rotor_box_is_reported(scenario):
    report, doc = certify(scenario, "backstep", samples=300, seed=2, falsify_starts=2)
    assert doc["formulation"] == "backstep" and doc["input_set"] == "rotor"
    assert len(doc["worst"]["state"]) == 19 and "b3" in doc["worst"] and "f" in doc["worst"]
    assert doc["thrust_box_N"][0] < doc["thrust_box_N"][1] and doc["mu"] > 0
    assert np.isfinite(report.margins).all()  # a bounded input set: finite margins
    if report.falsified is not None:  # on the level set of some obstacle, safe for the others
        b3 = _backstep_barrier(scenario, scenario.vehicle_params()).b3(
            np.array(report.falsified.state)
        )
        assert np.abs(b3).min() < 1e-9 and b3.min() >= -1e-9
        assert doc["falsified"]["margin"] <= doc["worst"]["margin"]


def test_certify_falsifier_not_above_sampled_worst(scenario):
    report, doc = certify(scenario, "paper", samples=400, seed=1, falsify_starts=2)
    f = report.falsified
    assert f is not None and f.margin <= report.worst.margin + 1e-12
    assert f.sampled_worst == report.worst.margin
    assert doc["falsified"]["margin"] == pytest.approx(f.margin)
    # the falsified state is on the sampled set: some b1_j = 0, tilt and speed in the box
    x = np.array(f.state)
    params = scenario.vehicle_params()
    b1 = barrier_values(x, scenario.centers, scenario.inflated_radii(params), 1.5)[0]
    assert np.abs(b1).min() < 1e-9 and b1.min() >= -1e-9
    assert tilt_deg(x)[0] <= 60.0 + 1e-9 and np.linalg.norm(x[3:6]) <= 3.0 + 1e-12


# ---------------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------------
def _run(capsys, *argv):
    code = main(["certify", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_json_paper_fails(capsys):
    code, out, err = _run(
        capsys, "--scenario", "forest_demo", "--formulation", "paper", "--samples", "400", "--json"
    )
    assert code == 1, err
    doc = _strict_json(out)
    for key in KEYS:
        assert key in doc, key
    assert doc["formulation"] == "paper" and doc["input_set"] == "rotor"
    assert doc["samples"] == 400 and doc["seed"] == 0 and doc["violations"] > 0
    assert 0 < doc["fraction"] <= doc["joint_fraction"] <= 1
    assert len(doc["histogram"]["counts"]) == 18
    assert doc["worst"]["margin"] < 0 and len(doc["worst"]["state"]) == 18


def test_cli_acceleration_unbounded_passes(capsys):
    code, out, err = _run(
        capsys,
        "--formulation",
        "acceleration",
        "--input-set",
        "unbounded",
        "--samples",
        "300",
        "--json",
    )
    assert code == 0, err
    doc = _strict_json(out)
    assert doc["violations"] == 0 and doc["input_set"] == "unbounded"


def test_cli_human_report(capsys):
    code, out, _ = _run(capsys, "--formulation", "paper", "--samples", "300", "--tilt-max", "0")
    assert code in (0, 1)
    assert "Definition 1 fails at" in out and "falsifier" in out and "[   80,    90)" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (("--formulation", "backsteps"), "unknown formulation 'backsteps'"),
        (("--formulation", "paper", "--samples", "0"), "samples must be an integer >= 1"),
        (("--formulation", "paper", "--input-set", "box"), "unknown input set 'box'"),
        (("--formulation", "paper", "--scenario", "no_such_world"), "scenario file not found"),
        (("--formulation", "paper", "--tilt-max", "-1"), "tilt_max_deg must be in"),
    ],
)
def test_cli_bad_input_exits_2(capsys, argv, message):
    code, out, err = _run(capsys, *argv)
    assert code == 2 and out == ""
    assert message in err and len(err.strip().splitlines()) == 1
