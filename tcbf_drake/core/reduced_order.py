"""Rows of the abstract CBF condition on Σ1's input, evaluated at the witness ``Π(x2)``:
the *acceleration* (reduced-order-model) formulation of the tCBF-QP.

The paper's filter (eq. 19) solves on the concrete input ``u2``; its rows are
``∇b2ᵀ f2,1(x2) u2 ≥ …``. For the quadrotor only the thrust enters them, so the filter cannot
push the vehicle sideways. This module writes the rows on the *abstract* input ``u1`` instead:
with ``x̄1 = Π(x2)`` and one row per barrier,

    A_i(x2) = ∇b1_i(x̄1)ᵀ f1,1(x̄1),
    b_i(x2) = −α_b(b1_i(x̄1)) − ∇b1_i(x̄1)ᵀ f1,0(x̄1) + ε ‖A_i(x2)‖,

i.e. ``L_f b1 + L_g b1 u1 ≥ −α_b(b1) + ε ‖L_g b1‖`` at ``x̄1`` (Definition 1 on Σ1). The QP
``min ‖u1 − u1_nom‖² s.t. A u1 ≥ b`` is solved for ``u1``, which a system-specific
*realisation* then turns into ``u2`` (for the quadrotor: the geometric attitude map,
:class:`tcbf_drake.safety.formulations.AccelerationFormulation`).

**Where this sits in the paper's framework.** Take the interface ``F`` to be the commanded
abstract input (the QP's solution). For the paper's pair, ``Π(x2) = (p, v)`` and ``V̄ = 0``, so
``b2 = b1 ∘ Π`` (eq. 8 with ``φ(0) = 0``), and the dynamics mismatch of Definition 4 is
``δ = DΠ f2 − f1(Π, u1) = (0, e_a)`` with ``e_a`` the realisation error: the realised minus the
commanded acceleration. Assumption 1 (H2) would ask for ``|∇b1ᵀ δ| ≤ γ(V̄) = γ(0) = 0``,
which the attitude loop cannot give. *Deviation from the paper*: H2 is replaced by the uniform
bound ``|∇b1ᵀ δ| ≤ ε ‖L_g b1‖`` (true whenever ``‖e_a‖ ≤ ε``, since ``∇b1ᵀ δ = L_g b1 · e_a``),
and the bound is compensated in the row (the ``+ ε ‖A_i‖`` term, a robust-CBF tightening).
Then, along the real flight, ``ḃ2 = L_f b1 + L_g b1 (u1 + e_a) ≥ −α_b(b2)`` and ``{b2 ≥ 0}``
is forward invariant. With ``ε`` smaller than ``sup ‖e_a‖`` one gets input-to-state safety
instead: ``b2 ≥ −sup_i ‖L_g b1_i‖ (sup‖e_a‖ − ε) / k`` for ``α_b(s) = k s``. The bound
``‖e_a‖ ≤ ε`` rests on the attitude loop (an assumption outside the paper, measured in flight
and reported on the filter's ``realisation_error`` output).

For the sphere exponential CBF on the double integrator (Sec. 4.2), ``L_g b1_i = 2 d_iᵀ``
with ``d_i = p − c_i``, which is non-zero outside the sphere: every single row is feasible on
``u1 ∈ R³``. :class:`SphereAccelerationRows` is that case in closed form.
"""

from __future__ import annotations

import numpy as np

from tcbf_drake import kernels
from tcbf_drake.core.autodiff import as_vector
from tcbf_drake.core.barriers import SphereExponentialCBF
from tcbf_drake.core.systems import ControlAffineSystem
from tcbf_drake.core.witness import WitnessMap


class AbstractInputRows:
    """Rows ``A(x2) u1 ≥ b(x2)`` of the abstract CBF condition at ``Π(x2)`` (module docstring).

    Args:
        sigma1: the abstract system Σ1 (control-affine).
        barrier: abstract barrier ``b1`` with ``value``, ``gradient``, ``alpha`` (α_b).
        witness: the witness map Π (eq. 4), Σ2 → Σ1.
        epsilon: ε ≥ 0, the bound on ``‖e_a‖`` (units of Σ1's input) compensated in each row.
    """

    def __init__(
        self,
        sigma1: ControlAffineSystem,
        barrier,
        witness: WitnessMap,
        epsilon: float = 0.0,
    ):
        if barrier.num_x1 != sigma1.num_states or witness.num_x1 != sigma1.num_states:
            raise ValueError(
                f"AbstractInputRows: Σ1 has {sigma1.num_states} states, the barrier expects "
                f"{barrier.num_x1} and the witness map gives {witness.num_x1}"
            )
        if not (np.isfinite(epsilon) and epsilon >= 0):
            raise ValueError(f"AbstractInputRows: epsilon must be finite and >= 0, got {epsilon}")
        self.sigma1, self.barrier, self.witness = sigma1, barrier, witness
        self.epsilon = float(epsilon)

    @property
    def num_constraints(self) -> int:
        return self.barrier.num_constraints

    @property
    def num_inputs(self) -> int:
        """Dimension of the QP's decision variable ``u1``."""
        return self.sigma1.num_inputs

    @property
    def num_x2(self) -> int:
        return self.witness.num_x2

    def rows(self, x2):
        """``(A, b, b1)``: ``A`` (N, m1), ``b`` (N,), and ``b1(Π(x2))`` (N,) (= ``b2`` when
        ``V̄ = 0``, as for the paper's pair)."""
        x2 = as_vector(x2, self.num_x2, "x2").astype(float)
        x1 = np.asarray(self.witness(x2), dtype=float)
        b1 = np.asarray(self.barrier.value(x1), dtype=float)
        grad = np.asarray(self.barrier.gradient(x1), dtype=float)
        A = grad @ self.sigma1.f1(x1)
        b = -np.asarray(self.barrier.alpha(b1), dtype=float) - grad @ self.sigma1.f0(x1)
        if self.epsilon:
            b = b + self.epsilon * np.linalg.norm(A, axis=1)
        return A, b, b1


class SphereAccelerationRows(AbstractInputRows):
    """:class:`AbstractInputRows` for the paper's pair in closed form: Σ1 the 3D double
    integrator, ``Π(x2) = (p, v) = x2[0:6]``, ``b1`` the sphere exponential CBF (Sec. 4.2).

    With ``d_i = p − c_i``, ``b1_i = 2 d_i·v + k_b1 (‖d_i‖² − ρ_i²)`` and ``α_b(s) = k_b2 s``:

    ``A_i = 2 d_iᵀ``,  ``b_i = −k_b2 b1_i − 2‖v‖² − 2 k_b1 d_i·v + 2 ε ‖d_i‖``.

    The decision variable is the abstract input ``u1 = a`` [m/s²], the total acceleration
    (gravity included): ``a = (f/m) R e3 − g e3`` when realised exactly.

    Args:
        sigma1: the abstract system Σ1 (the 3D double integrator).
        barrier: a :class:`SphereExponentialCBF` on ``x1 ∈ R⁶``.
        witness: the witness map ``x2 ↦ x2[0:6]`` (any :class:`WitnessMap` that is it).
        epsilon: ε [m/s²] ≥ 0.
    """

    def __init__(self, sigma1, barrier: SphereExponentialCBF, witness, epsilon: float = 0.0):
        if not isinstance(barrier, SphereExponentialCBF) or barrier.dim != 3:
            raise TypeError(
                "SphereAccelerationRows: expected a 3D SphereExponentialCBF, got "
                f"{type(barrier).__name__}"
            )
        super().__init__(sigma1, barrier, witness, epsilon)
        self._c = barrier.centers
        self._rho2 = barrier.radii**2
        self._k1, self._k2 = barrier.k_b1, barrier.k_b2

    def rows(self, x2):
        """``(A, b, b1)`` in closed form (class docstring); equals the generic rows (tested)."""
        x2 = np.asarray(x2, dtype=float)
        if x2.ndim != 1 or x2.shape[0] != self.num_x2:
            raise ValueError(f"x2: expected a vector of length {self.num_x2}, got {x2.shape}")
        if kernels.ENABLED:
            N = len(self._rho2)
            A, b, b1 = np.empty((N, 3)), np.empty(N), np.empty(N)
            kernels.sphere_acceleration_rows(
                x2, self._c, self._rho2, self._k1, self._k2, self.epsilon, A, b, b1
            )
            return A, b, b1
        p, v = x2[0:3], x2[3:6]
        d = p - self._c
        dv = d @ v
        dd = np.einsum("ij,ij->i", d, d)
        b1 = 2.0 * dv + self._k1 * (dd - self._rho2)
        b = -self._k2 * b1 - 2.0 * (v @ v) - (2.0 * self._k1) * dv
        if self.epsilon:
            b = b + (2.0 * self.epsilon) * np.sqrt(dd)
        return 2.0 * d, b, b1


class ShapeAccelerationRows:
    """The acceleration formulation's rows for spheres *and* the other shapes of
    :mod:`tcbf_drake.core.shapes` (boxes, cylinders, capsules, ellipsoids, half-spaces, mesh
    hulls; static or moving): the sphere rows of :class:`SphereAccelerationRows`, then one row
    per shape from its signed distance.

    **The shape rows.** For a shape with signed distance ``s(p, t)`` to its inflated surface,
    outward normal ``n``, the velocity ``v_o`` of a moving one (``w = v − v_o``, the approach
    speed ``u = −n·w``) and the curvature term ``κ = wᵀ H w ≥ 0`` (``H = ∇²s``, (S1) of
    :mod:`tcbf_drake.core.shapes`), the second-order exponential CBF on ``s`` (the sphere rows'
    ``b1`` is the same construction on ``‖d‖² − ρ²``):

        ψ1 = ṡ + k_b1 s = −u + k_b1 s,      ψ̇1 = n·a + κ − k_b1 u  (v̇ = a, v̇_o = 0),

    and the condition ``ψ̇1 ≥ −k_b2 ψ1``, tightened by ``ε`` for an acceleration realised with an
    error ``‖e_a‖ ≤ ε`` (``∇_a ψ̇1 = n``, a unit vector):

        A = nᵀ,     b = −κ + (k_b1 + k_b2) u − k_b1 k_b2 s + ε.

    ``b1`` reports ``ψ1`` [m/s] for these rows (the sphere rows' is in m²/s); each keeps its
    own zero level set: ``ψ1 ≥ 0`` and ``s(0) ≥ 0`` give ``s ≥ 0`` (Sec. 4.2's argument for
    the sphere, with ``s`` in place of ``‖d‖² − ρ²``). The ellipsoid's ``κ`` is its lower
    bound 0 (:mod:`tcbf_drake.core.shapes`): its row asks for at least the exact one's
    acceleration away. Where ``s`` is not smooth (a box's edges
    and corners, a hull's vertices) the nearest feature's distance is used, a lower bound of
    the distance to the whole shape near the feature (as for the braking rows,
    :mod:`tcbf_drake.core.braking`). A moving shape's rows depend on the time: ``rows(x2, t)``.
    Like the sphere rows, these are valid for ``a ∈ R³`` only: the bounded thrust vector is
    the ``braking`` formulation's job.

    Args:
        spheres: the :class:`SphereAccelerationRows` (its ``k_b1``, ``k_b2``, ``ε`` are used).
        shapes: a :class:`~tcbf_drake.core.shapes.ShapeSet`, its inflation included.
    """

    def __init__(self, spheres: SphereAccelerationRows, shapes):
        if not isinstance(spheres, SphereAccelerationRows):
            raise TypeError(
                f"ShapeAccelerationRows: expected SphereAccelerationRows, got "
                f"{type(spheres).__name__}"
            )
        self.spheres, self.shapes = spheres, shapes
        self.sigma1, self.barrier, self.witness = spheres.sigma1, spheres.barrier, spheres.witness
        self.epsilon = spheres.epsilon
        self._k1, self._k2 = spheres._k1, spheres._k2

    @property
    def num_constraints(self) -> int:
        return self.spheres.num_constraints + len(self.shapes)

    @property
    def num_inputs(self) -> int:
        return 3

    @property
    def num_x2(self) -> int:
        return self.spheres.num_x2

    @property
    def time_varying(self) -> bool:
        """Whether a shape moves (the rows then read the time)."""
        return bool(self.shapes.moving)

    def rows(self, x2, t=0.0):
        """``(A, b, b1)``: the sphere rows, then the shapes' at time ``t`` [s] (class
        docstring)."""
        A0, b0, c0 = self.spheres.rows(x2)
        x2 = np.asarray(x2, dtype=float)
        s, n, u, kap = self.shapes.geometry(x2[0:3], x2[3:6], 0.0 if t is None else t)
        k1, k2 = self._k1, self._k2
        b = -kap + (k1 + k2) * u - (k1 * k2) * s + self.epsilon
        return np.vstack([A0, n]), np.concatenate([b0, b]), np.concatenate([c0, k1 * s - u])
