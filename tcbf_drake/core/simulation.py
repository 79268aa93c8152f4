"""Simulation functions ``V(x1, x2)`` from Σ2 to Σ1 (Definition 2).

``V`` must satisfy the output bound ``‖y1 − y2‖ ≤ γ(V)`` and the decay inequality (eq. 3)
``∇x1V·f1(x1, F(x1, x2, u2)) + ∇x2V·f2(x2, u2) ≤ −α_V(V)`` for an interface ``F``.

Two constructions are provided:

* :class:`LyapunovSimulationFunction` — Sec. 4.1: for a linear error system
  ``ż = 𝔸 z``, ``𝔸 = [[0, I], [−Kp, −Kv]]`` Hurwitz, ``V = zᵀ P z`` with
  ``𝔸ᵀP + P𝔸 = −Q``. *Deviation from the paper's text*: Sec. 4.1 prints ``𝔸ᵀP + P𝔸 = Q``,
  which has no positive-definite solution for Hurwitz ``𝔸``; the standard sign ``−Q`` is used.
* :class:`UserSimulationFunction` — any scalar function ``V(x1, x2)`` written for any scalar
  type; gradients come from ``AutoDiffXd``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np
from pydrake.math import RealContinuousLyapunovEquation

from tcbf_drake.core.autodiff import as_vector, jacobian


class NotHurwitzError(ValueError):
    """Raised when the error-system matrix 𝔸 is not Hurwitz (some eigenvalue has Re ≥ 0)."""


class SimulationFunction(ABC):
    """Interface of a simulation function ``V: X1 × X2 → R≥0`` (Definition 2).

    Subclasses give :meth:`value`; gradients and Hessians default to ``AutoDiffXd``
    (gradients, exact) and central differences of the autodiff gradient (Hessians, ~1e-9).
    ``alpha_V`` is the decay rate function α_V ∈ K∞ of eq. (3); ``gamma`` the output bound γ.
    """

    num_x1: int
    num_x2: int

    @abstractmethod
    def value(self, x1, x2):
        """``V(x1, x2)`` for any scalar type; returns a scalar."""

    @abstractmethod
    def alpha_V(self, s):
        """Decay rate α_V(s) of eq. (3) (class K∞), vectorized over ``s``."""

    def gamma(self, s):
        """Output bound γ(s) with ``‖y1 − y2‖ ≤ γ(V)``; ``None``-like subclasses raise."""
        raise NotImplementedError(f"{type(self).__name__} does not provide γ")

    def _joint(self, x1, x2) -> np.ndarray:
        x1 = as_vector(x1, self.num_x1, "x1").astype(float)
        x2 = as_vector(x2, self.num_x2, "x2").astype(float)
        return np.concatenate([x1, x2])

    def gradients(self, x1, x2) -> tuple[np.ndarray, np.ndarray]:
        """``(∇x1 V, ∇x2 V)`` at float ``(x1, x2)``, shapes ``(n1,)`` and ``(n2,)``."""
        n1 = self.num_x1
        _, J = jacobian(lambda z: self.value(z[:n1], z[n1:]), self._joint(x1, x2))
        return J[0, :n1].copy(), J[0, n1:].copy()

    def hessians(self, x1, x2, step: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
        """``(∇²x1x1 V, ∇²x1x2 V)``, shapes ``(n1, n1)`` and ``(n1, n2)``.

        Central differences of the exact (autodiff) gradient ``∇x1 V`` with ``step``.
        """
        z = self._joint(x1, x2)
        n1 = self.num_x1
        cols = []
        for k in range(z.size):
            dz = np.zeros_like(z)
            dz[k] = step
            gp, _ = self.gradients((z + dz)[:n1], (z + dz)[n1:])
            gm, _ = self.gradients((z - dz)[:n1], (z - dz)[n1:])
            cols.append((gp - gm) / (2 * step))
        H = np.column_stack(cols)
        H11 = 0.5 * (H[:, :n1] + H[:, :n1].T)
        return H11, H[:, n1:]


class UserSimulationFunction(SimulationFunction):
    """A user-supplied simulation function.

    Args:
        fn: ``fn(x1, x2) -> scalar``, written for any scalar type (float, AutoDiffXd).
        num_x1, num_x2: state dimensions of Σ1 and Σ2.
        alpha_V: decay rate α_V ∈ K∞ of eq. (3) (callable, vectorized over ``s``).
        gamma: optional output bound γ ∈ K∞ of eq. (2).
    """

    def __init__(
        self,
        fn: Callable,
        num_x1: int,
        num_x2: int,
        alpha_V: Callable,
        gamma: Callable | None = None,
    ):
        if not callable(fn) or not callable(alpha_V):
            raise TypeError("UserSimulationFunction: fn and alpha_V must be callable")
        self._fn = fn
        self.num_x1 = int(num_x1)
        self.num_x2 = int(num_x2)
        self._alpha_V = alpha_V
        self._gamma = gamma

    def value(self, x1, x2):
        return self._fn(np.asarray(x1).reshape(-1), np.asarray(x2).reshape(-1))

    def alpha_V(self, s):
        return self._alpha_V(s)

    def gamma(self, s):
        if self._gamma is None:
            raise NotImplementedError("UserSimulationFunction was built without gamma")
        return self._gamma(s)


def error_system_matrix(Kp, Kv) -> np.ndarray:
    """The block matrix 𝔸 = [[0, I], [−Kp, −Kv]] of Sec. 4.1 (``Kp, Kv`` are d×d)."""
    Kp = np.atleast_2d(np.asarray(Kp, dtype=float))
    Kv = np.atleast_2d(np.asarray(Kv, dtype=float))
    d = Kp.shape[0]
    if Kp.shape != (d, d) or Kv.shape != (d, d):
        raise ValueError(
            f"error_system_matrix: Kp and Kv must be square and of equal size, got "
            f"{Kp.shape} and {Kv.shape}"
        )
    return np.block([[np.zeros((d, d)), np.eye(d)], [-Kp, -Kv]])


class LyapunovSimulationFunction(SimulationFunction):
    """``V(x1, x2) = zᵀ P z`` with ``z = H x2 − x1`` for a Hurwitz error system (Sec. 4.1).

    For the paper's pair ``z = (e_p, e_v) = (p2 − p1, v2 − v1)``; ``H`` selects ``(p2, v2)``
    from ``x2``. Under the interface ``F`` of Sec. 4.1 the error obeys ``ż = 𝔸 z`` and
    ``V̇ = −zᵀQz ≤ −α_V(V)``.

    Args:
        Kp, Kv: d×d gains (or scalars, meaning ``k·I``), 𝔸 = [[0, I], [−Kp, −Kv]] must be
            Hurwitz. A non-Hurwitz 𝔸 raises :class:`NotHurwitzError` naming its eigenvalues.
        Q: 2d×2d symmetric positive definite (or a scalar ``q`` meaning ``q·I``).
        H: (2d × n2) matrix with ``z = H x2 − x1``; ``num_x1 = 2d``, ``num_x2 = n2``.
        dim: d, needed only when ``Kp``/``Kv`` are scalars (default 3).

    Attributes:
        A, P, Q: the matrices; ``P`` solves ``𝔸ᵀP + P𝔸 = −Q`` (Drake's
            ``RealContinuousLyapunovEquation``; the paper's ``+Q`` is a sign slip).
        c_V: ``λmin(Q)/λmax(P)`` so that ``α_V(s) = c_V s``.
        lyapunov_residual: ``‖𝔸ᵀP + P𝔸 + Q‖_max``.
    """

    def __init__(self, Kp, Kv, Q, H, dim: int = 3):
        if np.isscalar(Kp):
            Kp = float(Kp) * np.eye(dim)
        if np.isscalar(Kv):
            Kv = float(Kv) * np.eye(dim)
        A = error_system_matrix(Kp, Kv)
        n = A.shape[0]
        eig = np.linalg.eigvals(A)
        if np.max(eig.real) >= 0.0:
            raise NotHurwitzError(
                "LyapunovSimulationFunction: 𝔸 = [[0, I], [-Kp, -Kv]] must be Hurwitz "
                f"(all eigenvalues with negative real part); got eigenvalues {np.round(eig, 6)}"
            )
        Q = float(Q) * np.eye(n) if np.isscalar(Q) else np.asarray(Q, dtype=float)
        if Q.shape != (n, n):
            raise ValueError(f"LyapunovSimulationFunction: Q must be {n}x{n}, got {Q.shape}")
        if not np.allclose(Q, Q.T, atol=1e-12):
            raise ValueError("LyapunovSimulationFunction: Q must be symmetric")
        qeig = np.linalg.eigvalsh(Q)
        if qeig.min() <= 0:
            raise ValueError(
                f"LyapunovSimulationFunction: Q must be positive definite, got eigenvalues {qeig}"
            )
        H = np.asarray(H, dtype=float)
        if H.ndim != 2 or H.shape[0] != n:
            raise ValueError(f"LyapunovSimulationFunction: H must be {n} x n2, got {H.shape}")
        P = RealContinuousLyapunovEquation(A, Q)
        P = 0.5 * (P + P.T)
        self.A, self.P, self.Q, self.H = A, P, Q, H
        self.Kp, self.Kv = np.asarray(Kp, dtype=float), np.asarray(Kv, dtype=float)
        self.num_x1 = n
        self.num_x2 = H.shape[1]
        peig = np.linalg.eigvalsh(P)
        self.lambda_min_P, self.lambda_max_P = float(peig[0]), float(peig[-1])
        self.lambda_min_Q = float(qeig[0])
        self.c_V = self.lambda_min_Q / self.lambda_max_P
        self.lyapunov_residual = float(np.max(np.abs(A.T @ P + P @ A + Q)))

    def error(self, x1, x2) -> np.ndarray:
        """``z = H x2 − x1`` (any scalar type)."""
        x1 = as_vector(x1, self.num_x1, "x1")
        x2 = as_vector(x2, self.num_x2, "x2")
        return self.H @ x2 - x1

    def value(self, x1, x2):
        z = self.error(x1, x2)
        return z @ self.P @ z

    def alpha_V(self, s):
        """α_V(s) = λmin(Q)/λmax(P)·s (Sec. 4.1)."""
        return self.c_V * np.asarray(s, dtype=float)

    def gamma(self, s):
        """γ(s) = sqrt(s/λmin(P)) (Sec. 4.1); bounds ``‖e_p‖ ≤ ‖z‖``."""
        return np.sqrt(np.asarray(s, dtype=float) / self.lambda_min_P)

    def gradients(self, x1, x2):
        z = self.error(np.asarray(x1, dtype=float), np.asarray(x2, dtype=float))
        Pz = 2.0 * (self.P @ z)
        return -Pz, self.H.T @ Pz

    def hessians(self, x1, x2, step: float = 0.0):
        return 2.0 * self.P, -2.0 * self.P @ self.H
