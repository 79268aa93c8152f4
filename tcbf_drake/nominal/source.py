"""``MinimumSnapSource``: the flat-output reference of a position trajectory."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from tcbf_drake.nominal import reference as ref


def yaw_profile(
    traj: PiecewisePolynomial, speed_threshold: float = 0.05, dt: float = 0.005
) -> PiecewisePolynomial:
    """ψ_d(t) aligned with the horizontal velocity, ``atan2(v_y, v_x)`` (Sec. 4.3), unwrapped.

    Where the horizontal speed is below ``speed_threshold`` [m/s] the yaw is held: at the
    start it takes the first defined heading (so a flight starting at that yaw has no jump),
    afterwards the last one. Returned as a cubic Hermite spline through samples every ``dt``
    with the analytic rate ``ψ̇ = (v_x a_y − v_y a_x)/(v_x² + v_y²)`` (0 where held).
    """
    t0, t1 = traj.start_time(), traj.end_time()
    ts = np.linspace(t0, t1, max(int(np.ceil((t1 - t0) / dt)) + 1, 2))
    v = traj.derivative(1).vector_values(ts)
    a = traj.derivative(2).vector_values(ts)
    speed2 = v[0] ** 2 + v[1] ** 2
    moving = speed2 > speed_threshold**2
    psi = np.arctan2(v[1], v[0])
    rate = np.where(moving, (v[0] * a[1] - v[1] * a[0]) / np.maximum(speed2, 1e-12), 0.0)
    if not np.any(moving):
        psi[:] = 0.0
    else:
        first = int(np.argmax(moving))
        held = psi[first]
        for k in range(len(ts)):
            if moving[k]:
                held = psi[k]
            psi[k] = held
        psi = np.unwrap(psi)
    return PiecewisePolynomial.CubicHermite(ts, psi.reshape(1, -1), rate.reshape(1, -1))


class MinimumSnapSource(LeafSystem):
    """Outputs the flat outputs ``p_d, v_d, a_d, j_d, s_d`` of a position trajectory and the
    velocity-aligned yaw ``ψ_d`` and its rate (layout in :mod:`tcbf_drake.nominal.reference`).

    .. pydrake_system::

        name: MinimumSnapSource
        output_ports:
        - reference

    Before the trajectory's start and after its end the reference holds the end points
    (zero velocity and higher derivatives).

    Args:
        trajectory: (3×1) ``PiecewisePolynomial`` position [m], at least C⁴.
        speed_threshold: below this horizontal speed [m/s] the yaw is held.
    """

    def __init__(self, trajectory: PiecewisePolynomial, speed_threshold: float = 0.05):
        super().__init__()
        if trajectory.rows() != 3 or trajectory.cols() != 1:
            raise ValueError(
                f"MinimumSnapSource: trajectory must be 3x1, got "
                f"{trajectory.rows()}x{trajectory.cols()}"
            )
        self.trajectory = trajectory
        self._derivs = [trajectory] + [trajectory.derivative(n) for n in range(1, 5)]
        self.yaw = yaw_profile(trajectory, speed_threshold)
        self._yaw_rate = self.yaw.derivative(1)
        self._port = self.DeclareVectorOutputPort("reference", ref.REFERENCE_SIZE, self._calc)

    def get_reference_output_port(self):
        return self._port

    def evaluate(self, t: float) -> np.ndarray:
        """The 17-vector reference at time ``t``."""
        t0, t1 = self.trajectory.start_time(), self.trajectory.end_time()
        tc = min(max(t, t0), t1)
        out = np.zeros(ref.REFERENCE_SIZE)
        out[ref.P_D] = self._derivs[0].value(tc).ravel()
        if t0 <= t <= t1:
            for n, sl in zip(range(1, 5), (ref.V_D, ref.A_D, ref.J_D, ref.S_D), strict=True):
                out[sl] = self._derivs[n].value(tc).ravel()
            out[ref.YAW_RATE] = self._yaw_rate.value(tc)[0, 0]
        out[ref.YAW] = self.yaw.value(tc)[0, 0]
        return out

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self.evaluate(context.get_time()))
