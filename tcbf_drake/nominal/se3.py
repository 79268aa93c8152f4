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

from tcbf_drake import kernels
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


def _flat_omega(a, j, psi, psi_dot, g):
    (bx, by, bz), (bxd, byd, bzd) = _frame((a[0], a[1], a[2] + g), (j[0], j[1], j[2]), psi, psi_dot)
    return (_dot(bz, byd), _dot(bx, bzd), _dot(by, bxd))


def flat_angular_velocity(a, j, psi, psi_dot, g):
    """``Ω_d`` of the reference alone: ``R_dᵀ Ṙ_d = [Ω_d]∧`` with ``F ∝ a + g e3``.

    ``(R_dᵀṘ_d)_{ik} = b_i·ḃ_k``, so ``Ω_d = (b_z·ḃ_y, b_x·ḃ_z, b_y·ḃ_x)``.
    """
    return np.array(_flat_omega(a, j, psi, psi_dot, g))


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
        self._Jt = tuple(tuple(row) for row in self._J.tolist())

    def thrust_cone(self, F: np.ndarray) -> np.ndarray:
        """Limit the desired force to a cone about ``e3``: ``F_z ≥ f_min_fraction · m g`` and
        a tilt of ``b_{z,d}`` of at most ``max_tilt`` [rad] (horizontal part scaled down).

        Large tracking errors (e.g. after a safety filter held the vehicle back) would
        otherwise ask for a horizontal or downward body axis, and the vehicle flips.
        """
        return np.array(self._cone(*(float(v) for v in F)))

    def desired_acceleration(self, x, r) -> np.ndarray:
        """``a_nom = F_d/m − g e3`` [m/s²] (``F_d`` after the thrust cone): the acceleration
        this controller asks for, the ``a_nom`` output read by the acceleration formulation."""
        p, g, k = self.params, self.params.gravity, self.gains
        X = qs.QuadrotorState(x)
        e_p = X.p - r[ref.P_D]
        e_v = X.v - r[ref.V_D]
        F = self.thrust_cone(p.mass * (r[ref.A_D] + g * E3) - k.k_p * e_p - k.k_v * e_v)
        return F / p.mass - g * E3

    def _cone(self, F0, F1, F2):
        """:meth:`thrust_cone` on three floats (the per-tick path)."""
        mg = self.params.mass * self.params.gravity
        if not (math.isfinite(F0) and math.isfinite(F1) and math.isfinite(F2)):
            return 0.0, 0.0, mg
        Fz = max(F2, self.f_min_fraction * mg)
        horizontal = math.hypot(F0, F1)
        limit = math.tan(self.max_tilt) * Fz
        scale = 1.0 if horizontal <= limit else limit / horizontal
        return F0 * scale, F1 * scale, Fz

    def compute(self, x, r) -> np.ndarray:
        """``u_nom = (f, M)`` for state ``x`` (18) and reference ``r`` (17)."""
        return self.compute_both(x, r)[0]

    def compute_both(self, x, r):
        """``(u_nom, a_nom)`` in one evaluation: the compiled kernel
        (:func:`tcbf_drake.kernels.se3_control`) when enabled, else :meth:`compute_both_python`
        (both equal to the module docstring's matrix form, tests/test_speed_equivalence.py)."""
        if not kernels.ENABLED:
            return self.compute_both_python(x, r)
        p, k = self.params, self.gains
        out = kernels.se3_control(
            np.asarray(x, dtype=float),
            np.asarray(r, dtype=float),
            np.array(
                (
                    p.mass,
                    p.gravity,
                    k.k_p,
                    k.k_v,
                    k.k_R,
                    k.k_Omega,
                    self.h,
                    math.tan(self.max_tilt),
                    self.f_min_fraction,
                )
            ),  # fmt: skip
            self._J,
            np.empty(7),
        )
        return out[:4], out[4:]

    def compute_both_python(self, x, r):
        """:meth:`compute_both` in scalar Python float math (the reference form)."""
        p, g, k = self.params, self.params.gravity, self.gains
        m = p.mass
        (px, py, pz, vx, vy, vz, r00, r01, r02, r10, r11, r12, r20, r21, r22, wx, wy, wz) = (
            np.asarray(x, dtype=float).tolist()
        )
        rr = np.asarray(r, dtype=float).tolist()
        a, j, sn = rr[6:9], rr[9:12], rr[12:15]
        psi, psi_dot = rr[15], rr[16]
        kp, kv = k.k_p, k.k_v
        F0, F1, F2 = self._cone(
            m * a[0] - kp * (px - rr[0]) - kv * (vx - rr[3]),
            m * a[1] - kp * (py - rr[1]) - kv * (vy - rr[4]),
            m * (a[2] + g) - kp * (pz - rr[2]) - kv * (vz - rr[5]),
        )
        f = F0 * r02 + F1 * r12 + F2 * r22
        d0, d1, d2 = _frame((F0, F1, F2), (0.0, 0.0, 0.0), psi, 0.0)[0]  # columns of R_d
        h = self.h
        Od = _flat_omega(a, j, psi, psi_dot, g)
        Op = _flat_omega(
            [a[i] + h * j[i] for i in range(3)],
            [j[i] + h * sn[i] for i in range(3)],
            psi + h * psi_dot,
            psi_dot,
            g,
        )
        Om = _flat_omega(
            [a[i] - h * j[i] for i in range(3)],
            [j[i] - h * sn[i] for i in range(3)],
            psi - h * psi_dot,
            psi_dot,
            g,
        )
        Odd = tuple((Op[i] - Om[i]) / (2 * h) for i in range(3))
        c0, c1, c2 = (r00, r10, r20), (r01, r11, r21), (r02, r12, r22)  # columns of R
        # R^T R_d, entry (i, k) = c_i . d_k
        T = [[_dot(ci, dk) for dk in (d0, d1, d2)] for ci in (c0, c1, c2)]
        q = [T[i][0] * Od[0] + T[i][1] * Od[1] + T[i][2] * Od[2] for i in range(3)]
        qd = [T[i][0] * Odd[0] + T[i][1] * Odd[1] + T[i][2] * Odd[2] for i in range(3)]
        # e_R = 1/2 [R_d^T R - R^T R_d]^vee
        eR = (
            0.5 * (_dot(d2, c1) - _dot(c2, d1)),
            0.5 * (_dot(d0, c2) - _dot(c0, d2)),
            0.5 * (_dot(d1, c0) - _dot(c1, d0)),
        )
        w = (wx, wy, wz)
        eW = (wx - q[0], wy - q[1], wz - q[2])
        wq = _cross(w, q)
        kR, kW = k.k_R, k.k_Omega
        t = [-kR * eR[i] - kW * eW[i] - wq[i] + qd[i] for i in range(3)]
        J = self._Jt
        Jw = [J[i][0] * wx + J[i][1] * wy + J[i][2] * wz for i in range(3)]
        gyro = _cross(w, Jw)
        u = np.array(
            [
                f,
                J[0][0] * t[0] + J[0][1] * t[1] + J[0][2] * t[2] + gyro[0],
                J[1][0] * t[0] + J[1][1] * t[1] + J[1][2] * t[2] + gyro[1],
                J[2][0] * t[0] + J[2][1] * t[1] + J[2][2] * t[2] + gyro[2],
            ]
        )
        return u, np.array([F0 / m, F1 / m, F2 / m - g])
