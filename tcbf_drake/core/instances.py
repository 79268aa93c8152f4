"""Concrete transfer instances.

* :func:`paper_instance` — Sec. 4: Σ1 the 3D double integrator, Σ2 the quadrotor with input
  ``u2 = (f, M)``, interface ``F = (f/m) R e3 − g e3 + Kp e_p + Kv e_v``, ``V = zᵀPz``,
  ``Π(x2) = (p2, v2)``, ``δ ≡ 0``, φ from Prop. 1 with ``r ≡ 0``, one exponential CBF per
  obstacle.
* :func:`unicycle_instance` — a second pair that is not the paper's: Σ1 a planar single
  integrator, Σ2 a unicycle ``(x, y, θ)`` with ``u2 = (v, ω)``, tracked through its look-ahead
  point ``q(x2) = (x, y) + ℓ (cos θ, sin θ)``; ``V = ‖x1 − q(x2)‖²``, ``Π = q``,
  ``F(x1, x2, u2) = Jq(θ) u2 − k (x1 − q(x2))`` so that ``V̇ = −2kV`` and ``δ ≡ 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcbf_drake import kernels
from tcbf_drake.core.barriers import SphereDistanceCBF, SphereExponentialCBF
from tcbf_drake.core.margins import Margin, Prop1Margin
from tcbf_drake.core.simulation import LyapunovSimulationFunction, UserSimulationFunction
from tcbf_drake.core.systems import ControlAffineSystem, double_integrator, single_integrator
from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.core.witness import ClosedFormWitnessMap
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams


def quadrotor_thrust_moment_system(params: QuadrotorParams) -> ControlAffineSystem:
    """Σ2 of Sec. 4 as a control-affine system in ``u2 = (f, M)`` (any scalar type).

    ``f0 = (v, −g e3, R[Ω]∧, −J⁻¹(Ω × JΩ))``; ``f1`` maps ``f`` to ``R e3 / m`` in ``v̇`` and
    ``M`` to ``J⁻¹ M`` in ``Ω̇``.
    """
    m, g, J = params.mass, params.gravity, params.J
    Jinv = np.linalg.inv(J)

    def drift(x):
        v, Rm, w = x[qs.V], x[qs.R].reshape(3, 3), x[qs.W]
        return np.concatenate(
            [
                v,
                np.array([0.0, 0.0, -g]) + 0 * v,
                (Rm @ qs.hat(w)).reshape(9),
                -Jinv @ qs.cross(w, J @ w),
            ]
        )

    def input_matrix(x):
        B = np.zeros((qs.NUM_STATES, 4), dtype=np.asarray(x).dtype)
        B[3:6, 0] = x[qs.BODY_Z] / m
        B[15:18, 1:4] = Jinv
        return B

    return ControlAffineSystem(
        name="quadrotor_thrust_moment",
        num_states=qs.NUM_STATES,
        num_inputs=4,
        num_outputs=3,
        drift=drift,
        input_matrix=input_matrix,
        output=lambda x: x[qs.P],
    )


@dataclass
class TransferGains:
    """Design parameters of the paper's instance.

    Attributes:
        Kp, Kv: interface gains [1/s², 1/s] (scalars mean ``k·I₃``); 𝔸 must be Hurwitz.
        Q: Lyapunov weight (scalar means ``q·I₆``).
        k_b1, k_b2: exponential-CBF gains [1/s].
        eta, s0: anchor of the margin, φ(s0) = η (Theorem 2).
    """

    Kp: float = 4.0
    Kv: float = 4.0
    Q: float = 1.0
    k_b1: float = 1.5
    k_b2: float = 3.0
    eta: float = 0.5
    s0: float = 1.0


def paper_instance(
    params: QuadrotorParams,
    centers,
    inflated_radii,
    gains: TransferGains | None = None,
    phi: Margin | None = None,
) -> TransferredBarrier:
    """The tCBF of the paper's experiment (Sec. 4.1-4.2). See module docstring.

    Args:
        params: quadrotor parameters (m, g, J).
        centers: (N, 3) obstacle centres [m].  inflated_radii: (N,) ρ_i [m].
        gains: :class:`TransferGains` (default: its defaults).
        phi: margin override (default Prop. 1, r ≡ 0:
            φ(s) = η (s/s0)^λ, λ = k_b2 λmax(P)/λmin(Q)).
    """
    sigma1 = double_integrator(3)
    sigma2 = quadrotor_thrust_moment_system(params)
    H = np.zeros((6, qs.NUM_STATES))
    H[:6, :6] = np.eye(6)
    gains = gains or TransferGains()
    V = LyapunovSimulationFunction(gains.Kp, gains.Kv, gains.Q, H, dim=3)
    witness = ClosedFormWitnessMap(lambda x2: x2[:6], 6, qs.NUM_STATES, jacobian_fn=lambda x2: H)
    m, g = params.mass, params.gravity
    Kp, Kv = V.Kp, V.Kv

    def interface(x1, x2, u2):
        e_p, e_v = x2[qs.P] - x1[:3], x2[qs.V] - x1[3:]
        return (u2[0] / m) * x2[qs.BODY_Z] - np.array([0.0, 0.0, g]) + Kp @ e_p + Kv @ e_v

    barrier = SphereExponentialCBF(centers, inflated_radii, gains.k_b1, gains.k_b2)
    if phi is None:
        phi = Prop1Margin(c_b=gains.k_b2, c_V=V.c_V, eta=gains.eta, s0=gains.s0)
    return PaperTransferredBarrier(
        sigma1, sigma2, V, witness, interface, barrier, phi, params=params
    )


class PaperTransferredBarrier(TransferredBarrier):
    """The paper's instance with a vectorized closed form of its QP rows.

    With ``Π(x2) = (p, v)`` the error ``z`` vanishes, so ``V(Π(x2), x2) = 0``,
    ``∇V(Π(x2), x2) = 0`` and ``φ(0) = 0``: ``b2 = b1(p, v)`` and, with ``d_i = p − c_i``,

    ``A_i = (2 d_i·R e3 / m, 0, 0, 0)``,
    ``b_i = −k_b2 b1_i − (2v + 2k_b1 d_i)·v + 2 g d_i,z + r(0)``.

    :meth:`fast_qp_rows` evaluates this in a few vectorized operations; it equals the generic
    :meth:`TransferredBarrier.qp_rows` (tested), which stays available.
    """

    def __init__(self, *args, params: QuadrotorParams, **kwargs):
        super().__init__(*args, **kwargs)
        self._m, self._g = params.mass, params.gravity
        self._c = self.barrier.centers
        self._rho2 = self.barrier.radii**2
        self._k1, self._k2 = self.barrier.k_b1, self.barrier.k_b2
        self._r0 = float(self.r(0.0))  # r(V̄) with V̄ = 0
        self._phi0 = float(self.phi(0.0))  # φ(V̄) with V̄ = 0 (0 for φ ∈ K∞)
        self._linear_alpha = self.alpha_e == self.barrier.alpha  # α_e(s) = k_b2 s

    def values(self, X2) -> np.ndarray:
        """``b2 = b1(p, v) − φ(0)`` at many states ``X2`` (S, 18) → (S, N), vectorized (equal to
        the generic :meth:`TransferredBarrier.values`, tested)."""
        X2 = np.asarray(X2, dtype=float)
        if X2.ndim != 2 or X2.shape[1] != qs.NUM_STATES:
            raise ValueError(f"X2: expected an array of shape (S, 18), got {X2.shape}")
        D = X2[:, None, 0:3] - self._c[None]
        dv = np.einsum("snk,sk->sn", D, X2[:, 3:6])
        return 2.0 * dv + self._k1 * (np.einsum("snk,snk->sn", D, D) - self._rho2) - self._phi0

    def V_and_b2(self, x2) -> tuple[float, np.ndarray]:
        """``(0, b2)``: the exact witness gives ``V̄ = 0``; ``b2`` in closed form (equal to the
        generic :meth:`TransferredBarrier.V_and_b2`, tested)."""
        x2 = np.asarray(x2, dtype=float)
        if x2.shape != (qs.NUM_STATES,):
            raise ValueError(f"x2: expected a vector of length 18, got shape {x2.shape}")
        if kernels.ENABLED:
            return 0.0, kernels.sphere_b2(
                x2, self._c, self._rho2, self._k1, self._phi0, np.empty(len(self._rho2))
            )
        return 0.0, self.values(x2[None])[0]

    def fast_qp_rows(self, x2):
        """``(A, b, b2)`` of eq. (19) for the paper's instance (see class docstring)."""
        x2 = np.asarray(x2, dtype=float)
        if x2.shape != (qs.NUM_STATES,):
            raise ValueError(f"x2: expected a vector of length 18, got shape {x2.shape}")
        p, v, z = x2[0:3], x2[3:6], x2[qs.BODY_Z]
        d = p - self._c
        dv = d @ v
        b1 = 2.0 * dv + self._k1 * (np.einsum("ij,ij->i", d, d) - self._rho2)
        b2 = b1 - self._phi0
        A = np.zeros((len(b1), 4))
        A[:, 0] = (2.0 / self._m) * (d @ z)
        alpha = self._k2 * b2 if self._linear_alpha else self.alpha_e(b2)
        b = (self._r0 - 2.0 * (v @ v)) - alpha - (2.0 * self._k1) * dv + (2.0 * self._g) * d[:, 2]
        return A, b, b2

    def shape_qp_rows(self, x2, shapes, t: float = 0.0):
        """``(A, b, b2)`` of eq. (19) for the other shapes of
        :mod:`tcbf_drake.core.shapes` (boxes, cylinders, capsules, ellipsoids, half-spaces,
        mesh hulls; static or moving) at time ``t`` [s], one row per shape of ``shapes`` (a
        :class:`~tcbf_drake.core.shapes.ShapeSet`, its inflation included).

        Σ1's barrier of a shape is Sec. 4.2's exponential CBF with the signed distance ``s(p,
        t)`` to the inflated surface in place of ``‖p − c‖² − ρ²``: ``b1 = ṡ + k_b1 s = −u +
        k_b1 s`` [m/s], with the outward normal ``n``, the shape's velocity ``v_o``, the
        approach speed ``u = −n·(v − v_o)`` and the curvature term ``κ = wᵀ(∇²s)w ≥ 0``
        (``w = v − v_o``). As for the spheres, ``Π(x2) = (p, v)`` gives ``V̄ = 0`` and ``b2 =
        b1(p, v) − φ(0)`` (eq. 8), and along Σ2 (``ṗ = v``, ``v̇ = (f/m) R e3 − g e3``,
        ``v̇_o = 0``) ``ḃ2 = (n·R e3/m) f − g n_z + κ − k_b1 u``, so the row
        ``ḃ2 ≥ −α_e(b2) + r(0)`` is

        ``A = (n·R e3/m, 0, 0, 0)``,  ``b = −α_e(b2) + r(0) + g n_z − κ + k_b1 u``.

        The ellipsoid's ``κ`` is its lower bound 0 and, where ``s`` is not smooth (a box's
        edges and corners, a hull's vertices), the nearest feature's distance is used
        (:class:`~tcbf_drake.core.reduced_order.ShapeAccelerationRows`, which writes the same
        barrier on ``a``): each row asks for at least the exact one's push away. Checked
        against a finite-difference derivative along Σ2 (tests/test_shapes_paper.py)."""
        x2 = np.asarray(x2, dtype=float)
        if x2.shape != (qs.NUM_STATES,):
            raise ValueError(f"x2: expected a vector of length 18, got shape {x2.shape}")
        s, n, u, kap = shapes.geometry(x2[0:3], x2[3:6], t)
        b2 = self._k1 * s - u - self._phi0
        A = np.zeros((len(s), 4))
        A[:, 0] = (n @ x2[qs.BODY_Z]) / self._m
        alpha = self._k2 * b2 if self._linear_alpha else self.alpha_e(b2)
        b = (self._r0 - alpha) + self._g * n[:, 2] - kap + self._k1 * u
        return A, b, b2


def unicycle_system(lookahead: float = 0.2) -> ControlAffineSystem:
    """Unicycle ``ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω``; ``x2 = (x, y, θ)``, ``u2 = (v, ω)``.

    Output ``y2 = q(x2) = (x, y) + ℓ (cos θ, sin θ)``, the look-ahead point (so that the
    output bound of Definition 2 holds with γ(0) = 0; obstacles should be inflated by ℓ
    if the body origin must stay clear as well).
    """
    from pydrake.math import cos, sin

    def input_matrix(x):
        return np.array([[cos(x[2]), 0 * x[2]], [sin(x[2]), 0 * x[2]], [0 * x[2], 1 + 0 * x[2]]])

    return ControlAffineSystem(
        name="unicycle",
        num_states=3,
        num_inputs=2,
        num_outputs=2,
        drift=lambda x: np.zeros(3) * x[0],
        input_matrix=input_matrix,
        output=lambda x: np.array([x[0] + lookahead * cos(x[2]), x[1] + lookahead * sin(x[2])]),
    )


def unicycle_instance(
    centers,
    inflated_radii,
    lookahead: float = 0.2,
    k_track: float = 2.0,
    k_b: float = 1.0,
    eta: float = 0.1,
    s0: float = 1.0,
) -> TransferredBarrier:
    """Single integrator → unicycle through the look-ahead point (see module docstring).

    Args:
        centers: (N, 2) obstacle centres [m].  inflated_radii: (N,) [m].
        lookahead: ℓ [m] > 0.  k_track: interface gain k [1/s] (α_V(s) = 2k s).
        k_b: α_b(s) = k_b s for ``b1 = ‖p − c‖² − ρ²``.  eta, s0: margin anchor.
    """
    from pydrake.math import cos, sin

    if lookahead <= 0 or k_track <= 0:
        raise ValueError(
            f"unicycle_instance: lookahead and k_track must be > 0, got {lookahead}, {k_track}"
        )
    ell, k = float(lookahead), float(k_track)

    def q(x2):
        return np.array([x2[0] + ell * cos(x2[2]), x2[1] + ell * sin(x2[2])])

    def Jq(x2):
        return np.array([[cos(x2[2]), -ell * sin(x2[2])], [sin(x2[2]), ell * cos(x2[2])]])

    def V_fn(x1, x2):
        e = x1 - q(x2)
        return e @ e

    V = UserSimulationFunction(
        V_fn,
        2,
        3,
        alpha_V=lambda s: 2 * k * np.asarray(s, dtype=float),
        gamma=lambda s: np.sqrt(np.asarray(s, dtype=float)),
    )
    witness = ClosedFormWitnessMap(q, 2, 3)

    def interface(x1, x2, u2):
        return Jq(x2) @ np.asarray(u2) - k * (np.asarray(x1) - q(x2))

    barrier = SphereDistanceCBF(centers, inflated_radii, k_b)
    phi = Prop1Margin(c_b=k_b, c_V=2 * k, eta=eta, s0=s0)
    return TransferredBarrier(
        single_integrator(2), unicycle_system(ell), V, witness, interface, barrier, phi
    )
