"""The paper's formulation with shapes (tcbf_drake.core.instances.PaperTransferredBarrier.
shape_qp_rows): each shape row against a finite-difference derivative of its transferred
barrier along Σ2 and the shape's motion, the sphere rows unchanged in front, the builder's
wiring, and flights through the shipped shape worlds."""

import numpy as np
import pytest
from shape_sets import ELLIPSOID_ROW, one_of_each

from tcbf_drake.factories import make_formulation, make_transfer
from tcbf_drake.safety.formulations import PaperFormulation
from tcbf_drake.scenario import load_scenario, validate_scenario
from tcbf_drake.simulate import fly

_shapes = one_of_each


def _random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    from pydrake.common.eigen_geometry import Quaternion

    return Quaternion(q).rotation()


@pytest.mark.parametrize("moving", [False, True])
def test_the_shape_rows_are_the_cbf_condition_of_b2_along_sigma2(moving):
    """For each shape row, ``A u2 − b = ḃ2 + k_b2 b2 − r(0)`` with ``ḃ2`` the central
    difference of the reported ``b2`` along the quadrotor's translational motion under
    ``u2`` (``ṗ = v``, ``v̇ = (f/m) R e3 − g e3``) and the shapes' (smooth points only)."""
    rng = np.random.default_rng(5)
    sc = load_scenario("head_on")
    sc.gains.k_b1, sc.gains.k_b2 = 1.2, 2.5
    params = sc.vehicle_params()
    transfer = make_transfer(sc, params, floor=True)
    form = PaperFormulation(transfer, shapes=_shapes(rng, moving))
    n0 = transfer.num_constraints
    m, g, k2 = params.mass, params.gravity, 2.5
    h, checked = 1e-5, 0
    for _ in range(300):
        x2 = np.zeros(18)
        x2[0:3], x2[3:6] = rng.uniform(0, 10, 3), rng.normal(size=3)
        Rm = _random_rotation(rng)
        x2[6:15] = Rm.reshape(9)
        x2[15:18] = rng.normal(size=3)
        u2 = np.array([rng.uniform(0, 2 * m * g), *rng.normal(size=3)])
        a = (u2[0] / m) * Rm[:, 2] - np.array([0.0, 0.0, g])
        t = float(rng.uniform(0, 3))

        def b2(tau, x2=x2, a=a, t=t):
            y = x2.copy()
            y[0:3] = x2[0:3] + x2[3:6] * tau + 0.5 * a * tau**2
            y[3:6] = x2[3:6] + a * tau
            return form.rows(y, t + tau)[2][n0:]

        fd = (b2(h) - b2(-h)) / (2 * h)
        smooth = np.abs((b2(h) - b2(0)) / h - (b2(0) - b2(-h)) / h) < 1e-3
        A, b, c = form.rows(x2, t)
        got = A[n0:] @ u2 - b[n0:]
        ref = fd + k2 * c[n0:]
        exact = smooth & (np.arange(len(got)) != ELLIPSOID_ROW)
        assert np.allclose(got[exact], ref[exact], atol=2e-4, rtol=1e-4)
        # the ellipsoid's curvature term is its lower bound 0: a row that asks for more
        assert got[ELLIPSOID_ROW] <= ref[ELLIPSOID_ROW] + 2e-4 * (1 + abs(ref[ELLIPSOID_ROW]))
        checked += int(smooth.sum())
        # the moments never enter (V̄ = 0 on the witness graph), the sphere rows come first
        assert not np.any(A[n0:, 1:])
        A0, b0, c0 = transfer.fast_qp_rows(x2)
        np.testing.assert_array_equal(A[:n0], A0)
        np.testing.assert_array_equal(b[:n0], b0)
        np.testing.assert_array_equal(c[:n0], c0)
    assert checked > 1000
    assert form.time_varying is moving
    assert form.num_rows == n0 + 6


def test_shapes_need_the_papers_instance():
    from tcbf_drake.core.instances import unicycle_instance

    rng = np.random.default_rng(0)
    transfer = unicycle_instance([[1.0, 1.0]], [0.5])
    with pytest.raises(TypeError, match="shapes need the paper's instance"):
        PaperFormulation(transfer, shapes=_shapes(rng))


def test_the_builder_gives_the_paper_formulation_the_shape_rows():
    sc = load_scenario("moving_door")
    sc.filter.formulation = "paper"
    sc = validate_scenario(sc)
    params = sc.vehicle_params()
    form = make_formulation(sc, params, make_transfer(sc, params))
    assert isinstance(form, PaperFormulation) and form.shapes is not None
    assert form.num_rows == len(sc.centers) + 1 + len(sc.shape_indices)  # spheres, floor, shapes
    assert form.time_varying and form.kernel_tick_data() is None  # the general path
    spheres = load_scenario("head_on")
    spheres.filter.formulation = "paper"
    form = make_formulation(spheres, params, make_transfer(spheres, params))
    assert form.shapes is None and form.kernel_tick_data()[0] == "paper"


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        "shapes_capsules",
        "moving_head_on",
        pytest.param(
            "shapes_poles",
            marks=pytest.mark.xfail(
                strict=True,
                reason="thrust alone cannot push sideways from an upright pole: the paper's "
                "rows never hold the moments (docs/formulations.md), so the slack stage "
                "holds the violation and the vehicle touches a pole",
            ),
        ),
    ],
)
def test_the_paper_formulation_flies_shape_worlds(name):
    """The SE(3) controller through a slalom of capsules and past a vehicle-sized sphere
    flying head-on: no collision with the true shapes, no QP failure; a vertical pole is the
    paper formulation's known sideways limitation (strict ``xfail``: a fix shows up)."""
    sc = load_scenario(name)
    sc.filter.formulation = "paper"
    m = fly(validate_scenario(sc)).metrics
    print(name, m.min_clearance_true, m.min_clearance_inflated, m.reached_goal, m.slack_ticks)
    assert m.qp_failures == 0
    assert not m.collided and m.min_clearance_true > 0


def test_certify_says_it_samples_only_the_spheres_of_the_paper_formulation(capsys):
    """Its shape rows fly, but certify's sampler draws the spheres' level sets: a scenario with
    shapes is refused in one line, never certified on half its obstacles."""
    from tcbf_drake import cli

    code = cli.main(["certify", "--scenario", "shapes_poles", "--formulation", "paper",
                     "--samples", "100"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "paper formulation" in err and "obstacles[0] is a cylinder" in err
    assert "Traceback" not in err
