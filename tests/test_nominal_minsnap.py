"""Tests of ``tcbf_drake.nominal.minsnap`` (Sec. 4.3): the single-segment closed form, continuity
and boundary conditions, waypoint interpolation, optimality against an independently built
constraint null space and an independent reduced-KKT solve, time allocation against the
speed/acceleration limits, and bad inputs.

Independent references: the constraint matrix, the snap Gram matrix and the reduced QP are
rebuilt here in numpy/scipy from the problem's definition, in the *absolute-time* monomial
basis ``p_k(t) = Σ_j a_kj (t − t_k)^j`` (the package works in normalized time)."""

from math import factorial

import numpy as np
import pytest
import scipy.linalg
from pydrake.polynomial import Polynomial
from pydrake.trajectories import PiecewisePolynomial

from tcbf_drake.nominal.minsnap import (
    MinimumSnapConfig,
    allocate_times,
    minimum_snap,
    snap_cost,
)

NC = 8  # degree 7
METHODS = ["kkt", "mathematical_program"]

WAYPOINTS_5 = np.array(
    [[0.0, 0.0, 1.0], [2.0, 1.0, 1.5], [4.0, -1.0, 2.0], [6.0, 0.0, 1.5], [8.0, 1.0, 1.0]]
)
DURATIONS_4 = np.array([1.5, 2.0, 1.2, 2.5])


def random_waypoints(n, seed):
    rng = np.random.default_rng(seed)
    steps = rng.uniform(-1.0, 1.0, size=(n - 1, 3)) + np.array([1.0, 0.0, 0.0])
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])


# -- independent helpers (absolute-time basis) --------------------------------------------


def coefficients(traj):
    """(M, d, 8) monomial coefficients in local time t − t_k, read from Drake's polynomials."""
    M, d = traj.get_number_of_segments(), traj.rows()
    a = np.zeros((M, d, NC))
    for k in range(M):
        for i in range(d):
            c = traj.getPolynomial(k, i, 0).GetCoefficients()
            a[k, i, : len(c)] = c
    return a


def to_traj(a, T, t0=0.0):
    breaks = np.concatenate([[t0], t0 + np.cumsum(T)])
    polys = [np.array([[Polynomial(a[k, i])] for i in range(a.shape[1])]) for k in range(len(T))]
    return PiecewisePolynomial(polys, breaks.tolist())


def drow(n, s):
    """Row r with r @ a = dⁿ/dsⁿ Σ a_j s^j."""
    r = np.zeros(NC)
    for j in range(n, NC):
        r[j] = factorial(j) / factorial(j - n) * s ** (j - n)
    return r


def constraints(w, T):
    """A a = b per axis (unknowns stacked per segment), from the problem's definition."""
    M = len(T)
    rows, rhs = [], []

    def blk(k, r):
        out = np.zeros(M * NC)
        out[k * NC : (k + 1) * NC] = r
        return out

    for k in range(M):  # interpolation
        rows += [blk(k, drow(0, 0.0)), blk(k, drow(0, T[k]))]
        rhs += [w[k], w[k + 1]]
    for k in range(M - 1):  # continuity of derivatives 1..4
        for n in range(1, 5):
            rows.append(blk(k, drow(n, T[k])) - blk(k + 1, drow(n, 0.0)))
            rhs.append(0.0)
    for n in range(1, 4):  # rest to rest
        rows += [blk(0, drow(n, 0.0)), blk(M - 1, drow(n, T[-1]))]
        rhs += [0.0, 0.0]
    return np.array(rows), np.array(rhs)


def gram(T):
    """∫₀ᵀ (d⁴/ds⁴ Σ a_j s^j)² ds = aᵀ G a, exact."""
    G = np.zeros((NC, NC))
    for i in range(4, NC):
        for j in range(4, NC):
            ci, cj = factorial(i) / factorial(i - 4), factorial(j) / factorial(j - 4)
            p = i + j - 7
            G[i, j] = ci * cj * T**p / p
    return G


def block_gram(T):
    return scipy.linalg.block_diag(*[gram(Tk) for Tk in T])


def independent_minimum_snap(w, T):
    """Reduced KKT: a = a_p + N z, z = argmin (a_p + N z)ᵀ H (a_p + N z). Returns (M, d, 8)."""
    M, d = len(T), w.shape[1]
    H = block_gram(T)
    out = np.zeros((M, d, NC))
    for i in range(d):
        A, b = constraints(w[:, i], T)
        a_p = np.linalg.lstsq(A, b, rcond=None)[0]
        N = scipy.linalg.null_space(A)
        z = np.linalg.solve(N.T @ H @ N, -N.T @ H @ a_p)
        out[:, i, :] = (a_p + N @ z).reshape(M, NC)
    return out


def segment_jumps(traj, n):
    """max over interior breaks of |p⁽ⁿ⁾(t_k⁻) − p⁽ⁿ⁾(t_k⁺)| and the scale max |p⁽ⁿ⁾| there."""
    a = coefficients(traj)
    T = np.diff(traj.get_segment_times())
    jump, scale = 0.0, 0.0
    for k in range(len(T) - 1):
        left = a[k] @ drow(n, T[k])
        right = a[k + 1] @ drow(n, 0.0)
        jump = max(jump, float(np.max(np.abs(left - right))))
        scale = max(scale, float(np.max(np.abs(left))), float(np.max(np.abs(right))))
    return jump, scale


# -- the closed form ------------------------------------------------------------------------


@pytest.mark.parametrize("T", [0.7, 2.0, 5.3])
def test_single_segment_is_the_septic_rest_to_rest_polynomial(T):
    p0, p1 = np.array([0.3, -1.0, 2.0]), np.array([2.5, 1.5, 0.5])
    traj = minimum_snap(np.array([p0, p1]), durations=[T], t0=1.0)
    assert traj.get_number_of_segments() == 1
    assert traj.start_time() == pytest.approx(1.0) and traj.end_time() == pytest.approx(1.0 + T)
    for tau in np.linspace(0.0, 1.0, 41):
        s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
        np.testing.assert_allclose(
            traj.value(1.0 + tau * T).ravel(), p0 + (p1 - p0) * s, rtol=0, atol=1e-9
        )
    # and its velocity, by the derivative of the closed form
    for tau in np.linspace(0.0, 1.0, 11):
        ds = (140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6) / T
        np.testing.assert_allclose(
            traj.derivative(1).value(1.0 + tau * T).ravel(), (p1 - p0) * ds, rtol=0, atol=1e-9
        )


# -- constraints ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "waypoints, durations",
    [
        (WAYPOINTS_5, DURATIONS_4),
        (WAYPOINTS_5, None),
        (random_waypoints(20, seed=3), None),
    ],
    ids=["5-fixed", "5-allocated", "20-allocated"],
)
def test_continuity_boundary_and_interpolation(waypoints, durations):
    traj = minimum_snap(waypoints, durations=durations, t0=0.5)
    breaks = np.asarray(traj.get_segment_times())
    assert len(breaks) == len(waypoints)
    assert traj.rows() == 3 and traj.cols() == 1
    # waypoint interpolation at every break (left and right limits, from the coefficients)
    a = coefficients(traj)
    T = np.diff(breaks)
    for k in range(len(T)):
        np.testing.assert_allclose(a[k] @ drow(0, 0.0), waypoints[k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(a[k] @ drow(0, T[k]), waypoints[k + 1], rtol=0, atol=1e-9)
    for k, t in enumerate(breaks):
        np.testing.assert_allclose(traj.value(t).ravel(), waypoints[k], rtol=0, atol=1e-9)
    # continuity up to snap (constraints)
    jumps = {n: segment_jumps(traj, n) for n in range(8)}
    for n in range(5):
        assert jumps[n][0] < 1e-8, (n, jumps[n])
    # derivatives 5 and 6 are continuous as a consequence of optimality (Euler-Lagrange:
    # the boundary terms p⁽⁵⁾δp'' and p⁽⁶⁾δp' at a free interior knot must vanish)
    for n in (5, 6):
        assert jumps[n][0] <= 1e-7 * max(1.0, jumps[n][1]), (n, jumps[n])
    # rest to rest: v, a, j vanish at both ends
    for n in (1, 2, 3):
        np.testing.assert_allclose(a[0] @ drow(n, 0.0), 0.0, atol=1e-9)
        np.testing.assert_allclose(a[-1] @ drow(n, T[-1]), 0.0, atol=1e-9)
        d = traj.derivative(n)
        np.testing.assert_allclose(d.value(traj.start_time()).ravel(), 0.0, atol=1e-9)
        np.testing.assert_allclose(d.value(traj.end_time()).ravel(), 0.0, atol=1e-9)
    print(
        "continuity jumps (abs, scale):",
        {n: (f"{j:.1e}", f"{s:.1e}") for n, (j, s) in jumps.items()},
    )


def test_solution_satisfies_independently_built_constraints():
    traj = minimum_snap(WAYPOINTS_5, durations=DURATIONS_4)
    a = coefficients(traj)
    for i in range(3):
        A, b = constraints(WAYPOINTS_5[:, i], DURATIONS_4)
        np.testing.assert_allclose(A @ a[:, i, :].ravel(), b, rtol=0, atol=1e-8)


# -- optimality -----------------------------------------------------------------------------


def test_snap_cost_matches_exact_gram_integral():
    traj = minimum_snap(WAYPOINTS_5, durations=DURATIONS_4)
    a = coefficients(traj)
    H = block_gram(DURATIONS_4)
    exact = sum(float(a[:, i, :].ravel() @ H @ a[:, i, :].ravel()) for i in range(3))
    assert snap_cost(traj) == pytest.approx(exact, rel=1e-10)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("durations", [DURATIONS_4, None], ids=["fixed", "allocated"])
def test_cost_not_above_null_space_perturbations(durations, method):
    """Every trajectory meeting the same constraints is a + N z with N the null space of the
    constraint matrix; the minimizer is stationary on it (Nᵀ H a = 0) and every perturbation
    along it raises ``snap_cost``."""
    traj = minimum_snap(WAYPOINTS_5, durations=durations, method=method)
    T = np.diff(traj.get_segment_times())
    a = coefficients(traj)
    H = block_gram(T)
    J0 = snap_cost(traj)
    rng = np.random.default_rng(7)
    for i in range(3):
        A, _ = constraints(WAYPOINTS_5[:, i], T)
        N = scipy.linalg.null_space(A)
        assert N.shape[1] == 2 * len(T) - 2  # 8M unknowns, 6M + 2 independent rows
        g = N.T @ H @ a[:, i, :].ravel()
        assert np.linalg.norm(g) <= 1e-7 * np.linalg.norm(H @ a[:, i, :].ravel()), g
    for eps in (1e-3, 1e-2, 1e-1):
        for _ in range(5):
            pert = a.copy()
            for i in range(3):
                A, b = constraints(WAYPOINTS_5[:, i], T)
                N = scipy.linalg.null_space(A)
                pert[:, i, :] += eps * (N @ rng.normal(size=N.shape[1])).reshape(len(T), NC)
                np.testing.assert_allclose(A @ pert[:, i, :].ravel(), b, atol=1e-8)
            other = to_traj(pert, T)
            assert snap_cost(other) > J0 * (1 + 1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_matches_independent_reduced_kkt_solution(method):
    for w, T in ((WAYPOINTS_5, DURATIONS_4), (random_waypoints(8, seed=11), None)):
        traj = minimum_snap(w, durations=T, method=method)
        T = np.diff(traj.get_segment_times())
        ref = to_traj(independent_minimum_snap(w, T), T)
        ts = np.linspace(traj.start_time(), traj.end_time(), 401)
        for n in range(5):
            scale = max(1.0, np.abs(ref.derivative(n).vector_values(ts)).max()) if n else 1.0
            np.testing.assert_allclose(
                traj.derivative(n).vector_values(ts) if n else traj.vector_values(ts),
                ref.derivative(n).vector_values(ts) if n else ref.vector_values(ts),
                rtol=0,
                atol=1e-7 * scale,
            )
        assert snap_cost(traj) == pytest.approx(snap_cost(ref), rel=1e-9)


def test_cost_not_above_a_trajectory_with_extra_constraints():
    """Adding the constraint 'snap = 0 at every interior waypoint' gives another feasible
    trajectory for the same durations; its cost cannot be lower."""
    traj = minimum_snap(WAYPOINTS_5, durations=DURATIONS_4)
    T, M = DURATIONS_4, len(DURATIONS_4)
    H = block_gram(T)
    extra = np.zeros((M, 3, NC))
    for i in range(3):
        A, b = constraints(WAYPOINTS_5[:, i], T)
        for k in range(1, M):
            r = np.zeros(M * NC)
            r[k * NC : (k + 1) * NC] = drow(4, 0.0)
            A, b = np.vstack([A, r]), np.append(b, 0.0)
        a_p = np.linalg.lstsq(A, b, rcond=None)[0]
        N = scipy.linalg.null_space(A)
        z = np.linalg.solve(N.T @ H @ N, -N.T @ H @ a_p)
        extra[:, i, :] = (a_p + N @ z).reshape(M, NC)
    other = to_traj(extra, T)
    np.testing.assert_allclose(other.value(T[:2].sum()).ravel(), WAYPOINTS_5[2], atol=1e-9)
    assert snap_cost(traj) <= snap_cost(other) * (1 + 1e-12)
    assert snap_cost(traj) < snap_cost(other)  # here the extra constraint is active


# -- time allocation ------------------------------------------------------------------------


def test_allocate_times_trapezoid_formula():
    w = np.array([[0, 0, 0], [4, 0, 0], [4, 0.5, 0], [4, 0.5, 1.125]], dtype=float)
    v, a = 1.5, 2.0  # v²/a = 1.125
    expect = [4 / v + v / a, 2 * np.sqrt(0.5 / a), 1.125 / v + v / a]
    np.testing.assert_allclose(allocate_times(w, v, a), expect, rtol=1e-14)
    # the two branches agree at L = v²/a (continuous profile)
    assert 2 * np.sqrt(1.125 / a) == pytest.approx(1.125 / v + v / a)


@pytest.mark.parametrize(
    "v_max, a_max, n, seed",
    [(1.5, 2.0, 5, 0), (0.5, 1.0, 6, 1), (3.0, 1.0, 20, 2), (2.0, 3.0, 20, 4)],
)
def test_time_allocation_respects_limits(v_max, a_max, n, seed):
    w = random_waypoints(n, seed)
    traj = minimum_snap(w, config=MinimumSnapConfig(v_max=v_max, a_max=a_max))
    T = np.diff(traj.get_segment_times())
    T_alloc = allocate_times(w, v_max, a_max)
    # a uniform scaling α ≥ 1 of the trapezoidal allocation
    alpha = T / T_alloc
    np.testing.assert_allclose(alpha, alpha[0], rtol=1e-9)
    assert alpha[0] >= 1.0 - 1e-12
    ts = np.linspace(traj.start_time(), traj.end_time(), 1000 * len(T) + 1)
    v = np.linalg.norm(traj.derivative(1).vector_values(ts), axis=0).max()
    a = np.linalg.norm(traj.derivative(2).vector_values(ts), axis=0).max()
    print(f"v_max={v_max}: peak v={v:.4f}; a_max={a_max}: peak a={a:.4f}; alpha={alpha[0]:.3f}")
    assert v <= v_max * (1 + 2e-3)
    assert a <= a_max * (1 + 2e-3)


@pytest.mark.parametrize("n", [5, 20])
def test_methods_agree(n):
    w = random_waypoints(n, seed=5)
    trajs = [minimum_snap(w, method=m) for m in METHODS]
    ts = np.linspace(trajs[0].start_time(), trajs[0].end_time(), 50 * n)
    np.testing.assert_allclose(trajs[0].get_segment_times(), trajs[1].get_segment_times())
    np.testing.assert_allclose(trajs[0].vector_values(ts), trajs[1].vector_values(ts), atol=1e-8)
    np.testing.assert_allclose(
        trajs[0].derivative(4).vector_values(ts),
        trajs[1].derivative(4).vector_values(ts),
        atol=1e-6,
    )


# -- bad inputs -----------------------------------------------------------------------------


def _expect_value_error(fn):
    """``pytest.raises(ValueError)`` that also reports a non-``Exception`` (Drake's assertion
    failures surface as ``SystemExit``) as a test failure instead of aborting the run."""
    try:
        fn()
    except ValueError:
        return
    except BaseException as e:  # noqa: BLE001
        pytest.fail(f"expected ValueError, got {type(e).__name__}: {e}")
    pytest.fail("expected ValueError, nothing raised")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"waypoints": [[0.0, 0.0, 1.0]]},
        {"waypoints": np.zeros((0, 3))},
        {"waypoints": [0.0, 1.0, 2.0]},
        {"waypoints": [[0, 0, 1], [1, 0, 1], [1, 0, 1], [2, 0, 1]]},
        {"waypoints": [[0, 0, 1], [0, 0, 1]]},
        {"waypoints": [[0, 0, 1], [1, 0, 1], [1, 0, 1]], "durations": [1.0, 1.0]},
        {"waypoints": [[0, 0, 1], [1, 0, 1], [2, 0, 1]], "durations": [1.0, 0.0]},
        {"waypoints": [[0, 0, 1], [1, 0, 1], [2, 0, 1]], "durations": [1.0, -2.0]},
        {"waypoints": [[0, 0, 1], [1, 0, 1], [2, 0, 1]], "durations": [1.0]},
        {"waypoints": [[0, 0, 1], [1, 0, 1]], "config": MinimumSnapConfig(v_max=0.0)},
        {"waypoints": [[0, 0, 1], [1, 0, 1]], "config": MinimumSnapConfig(a_max=-1.0)},
        {"waypoints": [[0, 0, 1], [1, 0, 1]], "method": "newton"},
    ],
    ids=[
        "one-waypoint",
        "no-waypoint",
        "1d-array",
        "repeated-waypoint",
        "all-repeated",
        "repeated-waypoint-fixed-durations",
        "zero-duration",
        "negative-duration",
        "wrong-number-of-durations",
        "zero-v_max",
        "negative-a_max",
        "unknown-method",
    ],
)
def test_bad_inputs_raise_value_error(kwargs):
    _expect_value_error(lambda: minimum_snap(**kwargs))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"waypoints": [[0, 0, 1], [np.nan, 0, 1]]},
        {"waypoints": [[0, 0, 1], [1, 0, np.inf]]},
        {"waypoints": [[0, 0, 1], [1, 0, 1]], "durations": [np.nan]},
        {"waypoints": [[0, 0, 1], [1, 0, 1]], "durations": [np.inf]},
    ],
    ids=["nan-waypoint", "inf-waypoint", "nan-duration", "inf-duration"],
)
def test_non_finite_inputs_raise_value_error(kwargs):
    """Non-finite waypoints or durations pass the checks (NaN <= 0 is False) and reach
    Drake's constraint constructor, whose assertion surfaces as ``SystemExit``."""
    _expect_value_error(lambda: minimum_snap(**kwargs))
