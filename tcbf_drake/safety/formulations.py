"""Formulations of the tCBF-QP: which variable the QP solves for, its rows, its input set, and
how its solution becomes the concrete input ``u2``.

A formulation is what :class:`tcbf_drake.safety.filter.TcbfFilter` solves each tick:

    w* = argmin_w ‖w − w_nom‖²   s.t.   A(x2) w ≥ b(x2),   G w ≤ h,

then ``u2 = realise(x2, u_nom, w_nom, w*)``. When ``w_nom`` already meets every row and the input
set, the filter returns ``u_nom`` itself (bit for bit).

================  ==============================  ==========================================
name              decision ``w``                  rows
================  ==============================  ==========================================
``paper``         ``u2 = (f, M)`` [N, N m]        eq. (19) of the transferred barrier ``b2``
                                                  (:class:`PaperFormulation`)
``acceleration``  ``u1 = a`` [m/s²]               abstract CBF condition at ``Π(x2)``, tightened
                                                  by ``ε`` (:mod:`tcbf_drake.core.reduced_order`;
                                                  :class:`AccelerationFormulation`)
``backstep``      ``u2 = (f, M)`` [N, N m]        the backstepped barrier ``b3`` through the
                                                  thrust and attitude dynamics, valid by
                                                  construction (:mod:`tcbf_drake.core.backstep`;
                                                  :class:`BackstepFormulation`)
``braking``       ``u1 = a`` [m/s²]               the braking-distance barrier, valid under the
  (default)                                       bounded thrust vector, with the floor; the
                                                  filter owns the realisation
                                                  (:mod:`tcbf_drake.safety.braking`)
================  ==============================  ==========================================

The protocol is :class:`tcbf_drake.safety.protocol.Formulation` (every member the filter
reads, with the optional abilities' defaults in
:class:`~tcbf_drake.safety.protocol.FormulationDefaults`, which every formulation here
inherits). In short:

* ``rows(x2) -> (A, b, barrier)``: barrier values are what the filter reports as ``b2``;
* ``nominal(x2, u_nom, w_nom_or_None) -> w_nom``; ``adjust_nominal(x2, w_nom, A, b, a_nom)
  -> w_nom`` (called only when ``w_nom`` violates a row);
* ``realise(x2, u_nom, w_nom, w) -> (u2, realisation_error)`` and
  ``error_of(x2, u2, w) -> realisation_error`` (for ``u2 = u_nom`` passed through);
* ``uses_previous_input = True`` with ``initial_input`` (``num_u2``): the rows depend on the
  input applied at the previous tick (a dynamic extension); the filter then calls
  ``rows(x2, u_prev)`` with the ``u2`` it applied last and keeps it in its discrete state;
* ``memory_size = k`` with ``initial_memory`` (k) and
  ``finish(x2, u_nom, w_nom, w, rows_met, memory, A, b, target) -> (u2, error, memory,
  passed)``: a formulation that owns its realisation and keeps a memory between ticks (the
  braking formulation's engagement weight); the filter keeps the memory as the last telemetry
  entry, passes it to ``adjust_nominal(..., u_nom=, memory=)`` and ``finish``, and returns
  ``u_nom`` bit for bit only when ``finish`` says ``passed``;
* ``rows_and_correction(x2, u_prev) -> (A, b, barrier, correction)``, with
  ``correction(w) -> (g, ∇g)`` a concave condition ``g(w) ≥ 0`` per row that the first-order
  rows relax: the filter then adds tangent cuts ``g(w_k) + ∇g(w_k)(w − w_k) ≥ 0`` at its
  solution until ``g ≥ −residual_tol`` (Kelley's cutting planes; each cut keeps the exact set).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tcbf_drake import kernels
from tcbf_drake.core.backstep import BackstepBarrier
from tcbf_drake.core.reduced_order import AbstractInputRows, SphereAccelerationRows
from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.safety.protocol import FormulationDefaults
from tcbf_drake.safety.registry import BUILTIN_FORMULATIONS

#: Names of the shipped formulations (:data:`tcbf_drake.safety.registry.BUILTIN_FORMULATIONS`;
#: :func:`~tcbf_drake.safety.registry.formulation_names` lists the registered ones too).
FORMULATIONS = BUILTIN_FORMULATIONS
#: The default formulation: safe with any nominal controller (:mod:`tcbf_drake.safety.braking`).
DEFAULT_FORMULATION = "braking"
#: Default ε [m/s²] of the acceleration formulation (see :class:`AccelerationFormulation`).
DEFAULT_EPSILON = 0.1
#: Default thrust weight κ [m] of the backstep formulation's cost (see BackstepFormulation).
DEFAULT_THRUST_WEIGHT = 30.0
#: Default κ of the acceleration formulation's deadlock breaking.
DEFAULT_CIRCULATION = 0.5


class PaperFormulation(FormulationDefaults):
    """The paper's tCBF-QP (Algorithm 1, eq. 19): the QP solves for ``u2`` directly.

    Args:
        transfer: the transferred barrier (supplies ``fast_qp_rows`` or ``qp_rows``).
        G, h: optional input polytope ``G u2 ≤ h`` (e.g. :func:`~tcbf_drake.safety.filter.
            rotor_polytope`).  vertices: its vertices, for exact row pruning.
        shapes: optional :class:`~tcbf_drake.core.shapes.ShapeSet` (inflation included) of
            the obstacles that are not static spheres; their rows follow the transfer's
            (:meth:`~tcbf_drake.core.instances.PaperTransferredBarrier.shape_qp_rows`, the
            paper's instance only). With a moving shape the rows read the time
            (:attr:`time_varying`).
    """

    name = "paper"
    nominal_input_size = 0

    def __init__(self, transfer: TransferredBarrier, G=None, h=None, vertices=None, shapes=None):
        from tcbf_drake.core.instances import PaperTransferredBarrier

        if shapes is not None and len(shapes) and not isinstance(transfer, PaperTransferredBarrier):
            raise TypeError(
                "PaperFormulation: shapes need the paper's instance (PaperTransferredBarrier, "
                f"its closed-form rows), got a {type(transfer).__name__}"
            )
        self.transfer = transfer
        self.shapes = shapes if shapes is not None and len(shapes) else None
        self.num_x2 = transfer.sigma2.num_states
        self.num_u2 = self.num_decision = transfer.sigma2.num_inputs
        self.num_rows = transfer.num_constraints + (len(self.shapes) if self.shapes else 0)
        self.G, self.h, self.vertices = G, h, vertices

    @property
    def time_varying(self) -> bool:
        """Whether the rows depend on time (a moving shape): the filter then passes ``t``."""
        return bool(self.shapes is not None and self.shapes.moving)

    def rows(self, x2, t=None):
        """``(A, b, b2)``: the transfer's vectorized rows when it has them, else ``qp_rows``;
        then the shapes' rows at the time ``t`` [s]."""
        fast = getattr(self.transfer, "fast_qp_rows", None)
        if fast is not None:
            A, b, b2 = fast(x2)
        else:
            A, b, ev = self.transfer.qp_rows(x2)
            b2 = np.asarray(ev.b2, dtype=float)
        if self.shapes is None:
            return A, b, b2
        As, bs, cs = self.transfer.shape_qp_rows(x2, self.shapes, 0.0 if t is None else t)
        return np.vstack([A, As]), np.concatenate([b, bs]), np.concatenate([b2, cs])

    def kernel_tick_data(self):
        """``("paper", (centers, ρ², k_b1, k_b2, r(0), φ(0), m, g))`` for
        :func:`tcbf_drake.kernels.paper_tick` (the paper's instance with a linear ``α_e`` and
        spheres only), or ``None`` (then the filter runs its general path)."""
        from tcbf_drake.core.instances import PaperTransferredBarrier

        t = self.transfer
        if self.shapes is not None or not (
            isinstance(t, PaperTransferredBarrier) and t._linear_alpha
        ):
            return None
        return "paper", (
            np.ascontiguousarray(t._c, dtype=float),
            np.ascontiguousarray(t._rho2, dtype=float),
            float(t._k1),
            float(t._k2),
            t._r0,
            t._phi0,
            float(t._m),
            float(t._g),
        )

    def nominal(self, x2, u_nom, w_nom=None):
        return u_nom

    def realise(self, x2, u_nom, w_nom, w):
        return w, 0.0

    def error_of(self, x2, u2, w) -> float:
        """Realisation error of ``u2`` against the decision ``w``: 0 here (``u2 = w``)."""
        return 0.0


@dataclass(frozen=True)
class ThrustVectorSet:
    """The achievable thrust-vector set of the acceleration formulation, on ``w = a + g e3``
    [m/s²] (specific thrust): ``w_z ≥ floor_fraction · g``, tilt of ``w`` from ``e3`` at most
    ``max_tilt_deg``, ``‖w‖ ≤ thrust_fraction · f_max / m``.

    The cone and the ball are not polyhedra; the QP uses the convex hull of points on the
    boundary of the true set (``azimuths`` around the axis; the floor ring, the ring where the
    cone meets the ball, and the apex ``‖w‖ = w_max`` on the axis), an *inner* approximation:
    every point of the hull is achievable. Its facets come from SciPy's ``ConvexHull``.
    ``thrust_fraction < 1`` leaves rotor headroom for the attitude moments.
    """

    floor_fraction: float = 0.25
    max_tilt_deg: float = 45.0
    thrust_fraction: float = 0.8
    azimuths: int = 8

    def polytope(self, mass: float, gravity: float, max_thrust: float):
        """``(G, h, vertices)`` on ``a`` [m/s²] (``G a ≤ h``, unit-norm rows)."""
        from scipy.spatial import ConvexHull

        w_max = self.thrust_fraction * max_thrust / mass
        w_floor = self.floor_fraction * gravity
        th = math.radians(self.max_tilt_deg)
        if not (0 < th < math.pi / 2 and 0 < w_floor < w_max * math.cos(th)):
            raise ValueError(
                "ThrustVectorSet: need 0 < max_tilt_deg < 90 and floor_fraction·g < "
                f"thrust_fraction·f_max/m·cos(tilt); got tilt {self.max_tilt_deg}°, floor "
                f"{w_floor:.3g} m/s², ceiling {w_max:.3g} m/s²"
            )
        az = 2 * np.pi * np.arange(self.azimuths) / self.azimuths
        ring = np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=1)
        e3 = np.array([0.0, 0.0, 1.0])
        floor_ring = w_floor * (e3 + math.tan(th) * ring)
        top_ring = w_max * (math.cos(th) * e3 + math.sin(th) * ring)
        pts = np.vstack([floor_ring, top_ring, w_max * e3[None]])
        hull = ConvexHull(pts)
        eq = np.unique(np.round(hull.equations, 12), axis=0)  # coplanar triangles → one facet
        G, h = eq[:, :3], -eq[:, 3]
        G, h = G / np.linalg.norm(G, axis=1)[:, None], h / np.linalg.norm(G, axis=1)
        # on a = w − g e3: G w ≤ h  ⇔  G a ≤ h − g G e3
        return G, h - gravity * G[:, 2], pts[hull.vertices] - gravity * e3


def circulation_push(a_nom, v, k_b1, kappa, normals, corrections, slide=0.0, release=0.0, turn=1.0):
    """The deadlock-breaking push (:class:`AccelerationFormulation`): for each obstacle row
    with outward unit normal ``n_i`` and correction ``c_i > 0`` [m/s²] that ``a_nom`` needs,
    ``κ c_i max(0, 1 − ‖τ_i‖/(κ c_i)) (e3 × n_i)`` with the tangential drive
    ``τ_i = (I − n_i n_iᵀ)(a_nom + k_b1 v)``; returns the sum [m/s²] (3,).

    With ``slide`` [m/s] > 0 (a fleet's pair rows, :mod:`tcbf_drake.fleet`) the rows get one
    push for all of them, a roundabout: with the drive ``d = a_nom + k_b1 v``, the mean normal
    ``n̄ ∝ Σ c_i n_i`` and the circulation ``t̄ ∝ Σ c_i t̂_i`` (``t̂_i = e3 × n_i/‖e3 × n_i‖``),
    the push ``−min(0, d·n̄) n̄ + max(0, k_b1 slide − d·t̄) t̄`` takes the drive into the
    neighbours out of the target and drives the circulation, so that along ``t̄`` the target
    obeys ``v̇ ≈ k_b1 (slide − v)`` while the rows are violated. Measured: with the obstacles'
    push (which weakens under the nominal's pull) four vehicles aimed at one point stop in a
    ring around it; without taking the inward drive out, the QP's projection of a target
    still pulling 8 m/s² inward left them at rest too; summed row by row, the cancellation
    counted the opposing drive once per row (a 7 m/s² target, a 58° tilt and a vehicle flown
    into a sphere).

    With ``release`` [m/s] > 0 (with ``slide``) the push also drives the speed away from the
    neighbours, along the horizontal part ``n̄_h`` of the mean normal, up to ``release``:
    ``+ k_b1 max(0, release − v·n̄_h) n̄_h``. A ring of vehicles at the pair separation cannot
    turn: each one's row with the neighbour ahead forbids any approach, whatever that
    neighbour does (it knows its velocity, not its acceleration); the ring must widen first.
    Measured (16 vehicles swapping across a circle): without it they stopped in a ring 0.69 m
    apart and none arrived; with 0.3 m/s the ring widened to 0.70 m and still stood; with
    0.6 m/s every vehicle arrived (with spheres near the crossing it also flew more SE(3)
    vehicles into them: ``BrakingGains.pair_release_speed``).

    ``turn`` (with ``slide``) is the roundabout's sense: +1 along ``t̄`` (counter-clockwise seen
    from above), −1 against it (the braking filter's escalation picks it:
    :meth:`~tcbf_drake.safety.braking.BrakingFormulation.escalation_sense`)."""
    push = np.zeros(3)
    if not kappa:
        return push
    drive = np.asarray(a_nom, dtype=float) + k_b1 * np.asarray(v, dtype=float)
    if slide > 0.0:
        t0 = t1 = 0.0
        nbar = np.zeros(3)
        for n, c in zip(normals, corrections, strict=True):
            cn = math.hypot(n[0], n[1])
            nbar += c * n
            if cn > 0.0:
                t0, t1 = t0 - c * n[1] / cn, t1 + c * n[0] / cn
        nn = math.sqrt(nbar @ nbar)
        if nn > 0.0:  # the drive into the neighbours, taken out of the target
            nbar /= nn
            push -= min(0.0, float(nbar @ drive)) * nbar
            nh = math.hypot(nbar[0], nbar[1])
            if release > 0.0 and nh > 0.0:  # widen the ring: away from them, up to release
                h0, h1 = nbar[0] / nh, nbar[1] / nh
                k = release - (float(v[0]) * h0 + float(v[1]) * h1)
                if k > 0.0:
                    push[0] += k_b1 * k * h0
                    push[1] += k_b1 * k * h1
        tn = math.hypot(t0, t1)
        if tn > 0.0:
            t0, t1 = turn * t0 / tn, turn * t1 / tn
            k = k_b1 * slide - (drive[0] * t0 + drive[1] * t1)
            if k > 0.0:
                push[0] += k * t0
                push[1] += k * t1
        return push
    for n, c in zip(normals, corrections, strict=True):
        tau = drive - (n @ drive) * n
        k = kappa * c - math.sqrt(tau @ tau)
        if k > 0.0:  # e3 × n_i, scaled
            push[0] -= k * n[1]
            push[1] += k * n[0]
    return push


def push_on_violated_rows(a_nom, v, A, b, k_b1, kappa, slide=0.0, release=0.0, turn=1.0):
    """``a_nom`` plus :func:`circulation_push` (with ``slide``, ``release``, ``turn``) over the
    rows ``A a ≥ b`` that ``a_nom`` violates, with their unit normals ``A_i/‖A_i‖`` and corrections
    ``(b_i − A_i a_nom)/‖A_i‖`` (rows with ``A_i = 0`` are skipped)."""
    bad = np.flatnonzero(A @ a_nom < b)
    norms = np.sqrt(np.einsum("ij,ij->i", A[bad], A[bad]))
    keep = norms > 0.0
    bad, norms = bad[keep], norms[keep]
    if not len(bad):
        return a_nom
    normals = A[bad] / norms[:, None]
    corrections = (b[bad] - A[bad] @ a_nom) / norms
    return a_nom + circulation_push(
        a_nom, v, k_b1, kappa, normals, corrections, slide, release, turn
    )


def _e_R(cols, w, cp, sp):
    """``e_R(R_d(w)) = ½ [R_dᵀR − RᵀR_d]∨`` in scalar math: ``cols`` are the columns
    ``(r0, r1, r2)`` of ``R``, ``R_d`` has ``b_z = w/‖w‖`` and the heading ``(cp, sp, 0)``
    (:func:`tcbf_drake.nominal.se3.desired_frame`); with ``d_k`` the columns of ``R_d``,
    ``e_R = ½ (d2·r1 − r2·d1, d0·r2 − r0·d2, d1·r0 − r1·d0)``."""
    n = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    z0, z1, z2 = w[0] / n, w[1] / n, w[2] / n
    c0, c1, c2 = -z2 * sp, z2 * cp, z0 * sp - z1 * cp  # b_z × (cos ψ, sin ψ, 0)
    nc = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    y0, y1, y2 = c0 / nc, c1 / nc, c2 / nc
    x0, x1, x2 = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0  # b_y × b_z
    (r00, r10, r20), (r01, r11, r21), (r02, r12, r22) = cols
    return (
        0.5 * (z0 * r01 + z1 * r11 + z2 * r21 - (r02 * y0 + r12 * y1 + r22 * y2)),
        0.5 * (x0 * r02 + x1 * r12 + x2 * r22 - (r00 * z0 + r10 * z1 + r20 * z2)),
        0.5 * (y0 * r00 + y1 * r10 + y2 * r20 - (r01 * x0 + r11 * x1 + r21 * x2)),
    )


def thrust_vector_correction(x2, u_nom, a_nom, a, mass, gravity, Jk):
    """``u_nom`` corrected from the acceleration ``a_nom`` to ``a`` [m/s²] by the geometric
    attitude map (:class:`AccelerationFormulation`): ``f = f_nom + m (a − a_nom)·R e3``,
    ``M = M_nom − J k_R (e_R(R_d(a + g e3)) − e_R(R_d(a_nom + g e3)))``, with ``Jk = J k_R``
    and ``R_d`` at the vehicle's heading; ``a = a_nom`` gives ``u_nom`` back. Scalar math (it
    runs at every intervening tick; equal to the matrix form, tests/test_speed_equivalence).
    The compiled kernel when enabled (:func:`tcbf_drake.kernels.thrust_vector_correction`)."""
    if kernels.ENABLED:
        return kernels.thrust_vector_correction(
            x2,
            np.asarray(u_nom, dtype=float),
            np.asarray(a_nom, dtype=float),
            np.asarray(a, dtype=float),
            mass,
            gravity,
            Jk,
            np.empty(4),
        )
    return _thrust_vector_correction_python(x2, u_nom, a_nom, a, mass, gravity, Jk)


def _thrust_vector_correction_python(x2, u_nom, a_nom, a, mass, gravity, Jk):
    """:func:`thrust_vector_correction` in scalar Python (the reference form)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = x2[6:15].tolist()
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else map(float, a)
    n0, n1, n2 = a_nom.tolist() if isinstance(a_nom, np.ndarray) else map(float, a_nom)
    f = float(u_nom[0]) + mass * ((a0 - n0) * r02 + (a1 - n1) * r12 + (a2 - n2) * r22)
    psi = math.atan2(r10, r00)
    cp, sp = math.cos(psi), math.sin(psi)
    cols = ((r00, r10, r20), (r01, r11, r21), (r02, r12, r22))
    e1 = _e_R(cols, (a0, a1, a2 + gravity), cp, sp)
    e0 = _e_R(cols, (n0, n1, n2 + gravity), cp, sp)
    d0, d1, d2 = e1[0] - e0[0], e1[1] - e0[1], e1[2] - e0[2]
    (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = Jk.tolist()
    return np.array(
        [
            f,
            u_nom[1] - (k00 * d0 + k01 * d1 + k02 * d2),
            u_nom[2] - (k10 * d0 + k11 * d1 + k12 * d2),
            u_nom[3] - (k20 * d0 + k21 * d1 + k22 * d2),
        ]
    )


class AccelerationFormulation(FormulationDefaults):
    """The acceleration (reduced-order-model) formulation for the quadrotor.

    The QP solves for the abstract input ``a`` [m/s²] with the rows of
    :mod:`tcbf_drake.core.reduced_order` (``2 d_i·a ≥ −k_b2 b1_i − 2‖v‖² − 2 k_b1 d_i·v
    + 2 ε ‖d_i‖``) over the :class:`ThrustVectorSet`. ``L_g b1_i = 2 d_iᵀ`` has full
    direction authority, so the filter can steer.

    **Nominal** ``a_nom``: the nominal controller's optional ``a_nom`` output (the SE(3)
    controller's ``F_d/m − g e3``); for a controller without it, the acceleration its input
    would realise now, ``a_nom = (f_nom/m) R e3 − g e3``.

    **Realisation** of a safe ``a`` (the geometric SE(3) attitude map, applied as a correction to
    ``u_nom`` so that ``a = a_nom`` gives back ``u_nom``): with ``w = a + g e3``,
    ``b3 = R e3``, ``R_d(w)`` the frame with ``b_{z,d} = w/‖w‖`` and the vehicle's current
    heading (yaw of ``R e1``), and ``e_R(R_d) = ½ [R_dᵀR − RᵀR_d]∨``:

    ``f = f_nom + m (a − a_nom)·b3``,
    ``M = M_nom − J k_R (e_R(R_d(w)) − e_R(R_d(w_nom)))``.

    The damping and feed-forward of ``M_nom`` are kept; the thrust direction is pulled toward
    the safe one with the attitude stiffness ``k_R`` [1/s²] (the SE(3) controller's default).

    **Realisation error** ``e_a`` = realised − commanded acceleration
    ``= (f/m) b3 − g e3 − a``, which for ``f = m w·b3`` is ``−(I − b3 b3ᵀ) w``, of size
    ``‖w‖ sin ∠(b3, w)``; ``‖e_a‖`` is reported. **ε** is a constant [m/s²], not a
    state-dependent bound: a bound from the attitude error would need the attitude loop's
    region of attraction and rate bounds along the flight, which the filter cannot certify at
    a tick; a constant is the H2-type bound of :mod:`tcbf_drake.core.reduced_order`, and its
    adequacy is measured (the README's table reports max ``‖e_a‖`` per flight).

    **Deadlock breaking** (outside the paper; ``circulation`` κ ≥ 0, 0 disables it). A CBF-QP
    has spurious equilibria where the nominal pushes straight into an obstacle: the projection
    removes the push and leaves nothing to go around with (head-on approaches; Reis et al.,
    IEEE L-CSS 2021). Before the QP, for every row that ``a_nom`` violates, with
    ``n_i = A_i/‖A_i‖`` (outward normal), the correction that row alone would make,
    ``c_i = (b_i − A_i a_nom)/‖A_i‖ > 0``, and the tangential drive
    ``τ_i = (I − n_i n_iᵀ)(a_nom + k_b1 v)`` (what already moves the vehicle around the
    obstacle), the nominal gets ``κ c_i max(0, 1 − ‖τ_i‖/(κ c_i)) (e3 × n_i)``: a push around
    the obstacle, counter-clockwise seen from above, only near the deadlock configuration
    (it fades out as the tangential drive reaches ``κ c_i``), zero for an obstacle straight
    above or below (``e3 × n_i = 0``), and growing from 0 as the row becomes violated, so that
    the nominal stays continuous in the state. Only the *nominal* changes, and only on ticks
    where it already violates a row; the rows and the input set are untouched, so the safety
    argument is the same. Where ``a_nom`` meets every row the filter still returns ``u_nom``.

    Args:
        rows: :class:`~tcbf_drake.core.reduced_order.AbstractInputRows` on ``a`` (3 inputs).
        params: vehicle parameters (m, g, J, max thrust).
        thrust_set: :class:`ThrustVectorSet`.
        k_R: attitude stiffness of the realisation [1/s²].
        circulation: κ of the deadlock breaking (dimensionless, ≥ 0).
    """

    name = "acceleration"
    nominal_input_size = 3

    def __init__(
        self,
        rows: AbstractInputRows,
        params,
        thrust_set=None,
        k_R: float = 300.0,
        circulation: float = 0.0,
    ):
        if rows.num_inputs != 3 or rows.num_x2 != 18:
            raise ValueError(
                "AccelerationFormulation: rows must be on a ∈ R³ for the 18-state quadrotor, "
                f"got {rows.num_inputs} inputs and {rows.num_x2} states"
            )
        if not (np.isfinite(k_R) and k_R > 0):
            raise ValueError(f"AccelerationFormulation: k_R must be > 0, got {k_R}")
        self.rows_of = rows
        self.params = params
        self.thrust_set = thrust_set or ThrustVectorSet()
        if not (np.isfinite(circulation) and circulation >= 0):
            raise ValueError(
                f"AccelerationFormulation: circulation must be finite and >= 0, got {circulation}"
            )
        self.k_R = float(k_R)
        self.circulation = float(circulation)
        self.num_x2, self.num_u2, self.num_decision = 18, 4, 3
        self.num_rows = rows.num_constraints
        self.G, self.h, self.vertices = self.thrust_set.polytope(
            params.mass, params.gravity, params.max_thrust
        )
        self._m, self._g = params.mass, params.gravity
        self._Jk = params.J * self.k_R
        self._k1 = float(getattr(rows.barrier, "k_b1", 0.0))

    @property
    def epsilon(self) -> float:
        return self.rows_of.epsilon

    @property
    def time_varying(self) -> bool:
        """Whether the rows depend on time (a moving shape): the filter then passes ``t``."""
        return bool(getattr(self.rows_of, "time_varying", False))

    def rows(self, x2, t=None):
        """``(A, b, b1)`` of the rows at ``x2`` (and the time ``t`` [s] of moving shapes)."""
        if t is None:
            return self.rows_of.rows(x2)
        return self.rows_of.rows(x2, t)

    def kernel_tick_data(self):
        """``("acceleration", data)``: what :func:`tcbf_drake.kernels.acceleration_tick` needs
        to run the filter's whole tick compiled, ``data = (centers, ρ², k_b1, k_b2, ε, κ, m,
        g, J k_R)``; or ``None`` when the rows are not the closed-form sphere rows (then the
        filter runs its general path)."""
        rows = self.rows_of
        if not isinstance(rows, SphereAccelerationRows):
            return None
        return "acceleration", (
            np.ascontiguousarray(rows._c, dtype=float),
            np.ascontiguousarray(rows._rho2, dtype=float),
            float(rows._k1),
            float(rows._k2),
            float(rows.epsilon),
            self.circulation,
            float(self._m),
            float(self._g),
            np.ascontiguousarray(self._Jk, dtype=float),
        )

    def nominal(self, x2, u_nom, a_nom=None):
        """``a_nom`` if given (finite), else ``(f_nom/m) R e3 − g e3``."""
        if a_nom is not None and np.isfinite(a_nom.sum()):
            return np.asarray(a_nom, dtype=float)
        b3 = x2[[8, 11, 14]]
        a = (u_nom[0] / self._m) * b3
        a[2] -= self._g
        return a

    def adjust_nominal(self, x2, a_nom, A, b, a_in=None):
        """``a_nom`` with the deadlock-breaking tangential part (class docstring); called by
        the filter only on ticks where ``a_nom`` violates a row (``a_in`` is not used: here
        the decision is the acceleration itself)."""
        if not self.circulation:
            return a_nom
        if kernels.ENABLED and A.shape[1] == 3:
            return kernels.acceleration_push(
                a_nom, x2[3:6], A, b, self._k1, self.circulation, np.empty(3)
            )
        return self._adjust_python(x2, a_nom, A, b)

    def _adjust_python(self, x2, a_nom, A, b):
        """:meth:`adjust_nominal` in Python with numpy (the reference form)."""
        return push_on_violated_rows(a_nom, x2[3:6], A, b, self._k1, self.circulation)

    def realise(self, x2, u_nom, a_nom, a):
        """``(u2, ‖e_a‖)`` for the safe ``a`` (class docstring)."""
        u = thrust_vector_correction(x2, u_nom, a_nom, a, self._m, self._g, self._Jk)
        return u, self.error_of(x2, u, a)

    def neutral_nominal(self, x2, a):
        """A nominal input consistent with ``a`` when the real one is unusable (the filter's
        absurd-nominal path): the thrust ``m (a + g e3)·R e3`` and zero moments."""
        w = np.array(a, dtype=float)
        w[2] += self._g
        return np.array([self._m * (w @ x2[[8, 11, 14]]), 0.0, 0.0, 0.0])

    def error_of(self, x2, u2, a) -> float:
        """``‖e_a‖ = ‖(f/m) R e3 − g e3 − a‖`` [m/s²] of the input ``u2 = (f, M)``."""
        fm = float(u2[0]) / self._m
        a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else map(float, a)
        return math.sqrt(
            (fm * x2[8] - a0) ** 2 + (fm * x2[11] - a1) ** 2 + (fm * x2[14] - self._g - a2) ** 2
        )


def attitude_envelope_rows(x2, J, Jinv, cos_tilt, rate, k):
    """``(C (2, 3), d (2,), h (2,))``: the attitude envelope as two CBF rows ``C M ≥ d`` on the
    moments (:mod:`tcbf_drake.safety.braking`'s docstring): the tilt barrier
    ``h_θ = e3ᵀR e3 − cos θ_env`` of relative degree 2 (``ḧ_θ + 2k ḣ_θ + k² h_θ ≥ 0``) and the
    rate barrier ``h_Ω = Ω_env² − ‖Ω‖²`` (``ḣ_Ω ≥ −k h_Ω``), with ``Ω̇ = J⁻¹(M − Ω × JΩ)``.
    ``cos_tilt = cos θ_env``, ``rate = Ω_env`` [rad/s], ``k`` [1/s]; ``h = (h_θ, h_Ω)``."""
    R = x2[6:15].reshape(3, 3)
    Om = x2[15:18]
    gyro = np.cross(Om, J @ Om)
    cvec = np.array([-R[2, 1], R[2, 0], 0.0])
    h = R[2, 2] - cos_tilt
    hd = cvec @ Om
    oo = Om @ Om
    drift = R[2] @ np.array([Om[0] * Om[2], Om[1] * Om[2], Om[2] * Om[2] - oo])
    row_t = cvec @ Jinv
    d_t = -(drift - row_t @ gyro + 2.0 * k * hd + k * k * h)
    row_r = -2.0 * (Om @ Jinv)
    hr = rate * rate - oo
    d_r = -k * hr - row_r @ gyro
    return np.array([row_t, row_r]), np.array([d_t, d_r]), np.array([h, hr])


class BackstepFormulation(FormulationDefaults):
    """The backstep formulation: the QP of Algorithm 1 on the concrete input with the rows of
    the backstepped barrier ``b3`` (:mod:`tcbf_drake.core.backstep`), in which ``M`` enters.

    The dynamic extension's state ``f`` is the thrust the filter applied at the previous tick
    (``uses_previous_input``); over a tick of length ``Δt`` the thrust rate is
    ``ḟ = (f − f_prev)/Δt`` (:meth:`~tcbf_drake.core.backstep.BackstepBarrier.filter_rows`).

    **Decision and cost.** The QP solves for ``w = (κ f, M)``, i.e. it minimizes
    ``κ² (f − f_nom)² + ‖M − M_nom‖²`` (*deviation from the paper*: its cost is ``‖u2 − u_nom‖²``,
    ``κ = 1``). The thrust coefficient of a row is ``c_f/Δt``, 500 times the moments' at 500 Hz,
    so with ``κ = 1`` the projection corrects through ``f`` alone, one tick at a time, and the
    thrust chatters; ``b3`` is concave in ``f`` (``b2`` is a negative quadratic in ``ξ``), so
    every such jump ``Δf`` loses ``~Δf²/(2 m² μ)`` that the first-order row does not see, and
    ``b3`` drifts below 0 (measured on forest_demo with ``κ = 1``). ``κ`` [m] (default
    :data:`DEFAULT_THRUST_WEIGHT`) makes the thrust the expensive lever and the moments the
    cheap one; the rows, the set they keep and the input set do not change. The input set is
    the rotor box with its floor (:func:`~tcbf_drake.safety.filter.rotor_polytope`), mapped to
    ``w``; ``u2 = (w_0/κ, w_1:)`` is applied (realisation error 0), and where ``u_nom`` meets
    every row it is returned bit for bit. The filter's ``b2`` output carries ``b3``, the
    barrier whose set is kept invariant.

    **Deadlock breaking** (outside the paper; ``circulation`` κ_c ≥ 0, 0 disables it): the
    acceleration formulation's push (:func:`circulation_push`) on the nominal acceleration
    ``a_nom`` (the controller's ``a_nom`` input, else ``(f_nom/m) R e3 − g e3``), for each
    obstacle whose row ``u_nom`` violates, with ``n_i = d_i/‖d_i‖`` and the correction
    ``c_i = max(0, −(ψ0_i + 2 d_i·a_nom)/(2‖d_i‖))`` that Σ1's CBF condition would make to
    ``a_nom`` (:meth:`~tcbf_drake.core.backstep.BackstepBarrier.abstract_residual`); the
    pushed acceleration is turned into a QP target on ``(f, M)`` by the geometric attitude map
    (:func:`thrust_vector_correction`, stiffness ``k_R``).
    Only the QP's target changes, and only on ticks where ``u_nom`` violates a row; the rows,
    the input set and so the safety argument are untouched. (Tried and dropped: also aiming
    the target at the solution of Σ1's CBF-QP; the target's thrust and attitude then pulled
    against the rows and the flights became erratic, forest_demo leaving the bounds.)

    Args:
        barrier: :class:`~tcbf_drake.core.backstep.BackstepBarrier`.
        params: vehicle parameters (``m g`` is the thrust assumed before the first tick).
        G, h, vertices: the input polytope ``G (f, M) ≤ h`` and its vertices (or ``None``).
        period: the filter's tick ``Δt`` [s].
        thrust_weight: κ [m] > 0.
        circulation: κ_c ≥ 0 of the deadlock breaking.  k_R: its attitude stiffness [1/s²].
        floor: ``(z_f, k1, k2)`` or ``None``: the floor row (below), ``z_f`` [m] the lowest
            height of the vehicle's centre (the ground plus ``r_B`` and the margin).
        envelope: ``(θ_env [deg], Ω_env [rad/s], k_e [1/s])`` or ``None``: the attitude
            envelope's two rows on ``M`` (:func:`attitude_envelope_rows`, the braking
            formulation's), after the floor row.

    **The floor row** (outside the paper's sphere construction; the ground as a half-space).
    With ``h = z − z_f`` and the exponential CBF ``ψ1 = ż + k1 h`` of relative degree 2, the
    row is ``ψ̇1 ≥ −k2 ψ1`` on the applied thrust, ``(R₃₃/m) f ≥ g − (k1 + k2) ż − k1 k2 h``
    (``R₃₃ = e3·R e3``; the moments do not enter). It is not backstepped through the rates:
    the floor as a backstepped sphere pinned the body rates at the layer law's when the vehicle
    reached the floor (README), where this row only asks for thrust along the body axis. Valid
    while the thrust the row asks for is in the rotor box: ``R₃₃ f_max/m`` (100 m/s² level for
    the Hummingbird) against ``g`` plus the damping terms, i.e. up to ~84° of tilt. The
    filter's ``b2`` output carries ``ψ1`` [m/s] for it (``b3`` [m²/s²] for the spheres).

    **The attitude envelope** (outside the paper): tilt ≤ ``θ_env`` and ``‖Ω‖ ≤ Ω_env`` as CBF
    rows on ``M`` (``b2`` carries ``h_θ = e3ᵀR e3 − cos θ_env`` and ``h_Ω = Ω_env² − ‖Ω‖²``
    for them). The spheres' rows do not bound the attitude, and the floor row needs the body
    axis up: measured with the LQR nominal on ``head_on``, once past the sphere the LQR's
    command (drifted while it was overridden) tilted the vehicle to 70°, the rows became
    jointly infeasible and the vehicle slid into the ground at 65° of tilt.
    """

    name = "backstep"
    nominal_input_size = 3
    uses_previous_input = True

    def __init__(
        self,
        barrier: BackstepBarrier,
        params,
        G=None,
        h=None,
        vertices=None,
        *,
        period,
        thrust_weight: float | None = None,
        circulation: float = 0.0,
        k_R: float = 300.0,
        floor: tuple[float, float, float] | None = None,
        envelope: tuple[float, float, float] | None = None,
    ):
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"BackstepFormulation: period must be > 0 s, got {period}")
        if floor is not None:
            z_f, k1f, k2f = (float(v) for v in floor)
            if not (math.isfinite(z_f) and k1f > 0 and k2f > 0 and math.isfinite(k1f + k2f)):
                raise ValueError(
                    "BackstepFormulation: floor must be (finite z_f, k1 > 0, k2 > 0), "
                    f"got {floor!r}"
                )
            floor = (z_f, k1f, k2f)
        self.floor = floor
        if envelope is not None:
            tilt, rate, k_e = (float(v) for v in envelope)
            if not (0 < tilt < 90 and rate > 0 and k_e > 0 and math.isfinite(rate + k_e)):
                raise ValueError(
                    "BackstepFormulation: envelope must be (tilt in (0, 90) deg, rate > 0 "
                    f"rad/s, k_e > 0 1/s), got {envelope!r}"
                )
            envelope = (math.cos(math.radians(tilt)), rate, k_e)
        self._envelope = envelope
        self._J = np.asarray(params.J, dtype=float)
        self._Jinv = np.linalg.inv(self._J)
        for name, value in (("circulation", circulation), ("k_R", k_R)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(
                    f"BackstepFormulation: {name} must be finite and >= 0, got {value}"
                )
        self.circulation = float(circulation)
        self._m, self._g = params.mass, params.gravity
        self._Jk = params.J * float(k_R)
        kappa = DEFAULT_THRUST_WEIGHT if thrust_weight is None else float(thrust_weight)
        if not (np.isfinite(kappa) and kappa > 0):
            raise ValueError(f"BackstepFormulation: thrust_weight must be > 0, got {kappa}")
        self.barrier = barrier
        self.period = float(period)
        self.kappa = kappa
        self.num_x2, self.num_u2, self.num_decision = 18, 4, 4
        self.num_rows = barrier.num_rows + (floor is not None) + 2 * (envelope is not None)
        self._scale = np.array([kappa, 1.0, 1.0, 1.0])  # w = scale * u2
        self.G = None if G is None else np.asarray(G, dtype=float) / self._scale
        self.h = h
        self.vertices = None if vertices is None else np.asarray(vertices, float) * self._scale
        self.initial_input = np.array([params.mass * params.gravity, 0.0, 0.0, 0.0])

    @property
    def gains(self):
        return self.barrier.gains

    def rows(self, x2, u_prev=None):
        """``(A, b, b3)`` on ``w = (κ f, M)`` from the previous tick's ``u_prev`` (default:
        the hover thrust)."""
        return self.rows_and_correction(x2, u_prev)[:3]

    def rows_and_correction(self, x2, u_prev=None):
        """``(A, b, b3, correction)``: :meth:`rows` and ``correction(w) -> (g, ∇g)``, the
        discrete-time condition of the tick on ``w``
        (:class:`~tcbf_drake.core.backstep.TickCorrection`), which the filter enforces by
        tangent cuts after solving with the first-order rows. A previous thrust ``≤ 0`` (only
        after a fallback to an unprojected ``u_nom``) is replaced by the hover thrust."""
        f_prev = self.initial_input[0] if u_prev is None else float(u_prev[0])
        if not f_prev > 0.0:
            f_prev = self.initial_input[0]
        A, b, b3, corr = self.barrier.filter_rows(x2, f_prev, self.period, with_correction=True)
        A = A / self._scale
        scale = self._scale
        n = len(b)  # the spheres' rows; the tick correction is theirs (the floor row is linear)
        if self.floor is not None:
            A_f, b_f, psi1 = self.floor_row(x2)
            A, b, b3 = np.vstack([A, A_f / scale]), np.append(b, b_f), np.append(b3, psi1)
        if self._envelope is not None:
            cos_t, rate, k_e = self._envelope
            C, d, h = attitude_envelope_rows(x2, self._J, self._Jinv, cos_t, rate, k_e)
            A = np.vstack([A, np.hstack([np.zeros((2, 1)), C])])  # w's moments are M's
            b, b3 = np.concatenate([b, d]), np.concatenate([b3, h])

        def correction(w):
            g, grad = corr.value_and_gradient(A[:n] * scale, b[:n], w / scale)
            return g, grad / scale

        return A, b, b3, correction

    def floor_row(self, x2):
        """``(A (4,), b, ψ1)``: the floor row on ``u2 = (f, M)`` (class docstring)."""
        z_f, k1, k2 = self.floor
        h, hd = float(x2[2]) - z_f, float(x2[5])
        row = np.array([float(x2[14]) / self._m, 0.0, 0.0, 0.0])
        return row, self._g - (k1 + k2) * hd - k1 * k2 * h, hd + k1 * h

    def nominal(self, x2, u_nom, a_nom=None):
        return u_nom * self._scale

    def adjust_nominal(self, x2, w_nom, A, b, a_nom=None):
        """The QP target with the deadlock-breaking push (class docstring)."""
        if not self.circulation:
            return w_nom
        u_nom = w_nom / self._scale
        if a_nom is None or not np.isfinite(np.sum(a_nom)):
            a_nom = (u_nom[0] / self._m) * x2[[8, 11, 14]] - np.array([0.0, 0.0, self._g])
        a_nom = np.asarray(a_nom, dtype=float)
        n_rows = self.barrier.num_rows  # the spheres' rows (the push is around spheres)
        bad = np.flatnonzero(A[:n_rows] @ w_nom < b[:n_rows])
        if not len(bad):
            return w_nom
        d, psi0 = self.barrier.abstract_residual(x2[0:3], x2[3:6])
        d, psi0 = d[bad], psi0[bad]
        nd = np.linalg.norm(d, axis=1)
        normals = d / nd[:, None]
        # the abstract row's correction at a_nom (Σ1's CBF condition ψ0 + 2 d·a ≥ 0) [m/s²]
        corrections = np.maximum(0.0, -(psi0 + 2.0 * d @ a_nom) / (2.0 * nd))
        push = circulation_push(
            a_nom, x2[3:6], self.barrier.k1, self.circulation, normals, corrections
        )
        if not push.any():
            return w_nom
        u = thrust_vector_correction(x2, u_nom, a_nom, a_nom + push, self._m, self._g, self._Jk)
        return u * self._scale

    def realise(self, x2, u_nom, w_nom, w):
        return w / self._scale, 0.0

    def error_of(self, x2, u2, w) -> float:
        """0: ``u2`` is the QP's solution itself."""
        return 0.0
