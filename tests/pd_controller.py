"""A nominal controller written to README's contract only (ports ``state``, ``reference``,
``u_nom``; no ``a_nom``), as a user would write one: a cascaded PD with a stiffer attitude loop
than the SE(3) controller's and an axis-angle attitude error. The filter was not designed around
it; the suite flies it to show that safety does not depend on which controller is plugged in.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem


class CascadedPd(LeafSystem):
    """Position PD → thrust vector → attitude PD (``k_q``, ``k_w`` per unit inertia on roll
    and pitch; ``k_yaw``, ``k_wz`` on yaw, where the rotors have little authority).

    Args:
        params: vehicle parameters (mass, gravity, J).
        k_p, k_d: position gains [1/s², 1/s].  k_q, k_w: attitude gains [1/s², 1/s].
        k_yaw, k_wz: yaw gains [1/s², 1/s].  max_tilt_deg: the thrust vector's tilt limit.
    """

    def __init__(
        self,
        params,
        k_p=6.0,
        k_d=4.5,
        k_q=700.0,
        k_w=50.0,
        k_yaw=40.0,
        k_wz=12.0,
        max_tilt_deg=50.0,
    ):
        super().__init__()
        self.m, self.g = params.mass, params.gravity
        self.J = np.asarray(params.J, dtype=float)
        self.k_p, self.k_d = k_p, k_d
        self.kq = np.array([k_q, k_q, k_yaw])
        self.kw = np.array([k_w, k_w, k_wz])
        self.tan_tilt = math.tan(math.radians(max_tilt_deg))
        self._x = self.DeclareVectorInputPort("state", 18)
        self._r = self.DeclareVectorInputPort("reference", 17)
        self._u = self.DeclareVectorOutputPort("u_nom", 4, self._calc)

    def get_state_input_port(self):
        return self._x

    def get_reference_input_port(self):
        return self._r

    def get_u_nom_output_port(self):
        return self._u

    def compute(self, x, r):
        p, v, R, w = x[0:3], x[3:6], x[6:15].reshape(3, 3), x[15:18]
        a = r[6:9] + self.k_p * (r[0:3] - p) + self.k_d * (r[3:6] - v)
        F = self.m * (a + np.array([0.0, 0.0, self.g]))
        F[2] = max(F[2], 0.2 * self.m * self.g)
        horiz = math.hypot(F[0], F[1])
        if horiz > self.tan_tilt * F[2]:
            F[0:2] *= self.tan_tilt * F[2] / horiz
        f = float(F @ R[:, 2])
        zd = F / np.linalg.norm(F)
        psi = r[15]
        xc = np.array([math.cos(psi), math.sin(psi), 0.0])
        yd = np.cross(zd, xc)
        yd /= np.linalg.norm(yd)
        Rd = np.column_stack([np.cross(yd, zd), yd, zd])
        E = Rd.T @ R
        s = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
        sn = np.linalg.norm(s)
        angle = math.atan2(sn, 0.5 * (np.trace(E) - 1.0))
        e = s * (angle / sn) if sn > 1e-12 else s
        M = self.J @ (-self.kq * e - self.kw * (w - np.array([0.0, 0.0, r[16]])))
        M += np.cross(w, self.J @ w)
        return np.array([f, M[0], M[1], M[2]])

    def _calc(self, context, output):
        output.SetFromVector(self.compute(self._x.Eval(context), self._r.Eval(context)))
