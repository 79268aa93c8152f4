"""Abstract barriers ``b1`` for spherical obstacles, vectorized over ``N`` obstacles.

Conventions: ``value(x1)`` has shape ``(N,)``, ``gradient(x1)`` ``(N, n1)``; the CBF
condition is the standard ``L_f b1 ≥ −α_b(b1)`` (Definition 1). *Deviation from the paper's
text*: the proof of Lemma 1 writes ``L b1 ≥ α_b(b1)``; the minus sign of Definition 1 is used.
"""

from __future__ import annotations

import numpy as np

from tcbf_drake.core.autodiff import as_vector


def _obstacles(centers, radii, owner):
    centers = np.atleast_2d(np.asarray(centers, dtype=float))
    radii = np.atleast_1d(np.asarray(radii, dtype=float)).reshape(-1)
    if centers.ndim != 2 or centers.shape[0] != radii.shape[0]:
        raise ValueError(
            f"{owner}: centers must be (N, d) and radii (N,), got {centers.shape} and {radii.shape}"
        )
    if np.any(radii <= 0):
        raise ValueError(f"{owner}: inflated radii must be > 0, got {radii[radii <= 0]}")
    return centers, radii


class SphereExponentialCBF:
    """Exponential CBF of Sec. 4.2 on the double integrator ``x1 = (p, v) ∈ R^{2d}``.

    ``h_i = ‖p − c_i‖² − ρ_i²``, ``b1_i = ḣ_i + k_b1 h_i = 2(p − c_i)·v + k_b1 h_i``, with
    ``α_b(s) = k_b2 s``; enforcing ``ḃ1_i ≥ −α_b(b1_i)`` is the exponential CBF condition
    ``ḧ + (k_b1 + k_b2) ḣ + k_b1 k_b2 h ≥ 0``.

    Args:
        centers: (N, d) obstacle centres [m].
        radii: (N,) inflated radii ρ_i [m] (obstacle + body radius + margin).
        k_b1: [1/s] > 0.  k_b2: [1/s] > 0.
    """

    def __init__(self, centers, radii, k_b1: float, k_b2: float):
        self.centers, self.radii = _obstacles(centers, radii, "SphereExponentialCBF")
        if not (k_b1 > 0 and k_b2 > 0):
            raise ValueError(f"SphereExponentialCBF: k_b1, k_b2 must be > 0, got {k_b1}, {k_b2}")
        self.k_b1, self.k_b2 = float(k_b1), float(k_b2)
        self.dim = self.centers.shape[1]
        self.num_x1 = 2 * self.dim
        self._rho2 = self.radii**2

    @property
    def num_constraints(self) -> int:
        return self.centers.shape[0]

    def h(self, x1) -> np.ndarray:
        """``h_i(x1) = ‖p − c_i‖² − ρ_i²`` [m²], shape (N,)."""
        x1 = as_vector(x1, self.num_x1, "x1")
        d = x1[: self.dim] - self.centers
        return np.sum(d * d, axis=1) - self._rho2

    def value(self, x1) -> np.ndarray:
        """``b1_i(x1)`` [m²/s], shape (N,)."""
        x1 = as_vector(x1, self.num_x1, "x1")
        d = x1[: self.dim] - self.centers
        return 2.0 * d @ x1[self.dim :] + self.k_b1 * (np.sum(d * d, axis=1) - self._rho2)

    def gradient(self, x1) -> np.ndarray:
        """``∇b1_i = [2v + 2 k_b1 (p − c_i), 2 (p − c_i)]``, shape (N, 2d)."""
        x1 = as_vector(x1, self.num_x1, "x1").astype(float)
        d = x1[: self.dim] - self.centers
        return np.hstack([2.0 * x1[self.dim :] + 2.0 * self.k_b1 * d, 2.0 * d])

    def alpha(self, s):
        """α_b(s) = k_b2 s."""
        return self.k_b2 * np.asarray(s, dtype=float)


class SphereDistanceCBF:
    """Relative-degree-one barrier ``b1_i = ‖p − c_i‖² − ρ_i²`` on ``x1 = p ∈ R^d``,
    ``α_b(s) = k_b s``. Used for single-integrator abstractions.
    """

    def __init__(self, centers, radii, k_b: float):
        self.centers, self.radii = _obstacles(centers, radii, "SphereDistanceCBF")
        if not k_b > 0:
            raise ValueError(f"SphereDistanceCBF: k_b must be > 0, got {k_b}")
        self.k_b = float(k_b)
        self.dim = self.num_x1 = self.centers.shape[1]
        self._rho2 = self.radii**2

    @property
    def num_constraints(self) -> int:
        return self.centers.shape[0]

    def value(self, x1):
        d = as_vector(x1, self.num_x1, "x1") - self.centers
        return np.sum(d * d, axis=1) - self._rho2

    def gradient(self, x1):
        return 2.0 * (as_vector(x1, self.num_x1, "x1").astype(float) - self.centers)

    def alpha(self, s):
        return self.k_b * np.asarray(s, dtype=float)
