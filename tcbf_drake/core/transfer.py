"""The transferred barrier ``b2(x2) = b1(Π(x2)) − φ(V(Π(x2), x2))`` (eq. 8) and the
affine rows of the tCBF-QP (eq. 19, Algorithm 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tcbf_drake.core.autodiff import as_vector
from tcbf_drake.core.margins import Margin
from tcbf_drake.core.simulation import SimulationFunction
from tcbf_drake.core.systems import ControlAffineSystem
from tcbf_drake.core.witness import WitnessMap

#: V̄ at or below this is treated as 0 in ∇b2 (a numerical witness map leaves V̄ ≈ 1e-25,
#: where φ'(V̄) of a power-law margin with λ < 1 would be ≈ 1e17).
V_ROUNDOFF = 1e-14


@dataclass(frozen=True)
class TransferEvaluation:
    """Everything Algorithm 1 computes at one concrete state ``x2``.

    Attributes:
        x1_bar: ``Π(x2)`` (n1,).  V_bar: ``V(Π(x2), x2)``.  D_pi: ``DΠ(x2)`` (n1, n2).
        grad_x1_V, grad_x2_V: gradients of V at ``(Π(x2), x2)``.
        phi, dphi: ``φ(V̄)``, ``φ'(V̄)``.
        b1: ``b1(Π(x2))`` (N,).  grad_b1: ``∇b1(Π(x2))`` (N, n1).
        b2: ``b2(x2)`` (N,).  grad_b2: ``∇b2(x2)`` (N, n2).
    """

    x1_bar: np.ndarray
    V_bar: float
    D_pi: np.ndarray
    grad_x1_V: np.ndarray
    grad_x2_V: np.ndarray
    phi: float
    dphi: float
    b1: np.ndarray
    grad_b1: np.ndarray
    b2: np.ndarray
    grad_b2: np.ndarray


class TransferredBarrier:
    """tCBF from Σ1 to Σ2 (Definition 3) with its QP rows.

    Args:
        sigma1, sigma2: the abstract and concrete systems (control-affine).
        V: simulation function from Σ2 to Σ1 (Definition 2).
        witness: the witness map Π (eq. 4).
        interface: ``F(x1, x2, u2) -> u1`` (Definition 2), used by :meth:`mismatch`.
        barrier: abstract barrier with ``value``, ``gradient``, ``alpha`` (α_b).
        phi: margin φ satisfying Assumption 2.
        alpha_e: class-K function of the QP constraint; default ``barrier.alpha`` (for linear
            α_b, the α̃ of Theorem 3 equals α_b).
        r: residual r(V) of Lemma 1 (default ``r ≡ 0``, the H1 case).
    """

    def __init__(
        self,
        sigma1: ControlAffineSystem,
        sigma2: ControlAffineSystem,
        V: SimulationFunction,
        witness: WitnessMap,
        interface: Callable,
        barrier,
        phi: Margin,
        alpha_e: Callable | None = None,
        r: Callable | None = None,
    ):
        if V.num_x1 != sigma1.num_states or V.num_x2 != sigma2.num_states:
            raise ValueError(
                f"TransferredBarrier: V is defined on R^{V.num_x1} x R^{V.num_x2} but Σ1, Σ2 "
                f"have {sigma1.num_states} and {sigma2.num_states} states"
            )
        if witness.num_x1 != sigma1.num_states or witness.num_x2 != sigma2.num_states:
            raise ValueError("TransferredBarrier: witness map dimensions do not match Σ1, Σ2")
        if barrier.num_x1 != sigma1.num_states:
            raise ValueError(
                f"TransferredBarrier: barrier expects x1 of length {barrier.num_x1}, Σ1 has "
                f"{sigma1.num_states}"
            )
        self.sigma1, self.sigma2 = sigma1, sigma2
        self.V, self.witness, self.interface = V, witness, interface
        self.barrier, self.phi = barrier, phi
        self.alpha_e = alpha_e if alpha_e is not None else barrier.alpha
        self.r = r if r is not None else (lambda s: 0.0 * np.asarray(s, dtype=float))

    @property
    def num_constraints(self) -> int:
        return self.barrier.num_constraints

    def evaluate(self, x2) -> TransferEvaluation:
        """Steps 1-4 of Algorithm 1 at ``x2``."""
        x2 = as_vector(x2, self.sigma2.num_states, "x2").astype(float)
        x1 = self.witness(x2)
        D_pi = self.witness.jacobian(x2)
        V_bar = max(float(self.V.value(x1, x2)), 0.0)  # V ≥ 0; clamp round-off below 0
        g1, g2 = self.V.gradients(x1, x2)
        phi = float(self.phi(V_bar))
        dphi = float(self.phi.derivative(V_bar))
        b1 = self.barrier.value(x1)
        grad_b1 = self.barrier.gradient(x1)
        # ∇b2 = DΠᵀ∇b1 − φ'(V̄)(DΠᵀ∇x1V + ∇x2V): the ∇x1V term is kept (Lemma 1 proof) so that
        # approximate optimality of Π is accounted for. φ'(0) may be +∞ (power law, λ<1) while
        # ∇V(Π, x2) = 0 there: the product is taken as 0 when V̄ is at round-off level.
        gV = D_pi.T @ g1 + g2
        dphi_gV = np.zeros_like(gV) if V_bar <= V_ROUNDOFF or not np.any(gV) else dphi * gV
        grad_b2 = grad_b1 @ D_pi - dphi_gV[None, :]
        return TransferEvaluation(
            x1_bar=x1,
            V_bar=V_bar,
            D_pi=D_pi,
            grad_x1_V=g1,
            grad_x2_V=g2,
            phi=phi,
            dphi=dphi,
            b1=b1,
            grad_b1=grad_b1,
            b2=b1 - phi,
            grad_b2=grad_b2,
        )

    def value(self, x2) -> np.ndarray:
        """``b2(x2)`` (eq. 8), shape (N,)."""
        x2 = as_vector(x2, self.sigma2.num_states, "x2").astype(float)
        x1 = self.witness(x2)
        return self.barrier.value(x1) - float(self.phi(max(float(self.V.value(x1, x2)), 0.0)))

    def V_and_b2(self, x2) -> tuple[float, np.ndarray]:
        """``(V̄, b2)`` at one state: ``V̄ = V(Π(x2), x2)`` (clamped at 0) and eq. (8), (N,).
        Instances with a closed form override it (the witness block logs it every tick)."""
        x2 = as_vector(x2, self.sigma2.num_states, "x2").astype(float)
        x1 = self.witness(x2)
        V_bar = max(float(self.V.value(x1, x2)), 0.0)
        return V_bar, np.asarray(self.barrier.value(x1), dtype=float) - float(self.phi(V_bar))

    def values(self, X2) -> np.ndarray:
        """``b2`` at many states: ``X2`` (S, n2) → (S, N). Generic: one :meth:`value` per row;
        instances with a closed form override it with a vectorized one."""
        X2 = np.asarray(X2, dtype=float)
        if X2.ndim != 2 or X2.shape[1] != self.sigma2.num_states:
            raise ValueError(
                f"X2: expected an array of shape (S, {self.sigma2.num_states}), got {X2.shape}"
            )
        return np.array([self.value(x) for x in X2]).reshape(len(X2), -1)

    def gradient(self, x2) -> np.ndarray:
        """``∇b2(x2)`` by the chain rule, shape (N, n2)."""
        return self.evaluate(x2).grad_b2

    def mismatch(self, x2, u2) -> np.ndarray:
        """Dynamics mismatch δ(x2, u2) = DΠ f2(x2, u2) − f1(Π, F(Π, x2, u2)) (Definition 4)."""
        x2 = as_vector(x2, self.sigma2.num_states, "x2").astype(float)
        u2 = as_vector(u2, self.sigma2.num_inputs, "u2").astype(float)
        x1 = self.witness(x2)
        u1 = self.interface(x1, x2, u2)
        return self.witness.jacobian(x2) @ self.sigma2.f(x2, u2) - self.sigma1.f(x1, u1)

    def decay_margin(self, x1, x2, u2) -> float:
        """``−α_V(V) − V̇`` along (f1(x1, F), f2(x2, u2)); ≥ 0 iff the decay inequality (eq. 3)
        of Definition 2 holds at this sample."""
        x1 = as_vector(x1, self.sigma1.num_states, "x1").astype(float)
        x2 = as_vector(x2, self.sigma2.num_states, "x2").astype(float)
        u2 = as_vector(u2, self.sigma2.num_inputs, "u2").astype(float)
        u1 = self.interface(x1, x2, u2)
        g1, g2 = self.V.gradients(x1, x2)
        Vdot = g1 @ self.sigma1.f(x1, u1) + g2 @ self.sigma2.f(x2, u2)
        return float(-self.V.alpha_V(float(self.V.value(x1, x2))) - Vdot)

    def qp_rows(self, x2, evaluation: TransferEvaluation | None = None):
        """Affine rows ``A(x2) u2 ≥ b(x2)`` of the tCBF-QP (eq. 19), one per obstacle.

        ``A = ∇b2ᵀ f2,1(x2)``, ``b = −α_e(b2) + r(V̄) − ∇b2ᵀ f2,0(x2)``, i.e. the row encodes
        ``ḃ2(x2, u2) ≥ −α_e(b2(x2)) + r(V̄)``. Identical to the paper's A, b when
        ``∇x1V(Π, x2) = 0`` (eq. 5); otherwise the ∇x1V term is kept.

        Returns:
            ``(A, b, evaluation)`` with ``A`` (N, m2), ``b`` (N,).
        """
        ev = evaluation if evaluation is not None else self.evaluate(x2)
        x2 = np.asarray(x2, dtype=float).reshape(-1)
        A = ev.grad_b2 @ self.sigma2.f1(x2)
        b = -self.alpha_e(ev.b2) + float(self.r(ev.V_bar)) - ev.grad_b2 @ self.sigma2.f0(x2)
        return A, b, ev
