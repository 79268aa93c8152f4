"""Tests of ``tcbf_drake.core.systems`` and the concrete systems of ``core.instances``:
vector fields against independently written equations of Sec. 4, and bad inputs."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd

from tcbf_drake.core import double_integrator, single_integrator
from tcbf_drake.core.instances import quadrotor_thrust_moment_system, unicycle_system
from tcbf_drake.quadrotor import QuadrotorState, load_vehicle, quadrotor_dynamics
from tcbf_drake.quadrotor.state import project_to_so3


@pytest.fixture(scope="module")
def params():
    return load_vehicle()


def _hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _quad_f_reference(x, u, m, g, J):
    """Sec. 4: ṗ = v, v̇ = −g e3 + (f/m) R e3, Ṙ = R[Ω]∧, Ω̇ = J⁻¹(M − Ω × JΩ); R row-major."""
    v, R, w = x[3:6], x[6:15].reshape(3, 3), x[15:18]
    f, M = u[0], u[1:]
    e3 = np.array([0.0, 0.0, 1.0])
    return np.concatenate(
        [
            v,
            -g * e3 + f / m * R @ e3,
            (R @ _hat(w)).reshape(9),
            np.linalg.solve(J, M - np.cross(w, J @ w)),
        ]
    )


def _random_quad_state(rng):
    return QuadrotorState.pack(
        rng.uniform(-3, 3, 3),
        rng.normal(size=3),
        project_to_so3(rng.normal(size=(3, 3))),
        rng.normal(size=3),
    )


def test_double_integrator():
    s = double_integrator(3)
    assert (s.num_states, s.num_inputs, s.num_outputs) == (6, 3, 3)
    x, u = np.arange(6.0), np.array([7.0, 8.0, 9.0])
    np.testing.assert_array_equal(s.f(x, u), [3, 4, 5, 7, 8, 9])
    np.testing.assert_array_equal(s.f0(x), [3, 4, 5, 0, 0, 0])
    np.testing.assert_array_equal(s.f1(x), np.vstack([np.zeros((3, 3)), np.eye(3)]))
    np.testing.assert_array_equal(s.g(x), [0, 1, 2])


def test_single_integrator():
    s = single_integrator(2)
    np.testing.assert_array_equal(s.f(np.array([1.0, 2.0]), np.array([3.0, -4.0])), [3, -4])
    np.testing.assert_array_equal(s.g(np.array([1.0, 2.0])), [1, 2])


def test_systems_accept_autodiff():
    s = double_integrator(2)
    x = np.array([AutoDiffXd(1.0, [1.0, 0.0]), AutoDiffXd(2.0), AutoDiffXd(3.0), AutoDiffXd(4.0)])
    out = s.f0(x)
    assert out[0].value() == 3.0


def test_quadrotor_system_matches_sec4_equations_and_plant(params):
    s = quadrotor_thrust_moment_system(params)
    assert (s.num_states, s.num_inputs, s.num_outputs) == (18, 4, 3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = _random_quad_state(rng)
        u = np.concatenate(
            [[rng.uniform(0, 2 * params.mass * params.gravity)], rng.normal(size=3) * 0.01]
        )
        ref = _quad_f_reference(x, u, params.mass, params.gravity, params.J)
        np.testing.assert_allclose(s.f(x, u), ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            s.f(x, u), quadrotor_dynamics(x, u[0], u[1:], params), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_array_equal(s.g(x), x[:3])


def test_unicycle_system():
    s = unicycle_system()
    x, u = np.array([1.0, 2.0, 0.3]), np.array([0.7, -0.4])
    np.testing.assert_allclose(s.f(x, u), [0.7 * np.cos(0.3), 0.7 * np.sin(0.3), -0.4], rtol=1e-15)
    # output is the look-ahead point q(x2) = (x, y) + ℓ (cos θ, sin θ), ℓ = 0.2 by default
    np.testing.assert_allclose(
        s.g(x), [1.0 + 0.2 * np.cos(0.3), 2.0 + 0.2 * np.sin(0.3)], rtol=1e-15
    )


def test_wrong_lengths_raise_with_expected_length(params):
    s = double_integrator(3)
    with pytest.raises(ValueError, match="length 6"):
        s.f0(np.zeros(5))
    with pytest.raises(ValueError, match="length 6"):
        s.f1(np.zeros(7))
    with pytest.raises(ValueError, match="length 6"):
        s.g(np.zeros(3))
    with pytest.raises(ValueError, match="length 3"):
        s.f(np.zeros(6), np.zeros(2))
    q = quadrotor_thrust_moment_system(params)
    with pytest.raises(ValueError, match="length 18"):
        q.f(np.zeros(17), np.zeros(4))
    with pytest.raises(ValueError, match="length 4"):
        q.f(QuadrotorState.hover(), np.zeros(3))
    with pytest.raises(ValueError, match="length 2"):
        unicycle_system().f(np.zeros(3), np.zeros(3))
    # a column vector is accepted
    np.testing.assert_array_equal(s.g(np.arange(6.0).reshape(6, 1)), [0, 1, 2])


def test_bad_dimensions_raise():
    with pytest.raises(ValueError, match="dim must be >= 1"):
        double_integrator(0)
    with pytest.raises(ValueError, match="dim must be >= 1"):
        single_integrator(0)
