"""``LqrController``: an LQR about hover, designed on the linearized ``QuadrotorPlant``.

The 18-number state has six directions that leave SO(3) (not stabilizable), so the LQR is
designed in 12 local coordinates ``ξ = (δp, δv, δθ, δΩ)`` with the rotation-vector chart at
hover, ``R ≈ I + [δθ]∧``:

1. ``Linearize`` the (float) ``QuadrotorPlant`` at hover (yaw 0, ω²_i = mg/(4k_F)) →
   ``A₁₈``, ``B₁₈`` (input ω²); ``B = B₁₈ · mixer⁻¹`` turns the input into ``(f, M)``.
2. ``T`` (18×12) maps ``ξ`` to ``δx`` (``δR = [δθ]∧``, row-major); ``A = T⁺A₁₈T``,
   ``B = T⁺B`` with ``T⁺`` the pseudo-inverse (exact: ``A₁₈T`` lies in the range of ``T``).
3. ``K`` from Drake's ``LinearQuadraticRegulator(A, B, Q, R)``.

At run time the error is expressed in the reference's yaw frame ``R_ψ = R_z(ψ_d)`` (hover is
yaw-invariant): ``δp = R_ψᵀ(p − p_d)``, ``δv = R_ψᵀ(v − v_d)``,
``δθ = ½[R_ψᵀR − RᵀR_ψ]∨``, ``δΩ = Ω − (0, 0, ψ̇_d)``, and
``u_nom = (m (g + a_{d,z}), 0, 0, 0) − K ξ``. Only the vertical acceleration is fed forward,
so this controller is meant for slow paths.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.controllers import LinearQuadraticRegulator
from pydrake.systems.primitives import Linearize

from tcbf_drake.nominal import reference as ref
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams, load_vehicle, mixer_matrix


def chart_matrix() -> np.ndarray:
    """``T`` (18×12): ``δx = T ξ`` at hover (yaw 0), ``ξ = (δp, δv, δθ, δΩ)``."""
    T = np.zeros((qs.NUM_STATES, 12))
    T[0:6, 0:6] = np.eye(6)
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1.0
        T[qs.R, 6 + i] = qs.hat(e).reshape(9)
    T[qs.W, 9:12] = np.eye(3)
    return T


def hover_linearization(params: QuadrotorParams):
    """``(A, B)`` of the 12-state chart model with input ``(f, M)`` (see module docstring)."""
    from tcbf_drake.quadrotor.plant import QuadrotorPlant

    plant = QuadrotorPlant(params, projection_period=0.0)
    ctx = plant.CreateDefaultContext()
    ctx.SetContinuousState(qs.QuadrotorState.hover())
    plant.get_rotor_speeds_squared_input_port().FixValue(ctx, np.full(4, params.hover_omega2))
    lin = Linearize(
        plant,
        ctx,
        input_port_index=plant.get_rotor_speeds_squared_input_port().get_index(),
        output_port_index=plant.get_state_output_port().get_index(),
    )
    T = chart_matrix()
    Tp = np.linalg.pinv(T)
    B18 = lin.B() @ np.linalg.inv(mixer_matrix(params))
    return Tp @ lin.A() @ T, Tp @ B18


class LqrController(ref.NominalController):
    """LQR about hover tracking the flat-output reference (see module docstring).

    .. pydrake_system::

        name: LqrController
        input_ports:
        - state
        - reference
        output_ports:
        - u_nom

    Meets the nominal-controller contract of :mod:`tcbf_drake.nominal.reference`.

    Args:
        params: vehicle parameters.
        Q: 12×12 state weight (default diag: 10 on δp, 1 on δv, 1 on δθ, 0.1 on δΩ).
        R: 4×4 input weight (default diag(1, 100, 100, 100) on (f, M)).
    """

    def __init__(self, params: QuadrotorParams | None = None, Q=None, R=None):
        super().__init__()
        self.params = params if params is not None else load_vehicle()
        A, B = hover_linearization(self.params)
        Q = np.diag([10.0] * 3 + [1.0] * 3 + [1.0] * 3 + [0.1] * 3) if Q is None else Q
        R = np.diag([1.0, 100.0, 100.0, 100.0]) if R is None else R
        self.A, self.B = A, B
        self.K, self.S = LinearQuadraticRegulator(A, B, np.asarray(Q), np.asarray(R))

    def compute(self, x, r) -> np.ndarray:
        X = qs.QuadrotorState(x)
        c, s = np.cos(r[ref.YAW]), np.sin(r[ref.YAW])
        Rpsi = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        Rl = Rpsi.T @ X.R
        xi = np.concatenate(
            [
                Rpsi.T @ (X.p - r[ref.P_D]),
                Rpsi.T @ (X.v - r[ref.V_D]),
                0.5 * qs.vee(Rl - Rl.T),
                X.Omega - np.array([0.0, 0.0, r[ref.YAW_RATE]]),
            ]
        )
        u0 = np.array([self.params.mass * (self.params.gravity + r[ref.A_D][2]), 0.0, 0.0, 0.0])
        return u0 - self.K @ xi
