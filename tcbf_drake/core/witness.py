"""Witness maps ``Π(x2) ∈ argmin_x1 V(x1, x2)`` (eq. 4) and their Jacobians ``DΠ``.

Not to be confused with Drake's ``MakeWitnessFunction`` (zero-crossing event detection): a
witness *map* pairs each concrete state with its closest abstract state under ``V``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from tcbf_drake.core.autodiff import as_vector, jacobian
from tcbf_drake.core.simulation import SimulationFunction


class WitnessMapError(ValueError):
    """No unique minimizer: singular or indefinite ``∇²x1x1 V``, or Newton did not converge."""


class WitnessMap(ABC):
    """``Π: X2 → X1`` with Jacobian ``DΠ`` (shape ``(n1, n2)``)."""

    num_x1: int
    num_x2: int

    @abstractmethod
    def __call__(self, x2) -> np.ndarray:
        """``Π(x2)``, shape ``(n1,)``."""

    @abstractmethod
    def jacobian(self, x2) -> np.ndarray:
        """``DΠ(x2)``, shape ``(n1, n2)``."""


class ClosedFormWitnessMap(WitnessMap):
    """A witness map given in closed form by the user.

    Args:
        pi: ``pi(x2) -> x1`` written for any scalar type.
        num_x1, num_x2: dimensions.
        jacobian_fn: optional analytic ``DΠ(x2)``; otherwise ``AutoDiffXd`` is used.
    """

    def __init__(self, pi: Callable, num_x1: int, num_x2: int, jacobian_fn: Callable | None = None):
        self._pi = pi
        self._dpi = jacobian_fn
        self.num_x1, self.num_x2 = int(num_x1), int(num_x2)

    def __call__(self, x2):
        x2 = as_vector(x2, self.num_x2, "x2")
        return np.asarray(self._pi(x2)).reshape(self.num_x1)

    def jacobian(self, x2):
        x2 = as_vector(x2, self.num_x2, "x2").astype(float)
        if self._dpi is not None:
            return np.asarray(self._dpi(x2), dtype=float).reshape(self.num_x1, self.num_x2)
        _, J = jacobian(lambda z: self._pi(z), x2)
        return J


def _cholesky_or_raise(H: np.ndarray, where: str) -> np.ndarray:
    try:
        return np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(0.5 * (H + H.T))
        raise WitnessMapError(
            f"{where}: ∇²x1x1 V is not positive definite (eigenvalues {np.round(eig, 9)}), "
            "so argmin_x1 V(x1, x2) is not a unique strict minimizer"
        ) from None


class NumericalWitnessMap(WitnessMap):
    """``Π(x2)`` by damped Newton on ``∇x1 V(x1, x2) = 0``; ``DΠ`` by Appendix A.

    ``DΠ = −(∇²x1x1 V)⁻¹ ∇²x1x2 V`` (implicit function theorem). A singular or indefinite
    Hessian at the solution raises :class:`WitnessMapError`. The last solution warm-starts
    the next call.

    Args:
        V: the simulation function.
        initial_guess: ``x1`` to start Newton from (length ``V.num_x1``), or a callable
            ``x2 -> x1``.
        tol: stop when ``‖∇x1 V‖∞ ≤ tol``.
        max_iterations: Newton iteration cap (a clear error when reached).
    """

    def __init__(
        self,
        V: SimulationFunction,
        initial_guess,
        tol: float = 1e-11,
        max_iterations: int = 50,
    ):
        self.V = V
        self.num_x1, self.num_x2 = V.num_x1, V.num_x2
        self._guess = initial_guess
        self._warm = None
        self.tol = float(tol)
        self.max_iterations = int(max_iterations)

    def _start(self, x2):
        if self._warm is not None:
            return self._warm.copy()
        if callable(self._guess):
            return as_vector(self._guess(x2), self.num_x1, "initial_guess(x2)").astype(float)
        return as_vector(self._guess, self.num_x1, "initial_guess").astype(float)

    def __call__(self, x2):
        x2 = as_vector(x2, self.num_x2, "x2").astype(float)
        x1 = self._start(x2)
        for _ in range(self.max_iterations):
            g, _ = self.V.gradients(x1, x2)
            if np.max(np.abs(g)) <= self.tol:
                break
            H11, _ = self.V.hessians(x1, x2)
            L = _cholesky_or_raise(H11, "NumericalWitnessMap")
            step = -np.linalg.solve(L.T, np.linalg.solve(L, g))
            v0, t = float(self.V.value(x1, x2)), 1.0
            while t > 1e-8 and float(self.V.value(x1 + t * step, x2)) > v0 + 1e-4 * t * g @ step:
                t *= 0.5
            x1 = x1 + t * step
        else:
            g, _ = self.V.gradients(x1, x2)
            if np.max(np.abs(g)) > self.tol * 1e3:
                raise WitnessMapError(
                    f"NumericalWitnessMap: Newton did not converge in {self.max_iterations} "
                    f"iterations (‖∇x1 V‖∞ = {np.max(np.abs(g)):.3e}, tol {self.tol:.1e})"
                )
        H11, _ = self.V.hessians(x1, x2)
        _cholesky_or_raise(H11, "NumericalWitnessMap")
        self._warm = x1.copy()
        return x1

    def jacobian(self, x2):
        x2 = as_vector(x2, self.num_x2, "x2").astype(float)
        x1 = self(x2)
        H11, H12 = self.V.hessians(x1, x2)
        L = _cholesky_or_raise(H11, "NumericalWitnessMap.jacobian")
        return -np.linalg.solve(L.T, np.linalg.solve(L, H12))
