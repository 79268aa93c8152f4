"""Formulations of the tCBF-QP: which variable the QP solves for, its rows, its input set, and
how its solution becomes the concrete input ``u2``.

A formulation is what :class:`tcbf_drake.safety.filter.TcbfFilter` solves each tick:

    w* = argmin_w ‖w − w_nom‖²   s.t.   A(x2) w ≥ b(x2),   G w ≤ h,

then ``u2 = realise(x2, u_nom, w_nom, w*)``. When ``w_nom`` already meets every row and the input
set, the filter returns ``u_nom`` itself (bit for bit).

=============  ==============================  ==========================================
name           decision ``w``                  rows
=============  ==============================  ==========================================
``paper``      ``u2 = (f, M)`` [N, N m]        eq. (19) of the transferred barrier ``b2``
                                               (:class:`PaperFormulation`)
``acceleration``  ``u1 = a`` [m/s²]            abstract CBF condition at ``Π(x2)``, tightened
                                               by ``ε`` (:mod:`tcbf_drake.core.reduced_order`;
                                               :class:`AccelerationFormulation`)
=============  ==============================  ==========================================

The protocol (duck-typed; see :class:`PaperFormulation` for the reference implementation):

* ``name`` (str), ``num_decision`` (size of ``w``), ``num_rows`` (N), ``num_x2``, ``num_u2``;
* ``G``, ``h`` (input set ``G w ≤ h``, or ``None``) and ``vertices`` (its vertices, for the
  filter's exact row pruning, or ``None``);
* ``nominal_input_size``: size of an optional nominal-decision input port (0: none);
* ``rows(x2) -> (A, b, barrier)``: barrier values are what the filter reports as ``b2``;
* ``nominal(x2, u_nom, w_nom_or_None) -> w_nom``; optionally
  ``adjust_nominal(x2, w_nom, A, b) -> w_nom`` (called only when ``w_nom`` violates a row);
* ``realise(x2, u_nom, w_nom, w) -> (u2, realisation_error)`` and
  ``error_of(x2, u2, w) -> realisation_error`` (for ``u2 = u_nom`` passed through).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tcbf_drake.core.reduced_order import AbstractInputRows
from tcbf_drake.core.transfer import TransferredBarrier

#: Names of the formulations the builder, the scenario and the CLI accept.
FORMULATIONS = ("paper", "acceleration")
#: The default formulation (the one measured safest on the shipped scenarios; see README).
DEFAULT_FORMULATION = "acceleration"
#: Default ε [m/s²] of the acceleration formulation (see :class:`AccelerationFormulation`).
DEFAULT_EPSILON = 0.1
#: Default κ of the acceleration formulation's deadlock breaking.
DEFAULT_CIRCULATION = 0.5


class PaperFormulation:
    """The paper's tCBF-QP (Algorithm 1, eq. 19): the QP solves for ``u2`` directly.

    Args:
        transfer: the transferred barrier (supplies ``fast_qp_rows`` or ``qp_rows``).
        G, h: optional input polytope ``G u2 ≤ h`` (e.g. :func:`~tcbf_drake.safety.filter.
            rotor_polytope`).  vertices: its vertices, for exact row pruning.
    """

    name = "paper"
    nominal_input_size = 0

    def __init__(self, transfer: TransferredBarrier, G=None, h=None, vertices=None):
        self.transfer = transfer
        self.num_x2 = transfer.sigma2.num_states
        self.num_u2 = self.num_decision = transfer.sigma2.num_inputs
        self.num_rows = transfer.num_constraints
        self.G, self.h, self.vertices = G, h, vertices

    def rows(self, x2):
        """``(A, b, b2)``: the transfer's vectorized rows when it has them, else ``qp_rows``."""
        fast = getattr(self.transfer, "fast_qp_rows", None)
        if fast is not None:
            return fast(x2)
        A, b, ev = self.transfer.qp_rows(x2)
        return A, b, np.asarray(ev.b2, dtype=float)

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


class AccelerationFormulation:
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

    def rows(self, x2):
        return self.rows_of.rows(x2)

    def nominal(self, x2, u_nom, a_nom=None):
        """``a_nom`` if given (finite), else ``(f_nom/m) R e3 − g e3``."""
        if a_nom is not None and np.isfinite(a_nom.sum()):
            return np.asarray(a_nom, dtype=float)
        b3 = x2[[8, 11, 14]]
        a = (u_nom[0] / self._m) * b3
        a[2] -= self._g
        return a

    def adjust_nominal(self, x2, a_nom, A, b):
        """``a_nom`` with the deadlock-breaking tangential part (class docstring); called by
        the filter only on ticks where ``a_nom`` violates a row."""
        if not self.circulation:
            return a_nom
        a = np.array(a_nom, dtype=float)
        drive = a_nom + self._k1 * x2[3:6]
        for i in np.flatnonzero(A @ a_nom < b):
            norm = math.sqrt(A[i] @ A[i])
            if norm == 0.0:
                continue
            n = A[i] / norm
            want = self.circulation * (b[i] - A[i] @ a_nom) / norm
            tau = drive - (n @ drive) * n
            k = want - math.sqrt(tau @ tau)
            if k > 0.0:  # e3 × n_i, scaled
                a[0] -= k * n[1]
                a[1] += k * n[0]
        return a

    def _e_R(self, R, w, psi):
        from tcbf_drake.nominal.se3 import desired_frame

        Rd, _ = desired_frame(w, (0.0, 0.0, 0.0), psi, 0.0)
        E = Rd.T @ R - R.T @ Rd
        return 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])

    def realise(self, x2, u_nom, a_nom, a):
        """``(u2, ‖e_a‖)`` for the safe ``a`` (class docstring)."""
        R = x2[6:15].reshape(3, 3)
        b3 = R[:, 2]
        f = float(u_nom[0] + self._m * ((a - a_nom) @ b3))
        psi = math.atan2(R[1, 0], R[0, 0])
        w, w_nom = a.copy(), np.asarray(a_nom, dtype=float).copy()
        w[2] += self._g
        w_nom[2] += self._g
        dM = self._Jk @ (self._e_R(R, w, psi) - self._e_R(R, w_nom, psi))
        u = np.array([f, u_nom[1] - dM[0], u_nom[2] - dM[1], u_nom[3] - dM[2]])
        return u, self.error_of(x2, u, a)

    def error_of(self, x2, u2, a) -> float:
        """``‖e_a‖ = ‖(f/m) R e3 − g e3 − a‖`` [m/s²] of the input ``u2 = (f, M)``."""
        e = (u2[0] / self._m) * x2[[8, 11, 14]] - a
        e[2] -= self._g
        return float(math.sqrt(e @ e))
