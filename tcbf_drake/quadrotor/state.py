"""The quadrotor state layout, written once. Every system reading ``x2`` uses this view.

``x2 = (p, v, R, Ω) ∈ R³ × R³ × SO(3) × R³``, 18 numbers:

======  =========  ===============================================================
index   symbol     meaning
======  =========  ===============================================================
0:3     p          position of the body origin in the world frame W [m] (z up)
3:6     v          velocity of the body origin in W [m/s]
6:15    R          rotation R_WB (body to world), stored **row-major**:
                   ``x[6:15] = (R00, R01, R02, R10, R11, R12, R20, R21, R22)``,
                   so ``R = x[6:15].reshape(3, 3)`` and the body z axis ``R e3`` is
                   ``x[[8, 11, 14]]``
15:18   Ω          angular velocity of B in W, expressed in the body frame [rad/s]
======  =========  ===============================================================
"""

from __future__ import annotations

import contextlib

import numpy as np
from pydrake.math import RotationMatrix

NUM_STATES = 18
P = slice(0, 3)
V = slice(3, 6)
R = slice(6, 15)
W = slice(15, 18)
BODY_Z = [8, 11, 14]
STATE_NAMES = (
    ["x", "y", "z", "vx", "vy", "vz"]
    + [f"R{i}{j}" for i in range(3) for j in range(3)]
    + ["wx", "wy", "wz"]
)


class QuadrotorState:
    """Named view of an 18-vector quadrotor state (any scalar type). See module docstring."""

    __slots__ = ("x",)

    def __init__(self, x):
        x = np.asarray(x).reshape(-1)
        if x.shape != (NUM_STATES,):
            raise ValueError(f"QuadrotorState: expected 18 numbers, got shape {x.shape}")
        self.x = x

    @property
    def p(self) -> np.ndarray:
        return self.x[P]

    @property
    def v(self) -> np.ndarray:
        return self.x[V]

    @property
    def R(self) -> np.ndarray:
        return self.x[R].reshape(3, 3)

    @property
    def Omega(self) -> np.ndarray:
        return self.x[W]

    @property
    def body_z(self) -> np.ndarray:
        return self.x[BODY_Z]

    @staticmethod
    def pack(p, v, R_WB, Omega) -> np.ndarray:
        """Assemble the 18-vector from its parts."""
        return np.concatenate(
            [
                np.asarray(p).reshape(3),
                np.asarray(v).reshape(3),
                np.asarray(R_WB).reshape(9),
                np.asarray(Omega).reshape(3),
            ]
        )

    @staticmethod
    def hover(p=(0.0, 0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
        """State at rest at ``p`` with yaw ``yaw`` [rad]."""
        c, s = np.cos(yaw), np.sin(yaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return QuadrotorState.pack(p, np.zeros(3), Rz, np.zeros(3))


def hat(w) -> np.ndarray:
    """``[w]∧`` ∈ so(3) (any scalar type)."""
    return np.array([[0 * w[0], -w[2], w[1]], [w[2], 0 * w[0], -w[0]], [-w[1], w[0], 0 * w[0]]])


def vee(S) -> np.ndarray:
    """``[S]∨`` for skew-symmetric S."""
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def so3_error(x) -> float:
    """``‖RᵀR − I‖_F`` of the rotation stored in ``x``."""
    Rm = np.asarray(x, dtype=float)[R].reshape(3, 3)
    return float(np.linalg.norm(Rm.T @ Rm - np.eye(3)))


def project_to_so3(Rm) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to ``Rm``, with det = +1: Drake's C++
    ``RotationMatrix.ProjectToRotationMatrix`` (equal to the SVD form to 1e-15, tested), or
    the SVD form where Drake refuses the matrix (``det ≤ 0`` or non-finite)."""
    Rm = np.asarray(Rm, dtype=float)
    with contextlib.suppress(RuntimeError, ValueError):  # refused: the SVD form below
        return RotationMatrix.ProjectToRotationMatrix(Rm).matrix()
    U, _, Vt = np.linalg.svd(Rm)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def cross(a, b) -> np.ndarray:
    """``a × b`` for 3-vectors of floats, without ``np.cross``'s per-call overhead (~10×)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
