"""Tests of ``tcbf_drake.core.barriers`` (Sec. 4.2): values against the formulas, gradients
by central finite differences, the exponential-CBF identity, and bad inputs."""

import numpy as np
import pytest

from tcbf_drake.core import SphereDistanceCBF, SphereExponentialCBF

CENTERS = np.array([[2.0, 0.0, 1.0], [-1.0, 2.0, 0.5], [0.0, -2.0, -1.0]])
RADII = np.array([0.5, 0.7, 0.4])


def _fd_jac(fn, x, h=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h * max(1.0, abs(x[k]))
        cols.append((fn(x + e) - fn(x - e)) / (2 * e[k]))
    return np.column_stack(cols)


def test_sphere_exponential_value_matches_definition():
    k1, k2 = 1.5, 3.0
    cbf = SphereExponentialCBF(CENTERS, RADII, k1, k2)
    assert cbf.num_constraints == 3 and cbf.num_x1 == 6 and cbf.dim == 3
    rng = np.random.default_rng(0)
    for _ in range(20):
        p, v = rng.normal(size=3) * 2, rng.normal(size=3)
        x1 = np.concatenate([p, v])
        h = np.array([np.sum((p - c) ** 2) - r**2 for c, r in zip(CENTERS, RADII, strict=True)])
        hdot = np.array([2 * (p - c) @ v for c in CENTERS])
        np.testing.assert_allclose(cbf.h(x1), h, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(cbf.value(x1), hdot + k1 * h, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(cbf.alpha(np.array([0.0, 2.0])), [0.0, 2 * k2])


def test_sphere_exponential_gradient_finite_differences():
    cbf = SphereExponentialCBF(CENTERS, RADII, 1.5, 3.0)
    rng = np.random.default_rng(1)
    for _ in range(10):
        x1 = rng.normal(size=6) * 2
        G = cbf.gradient(x1)
        assert G.shape == (3, 6)
        fd = _fd_jac(cbf.value, x1)
        np.testing.assert_allclose(G, fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_sphere_exponential_cbf_condition_is_exponential_cbf():
    """ḃ1 + k_b2 b1 = ḧ + (k_b1 + k_b2) ḣ + k_b1 k_b2 h along ṗ = v, v̇ = u (Sec. 4.2)."""
    k1, k2 = 1.5, 3.0
    cbf = SphereExponentialCBF(CENTERS, RADII, k1, k2)
    rng = np.random.default_rng(2)
    for _ in range(20):
        p, v, u = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        x1 = np.concatenate([p, v])
        b1dot = cbf.gradient(x1) @ np.concatenate([v, u])
        d = p - CENTERS
        h = np.sum(d * d, axis=1) - RADII**2
        hd = 2 * d @ v
        hdd = 2 * v @ v + 2 * d @ u
        np.testing.assert_allclose(
            b1dot + k2 * cbf.value(x1), hdd + (k1 + k2) * hd + k1 * k2 * h, rtol=1e-11, atol=1e-11
        )


def test_sphere_distance_value_and_gradient():
    c2, r2 = CENTERS[:, :2], RADII
    cbf = SphereDistanceCBF(c2, r2, 0.7)
    assert cbf.num_constraints == 3 and cbf.num_x1 == 2
    rng = np.random.default_rng(3)
    for _ in range(10):
        x1 = rng.normal(size=2) * 2
        np.testing.assert_allclose(
            cbf.value(x1), np.sum((x1 - c2) ** 2, axis=1) - r2**2, rtol=1e-13, atol=1e-13
        )
        fd = _fd_jac(cbf.value, x1)
        np.testing.assert_allclose(cbf.gradient(x1), fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    assert cbf.alpha(2.0) == pytest.approx(1.4)


def test_single_obstacle_accepts_flat_center():
    cbf = SphereExponentialCBF([1.0, 2.0, 3.0], 0.5, 1.0, 1.0)
    assert cbf.num_constraints == 1
    assert cbf.value(np.zeros(6)).shape == (1,)


@pytest.mark.parametrize("radii", [[0.5, 0.0, 0.4], [0.5, -0.7, 0.4]])
def test_non_positive_radii_raise(radii):
    with pytest.raises(ValueError, match="radii must be > 0"):
        SphereExponentialCBF(CENTERS, radii, 1.0, 1.0)
    with pytest.raises(ValueError, match="radii must be > 0"):
        SphereDistanceCBF(CENTERS[:, :2], radii, 1.0)


def test_bad_shapes_and_gains_raise():
    with pytest.raises(ValueError, match=r"\(N, d\)"):
        SphereExponentialCBF(CENTERS, RADII[:2], 1.0, 1.0)
    with pytest.raises(ValueError, match="k_b1, k_b2"):
        SphereExponentialCBF(CENTERS, RADII, 0.0, 1.0)
    with pytest.raises(ValueError, match="k_b1, k_b2"):
        SphereExponentialCBF(CENTERS, RADII, 1.0, -1.0)
    with pytest.raises(ValueError, match="k_b"):
        SphereDistanceCBF(CENTERS[:, :2], RADII, 0.0)


@pytest.mark.parametrize("n", [1, 3])
def test_sphere_distance_rejects_wrong_x1_length(n):
    # BUG (barriers.py:90-95, SphereDistanceCBF.value/gradient; same in SphereExponentialCBF
    # .h/.value/.gradient, barriers.py:51-66): x1 is not validated. For a 2-D obstacle set a
    # 3-vector is silently truncated to its first two entries (wrong answer, no error); a
    # 1-vector broadcasts. Fix: ``x1 = as_vector(x1, self.num_x1, "x1")`` (tcbf_drake.core
    # .autodiff) at the top of value/gradient/h.
    cbf = SphereDistanceCBF(CENTERS[:, :2], RADII, 1.0)
    with pytest.raises(ValueError, match="length 2"):
        cbf.value(np.ones(n))
    with pytest.raises(ValueError, match="length 2"):
        cbf.gradient(np.ones(n))


@pytest.mark.parametrize("n", [7])
def test_sphere_exponential_rejects_wrong_x1_length(n):
    # BUG: see test above (barriers.py:51-66): numpy's shape error does not name length 6.
    cbf = SphereExponentialCBF(CENTERS, RADII, 1.0, 1.0)
    with pytest.raises(ValueError, match="length 6"):
        cbf.value(np.ones(n))
