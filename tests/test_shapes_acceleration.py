"""The acceleration formulation with shapes (tcbf_drake.core.reduced_order.
ShapeAccelerationRows): the shape rows' CBF condition against a finite-difference derivative
along the double integrator and moving shapes, the sphere rows unchanged in front, and flights
through the shipped shape worlds with the SE(3) controller."""

import numpy as np
import pytest
from shape_sets import ELLIPSOID_ROW, one_of_each

from tcbf_drake.core.reduced_order import ShapeAccelerationRows, SphereAccelerationRows
from tcbf_drake.factories import make_formulation, make_transfer
from tcbf_drake.scenario import load_scenario, validate_scenario
from tcbf_drake.simulate import fly

_shapes = one_of_each


def _rows(shapes, k1=1.0, k2=2.0, eps=0.3):
    sc = load_scenario("head_on")
    sc.gains.k_b1, sc.gains.k_b2 = k1, k2
    transfer = make_transfer(sc, sc.vehicle_params(), floor=True)
    spheres = SphereAccelerationRows(transfer.sigma1, transfer.barrier, transfer.witness, eps)
    return ShapeAccelerationRows(spheres, shapes), spheres


@pytest.mark.parametrize("moving", [False, True])
def test_the_shape_rows_are_the_cbf_condition_of_psi1_by_finite_differences(moving):
    """For each shape row, ``A a − b = ψ̇1 + k_b2 ψ1 − ε`` with ``ψ̇1`` the central difference of
    the reported ``ψ1`` along ``p + vτ + ½aτ², v + aτ, t + τ`` (smooth points only)."""
    rng = np.random.default_rng(3)
    rows, spheres = _rows(_shapes(rng, moving))
    k2, eps = 2.0, 0.3
    n0 = spheres.num_constraints
    h, checked = 1e-5, 0
    for _ in range(300):
        x2 = np.zeros(18)
        x2[0:3], x2[3:6] = rng.uniform(0, 10, 3), rng.normal(size=3)
        a, t = rng.normal(size=3), float(rng.uniform(0, 3))

        def psi(tau, x2=x2, a=a, t=t):
            y = x2.copy()
            y[0:3] = x2[0:3] + x2[3:6] * tau + 0.5 * a * tau**2
            y[3:6] = x2[3:6] + a * tau
            return rows.rows(y, t + tau)[2][n0:]

        fd = (psi(h) - psi(-h)) / (2 * h)
        smooth = np.abs((psi(h) - psi(0)) / h - (psi(0) - psi(-h)) / h) < 1e-3
        A, b, b1 = rows.rows(x2, t)
        got = A[n0:] @ a - b[n0:]
        ref = fd + k2 * b1[n0:] - eps
        exact = smooth & (np.arange(len(got)) != ELLIPSOID_ROW)
        assert np.allclose(got[exact], ref[exact], atol=2e-4, rtol=1e-4)
        # the ellipsoid's curvature term is its lower bound 0: a row that asks for more
        assert got[ELLIPSOID_ROW] <= ref[ELLIPSOID_ROW] + 2e-4 * (1 + abs(ref[ELLIPSOID_ROW]))
        checked += int(smooth.sum())
        # the sphere rows come first, unchanged
        A0, b0, c0 = spheres.rows(x2)
        np.testing.assert_array_equal(A[:n0], A0)
        np.testing.assert_array_equal(b[:n0], b0)
        np.testing.assert_array_equal(b1[:n0], c0)
        np.testing.assert_allclose(np.linalg.norm(A[n0:], axis=1), 1.0, atol=1e-9)
    assert checked > 1000
    assert rows.time_varying is moving


def test_the_builder_gives_the_acceleration_formulation_the_shape_rows():
    sc = load_scenario("moving_door")
    sc.filter.formulation = "acceleration"
    sc = validate_scenario(sc)
    params = sc.vehicle_params()
    form = make_formulation(sc, params, make_transfer(sc, params))
    assert isinstance(form.rows_of, ShapeAccelerationRows)
    assert form.num_rows == len(sc.centers) + 1 + len(sc.shape_indices)  # spheres, floor, shapes
    assert form.time_varying and form.kernel_tick_data() is None  # the general path


SHAPE_WORLDS = ("shapes_poles", "shapes_doorway", "shapes_capsules", "moving_door")


@pytest.mark.slow
@pytest.mark.parametrize("name", SHAPE_WORLDS)
def test_the_acceleration_formulation_flies_the_shape_worlds_safely(name):
    """The SE(3) controller (it publishes a_nom, which this formulation needs): no collision
    with the true shapes, no QP failure."""
    sc = load_scenario(name)
    sc.filter.formulation = "acceleration"
    m = fly(validate_scenario(sc)).metrics
    print(name, m.min_clearance_true, m.min_clearance_inflated, m.reached_goal, m.slack_ticks)
    assert not m.collided and m.qp_failures == 0
    assert m.min_clearance_true > 0


def test_certify_says_it_samples_only_the_spheres_of_the_acceleration_formulation(capsys):
    from tcbf_drake import cli

    code = cli.main(["certify", "--scenario", "shapes_poles", "--formulation", "acceleration",
                     "--samples", "100"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "obstacles[0] is a cylinder" in err and "Traceback" not in err
