"""``SE3Controller``: geometric tracking on SE(3) (Sec. 4.3; Lee, Leok & McClamroch 2010;
Mellinger & Kumar 2011).

With ``e_p = p − p_d``, ``e_v = v − v_d``:

* ``F_d = m (a_d + g e3) − k_p e_p − k_v e_v``, limited to a thrust cone (vertical part
  ≥ 0.2 m g, tilt ≤ 60°; inactive on feasible references); thrust ``f = F_dᵀ R e3``.
* ``b_{z,d} = F_d/‖F_d‖``, ``σ = (cos ψ_d, sin ψ_d, 0)``, ``b_{y,d} = b_{z,d} × σ / ‖·‖``,
  ``b_{x,d} = b_{y,d} × b_{z,d}``, ``R_d = [b_{x,d}, b_{y,d}, b_{z,d}]``.
* ``e_R = ½ [R_dᵀR − RᵀR_d]∨``, ``e_Ω = Ω − RᵀR_d Ω_d``.
* ``M = J(−k_R e_R − k_Ω e_Ω) + Ω × JΩ − J([Ω]∧ RᵀR_d Ω_d − RᵀR_d Ω̇_d)``.

Feedforward terms (the paper abbreviates them as ``e_Ω = Ω − Ṙ_d`` and
``M = J(−k_R e_R − k_Ω e_Ω)``; we include Lee et al.'s full set): ``Ω_d`` and ``Ω̇_d`` come
from differential flatness of the *reference*: ``Ṙ_d = R_d[Ω_d]∧`` is evaluated with
``Ḟ = m j_d`` and ``ψ̇_d``, and ``Ω̇_d`` by a central difference of that map along the
reference's Taylor expansion in time (``a ± h j``, ``j ± h s``, ``ψ ± h ψ̇``; exact to O(h²)
except that ``ψ̈_d`` is neglected). ``R_d`` itself uses the feedback ``F_d``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tcbf_drake.nominal import reference as ref
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams, load_vehicle

E3 = np.array([0.0, 0.0, 1.0])


@dataclass
class SE3Gains:
    """Gains. k_p [N/m], k_v [N s/m] (force gains, as in the paper's ``F_d``);
    k_R [1/s²], k_Omega [1/s] (multiplied by J, as in the paper's ``M``)."""

    k_p: float = 8.0
    k_v: float = 4.0
    k_R: float = 300.0
    k_Omega: float = 35.0


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _frame(F, Fdot, psi, psi_dot):
    """Columns ``(b_x, b_y, b_z)`` of ``R_d`` and their rates, in scalar float math (this runs
    three times per control tick; numpy's small-array calls would cost ~10× more)."""
    n = math.sqrt(_dot(F, F))
    bz = (F[0] / n, F[1] / n, F[2] / n)
    k = _dot(bz, Fdot)
    bzd = ((Fdot[0] - k * bz[0]) / n, (Fdot[1] - k * bz[1]) / n, (Fdot[2] - k * bz[2]) / n)
    cp, sp = math.cos(psi), math.sin(psi)
    sig = (cp, sp, 0.0)
    sigd = (-psi_dot * sp, psi_dot * cp, 0.0)
    c = _cross(bz, sig)
    nc = math.sqrt(_dot(c, c))
    by = (c[0] / nc, c[1] / nc, c[2] / nc)
    c1, c2 = _cross(bzd, sig), _cross(bz, sigd)
    cd = (c1[0] + c2[0], c1[1] + c2[1], c1[2] + c2[2])
    k = _dot(by, cd)
    byd = ((cd[0] - k * by[0]) / nc, (cd[1] - k * by[1]) / nc, (cd[2] - k * by[2]) / nc)
    bx = _cross(by, bz)
    d1, d2 = _cross(byd, bz), _cross(by, bzd)
    bxd = (d1[0] + d2[0], d1[1] + d2[1], d1[2] + d2[2])
    return (bx, by, bz), (bxd, byd, bzd)


def desired_frame(F, Fdot, psi, psi_dot):
    """``R_d`` and ``Ṙ_d`` from the force direction ``F``, its rate and the yaw (Sec. 4.3)."""
    cols, rates = _frame(tuple(map(float, F)), tuple(map(float, Fdot)), float(psi), float(psi_dot))
    return np.array(cols).T, np.array(rates).T


def flat_angular_velocity(a, j, psi, psi_dot, g):
    """``Ω_d`` of the reference alone: ``R_dᵀ Ṙ_d = [Ω_d]∧`` with ``F ∝ a + g e3``.

    ``(R_dᵀṘ_d)_{ik} = b_i·ḃ_k``, so ``Ω_d = (b_z·ḃ_y, b_x·ḃ_z, b_y·ḃ_x)``.
    """
    (bx, by, bz), (bxd, byd, bzd) = _frame((a[0], a[1], a[2] + g), (j[0], j[1], j[2]), psi, psi_dot)
    return np.array([_dot(bz, byd), _dot(bx, bzd), _dot(by, bxd)])


class SE3Controller(ref.NominalController):
    """Geometric SE(3) tracking controller (see module docstring).

    .. pydrake_system::

        name: SE3Controller
        input_ports:
        - state
        - reference
        output_ports:
        - u_nom
        - a_nom

    Meets the nominal-controller contract of :mod:`tcbf_drake.nominal.reference`.

    Args:
        params: vehicle parameters (m, g, J).  gains: :class:`SE3Gains`.
        flatness_step: h [s] of the central difference for ``Ω̇_d``.
        max_tilt: [rad] largest tilt of ``b_{z,d}`` from vertical (see :meth:`thrust_cone`).
        f_min_fraction: smallest vertical component of ``F_d`` as a fraction of ``m g``.
    """

    def __init__(
        self,
        params: QuadrotorParams | None = None,
        gains: SE3Gains | None = None,
        flatness_step: float = 1e-3,
        max_tilt: float = math.radians(60.0),
        f_min_fraction: float = 0.2,
    ):
        super().__init__()
        self.params = params if params is not None else load_vehicle()
        self.gains = gains if gains is not None else SE3Gains()
        self.h = float(flatness_step)
        self.max_tilt = float(max_tilt)
        self.f_min_fraction = float(f_min_fraction)
        self._J = self.params.J

    def thrust_cone(self, F: np.ndarray) -> np.ndarray:
        """Limit the desired force to a cone about ``e3``: ``F_z ≥ f_min_fraction · m g`` and
        a tilt of ``b_{z,d}`` of at most ``max_tilt`` [rad] (horizontal part scaled down).

        Large tracking errors (e.g. after a safety filter held the vehicle back) would
        otherwise ask for a horizontal or downward body axis, and the vehicle flips.
        """
        p = self.params
        if not np.all(np.isfinite(F)):
            return np.array([0.0, 0.0, p.mass * p.gravity])
        Fz = max(float(F[2]), self.f_min_fraction * p.mass * p.gravity)
        horizontal = math.hypot(F[0], F[1])
        limit = math.tan(self.max_tilt) * Fz
        scale = 1.0 if horizontal <= limit else limit / horizontal
        return np.array([F[0] * scale, F[1] * scale, Fz])

    def desired_acceleration(self, x, r) -> np.ndarray:
        """``a_nom = F_d/m − g e3`` [m/s²] (``F_d`` after the thrust cone): the acceleration
        this controller asks for, the ``a_nom`` output read by the acceleration formulation."""
        p, g, k = self.params, self.params.gravity, self.gains
        X = qs.QuadrotorState(x)
        e_p = X.p - r[ref.P_D]
        e_v = X.v - r[ref.V_D]
        F = self.thrust_cone(p.mass * (r[ref.A_D] + g * E3) - k.k_p * e_p - k.k_v * e_v)
        return F / p.mass - g * E3

    def compute(self, x, r) -> np.ndarray:
        """``u_nom = (f, M)`` for state ``x`` (18) and reference ``r`` (17)."""
        p, g, k = self.params, self.params.gravity, self.gains
        J = self._J
        X = qs.QuadrotorState(x)
        R, Om = X.R, X.Omega
        a, j, s = r[ref.A_D], r[ref.J_D], r[ref.S_D]
        psi, psi_dot = r[ref.YAW], r[ref.YAW_RATE]
        e_p = X.p - r[ref.P_D]
        e_v = X.v - r[ref.V_D]
        F = self.thrust_cone(p.mass * (a + g * E3) - k.k_p * e_p - k.k_v * e_v)
        f = float(F @ R[:, 2])
        Rd = np.array(_frame(tuple(F.tolist()), (0.0, 0.0, 0.0), float(psi), 0.0)[0]).T
        h = self.h
        a, j, s = a.tolist(), j.tolist(), s.tolist()
        ap, am = [a[i] + h * j[i] for i in range(3)], [a[i] - h * j[i] for i in range(3)]
        jp, jm = [j[i] + h * s[i] for i in range(3)], [j[i] - h * s[i] for i in range(3)]
        Om_d = flat_angular_velocity(a, j, psi, psi_dot, g)
        Om_d_dot = (
            flat_angular_velocity(ap, jp, psi + h * psi_dot, psi_dot, g)
            - flat_angular_velocity(am, jm, psi - h * psi_dot, psi_dot, g)
        ) / (2 * h)
        RtRd = R.T @ Rd
        e_R = 0.5 * qs.vee(Rd.T @ R - R.T @ Rd)
        e_Om = Om - RtRd @ Om_d
        M = (
            J @ (-k.k_R * e_R - k.k_Omega * e_Om)
            + qs.cross(Om, J @ Om)
            - J @ (qs.hat(Om) @ RtRd @ Om_d - RtRd @ Om_d_dot)
        )
        return np.concatenate([[f], M])
