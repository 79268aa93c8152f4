"""Control-affine system descriptions ``ẋ = f0(x) + f1(x) u``, ``y = g(x)`` (Sec. 2).

The callables are written for any scalar type (``float``, ``AutoDiffXd``, symbolic
``Expression``): they take and return numpy arrays and use only arithmetic and ``pydrake.math``
functions, so that gradients can come from autodiff where no analytic gradient is given.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tcbf_drake.core.autodiff import as_vector


@dataclass(frozen=True)
class ControlAffineSystem:
    """A control-affine system Σ: ``ẋ = f0(x) + f1(x) u``, ``y = g(x)``.

    Attributes:
        name: human-readable name.
        num_states: state dimension ``n``.
        num_inputs: input dimension ``m``.
        num_outputs: output dimension ``p`` (Σ1 and Σ2 share the output space ``Y``).
        drift: ``f0(x) -> (n,)``.
        input_matrix: ``f1(x) -> (n, m)``.
        output: ``g(x) -> (p,)``.
    """

    name: str
    num_states: int
    num_inputs: int
    num_outputs: int
    drift: Callable[[np.ndarray], np.ndarray]
    input_matrix: Callable[[np.ndarray], np.ndarray]
    output: Callable[[np.ndarray], np.ndarray]

    def f0(self, x) -> np.ndarray:
        """Drift ``f0(x)``, shape ``(n,)``."""
        x = as_vector(x, self.num_states, f"{self.name} state x")
        return np.asarray(self.drift(x)).reshape(self.num_states)

    def f1(self, x) -> np.ndarray:
        """Input matrix ``f1(x)``, shape ``(n, m)``."""
        x = as_vector(x, self.num_states, f"{self.name} state x")
        return np.asarray(self.input_matrix(x)).reshape(self.num_states, self.num_inputs)

    def f(self, x, u) -> np.ndarray:
        """Vector field ``f(x, u) = f0(x) + f1(x) u``, shape ``(n,)``."""
        u = as_vector(u, self.num_inputs, f"{self.name} input u")
        return self.f0(x) + self.f1(x) @ u

    def g(self, x) -> np.ndarray:
        """Output ``y = g(x)``, shape ``(p,)``."""
        x = as_vector(x, self.num_states, f"{self.name} state x")
        return np.asarray(self.output(x)).reshape(self.num_outputs)


def double_integrator(dim: int = 3) -> ControlAffineSystem:
    """Σ1 of Sec. 4: ``ṗ = v, v̇ = u``, ``x = (p, v) ∈ R^{2·dim}``, ``y = p``."""
    if dim < 1:
        raise ValueError(f"double_integrator: dim must be >= 1, got {dim}")
    B = np.vstack([np.zeros((dim, dim)), np.eye(dim)])

    def drift(x):
        return np.concatenate([x[dim:], np.zeros(dim) * x[0]])

    return ControlAffineSystem(
        name=f"double_integrator_{dim}d",
        num_states=2 * dim,
        num_inputs=dim,
        num_outputs=dim,
        drift=drift,
        input_matrix=lambda x: B,
        output=lambda x: x[:dim],
    )


def single_integrator(dim: int = 2) -> ControlAffineSystem:
    """Single integrator ``ṗ = u``, ``x = p ∈ R^dim``, ``y = p``."""
    if dim < 1:
        raise ValueError(f"single_integrator: dim must be >= 1, got {dim}")
    eye = np.eye(dim)
    return ControlAffineSystem(
        name=f"single_integrator_{dim}d",
        num_states=dim,
        num_inputs=dim,
        num_outputs=dim,
        drift=lambda x: np.zeros(dim) * x[0],
        input_matrix=lambda x: eye,
        output=lambda x: x,
    )
