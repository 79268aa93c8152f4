"""``MinimumSnapSource``: the flat-output reference of a position trajectory."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Multiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from tcbf_drake.nominal import reference as ref


def yaw_profile(
    traj: PiecewisePolynomial,
    speed_threshold: float = 0.3,
    yaw_gain: float = 4.0,
    max_yaw_rate: float = 2.0,
    dt: float = 0.005,
) -> PiecewisePolynomial:
    """ψ_d(t) aligned with the horizontal velocity direction ``atan2(v_y, v_x)`` (Sec. 4.3).

    The raw heading is undefined at rest and spins arbitrarily fast when the horizontal speed
    passes near zero (e.g. a vertical climb), so ψ_d tracks it through a rate-limited
    first-order filter, integrated along the trajectory:
    ``ψ̇ = clip(k_ψ · w · wrap(atan2(v_y, v_x) − ψ), ±ψ̇_max)`` with the weight
    ``w = min(1, ‖v_xy‖/v_thr)`` — the yaw is held where the speed is near zero. ψ_d starts at
    the first heading whose speed exceeds ``v_thr`` (so a flight starting at that yaw has no
    jump). Integrated with Heun's method and returned as a cubic Hermite spline through samples
    every ``dt`` with the filter's rate as derivative data; since each step's increment is the
    trapezoid of its end rates, the spline's ψ̇ is their linear interpolation, so
    ``|ψ̇| ≤ ψ̇_max`` holds everywhere, not only at the samples.

    Args:
        traj: the position trajectory (minimum snap).
        speed_threshold: v_thr [m/s].  yaw_gain: k_ψ [1/s].  max_yaw_rate: ψ̇_max [rad/s].
        dt: [s] between the spline's samples.
    """
    t0, t1 = traj.start_time(), traj.end_time()
    ts = np.linspace(t0, t1, max(int(np.ceil((t1 - t0) / dt)) + 1, 2))
    h = ts[1] - ts[0]
    v = traj.derivative(1).vector_values(ts)
    speed = np.hypot(v[0], v[1])
    heading = np.arctan2(v[1], v[0])
    moving = speed > speed_threshold
    psi = np.zeros_like(ts)
    rate = np.zeros_like(ts)
    psi[0] = heading[int(np.argmax(moving))] if np.any(moving) else 0.0

    def filter_rate(k, psi_k):
        err = np.arctan2(np.sin(heading[k] - psi_k), np.cos(heading[k] - psi_k))
        w = min(1.0, speed[k] / speed_threshold)
        return float(np.clip(yaw_gain * w * err, -max_yaw_rate, max_yaw_rate))

    rate[0] = filter_rate(0, psi[0])
    for k in range(1, len(ts)):  # Heun's method: the spline's ψ̇ is then the linear
        rate[k] = filter_rate(k, psi[k - 1] + h * rate[k - 1])  # interpolation of the
        psi[k] = psi[k - 1] + 0.5 * h * (rate[k - 1] + rate[k])  # clipped rates, ≤ ψ̇_max
    return PiecewisePolynomial.CubicHermite(ts, psi.reshape(1, -1), rate.reshape(1, -1))


class MinimumSnapSource(Diagram):
    """Outputs the flat outputs ``p_d, v_d, a_d, j_d, s_d`` of a position trajectory and the
    velocity-aligned yaw ``ψ_d`` and its rate (layout in :mod:`tcbf_drake.nominal.reference`).

    .. pydrake_system::

        name: MinimumSnapSource
        output_ports:
        - reference

    The yaw follows the velocity direction through a rate-limited filter, see
    :func:`yaw_profile`. Before the trajectory's start and after its end the reference holds
    the end points (zero velocity and higher derivatives).

    A small Diagram of Drake's C++ systems (no Python callback per tick): a
    ``TrajectorySource`` of the position with ``output_derivative_order=4`` (its output is
    ``p, ṗ, p̈, p⃛, p⁗`` stacked, exactly the reference's first 15 entries), one of the yaw
    spline with order 1, both with ``zero_derivatives_beyond_limits``, and a ``Multiplexer``.
    :meth:`evaluate` is the same signal written out in Python (equal bit for bit, tested).

    Args:
        trajectory: (3×1) ``PiecewisePolynomial`` position [m], at least C⁴.
        speed_threshold: below this horizontal speed [m/s] the yaw is held.
        yaw: the yaw spline, if already computed by :func:`yaw_profile` for this trajectory
            and threshold (default: computed here).
    """

    def __init__(
        self,
        trajectory: PiecewisePolynomial,
        speed_threshold: float = 0.3,
        yaw: PiecewisePolynomial | None = None,
    ):
        super().__init__()
        if trajectory.rows() != 3 or trajectory.cols() != 1:
            raise ValueError(
                f"MinimumSnapSource: trajectory must be 3x1, got "
                f"{trajectory.rows()}x{trajectory.cols()}"
            )
        self.trajectory = trajectory
        self._derivs = [trajectory] + [trajectory.derivative(n) for n in range(1, 5)]
        self.yaw = yaw if yaw is not None else yaw_profile(trajectory, speed_threshold)
        self._yaw_rate = self.yaw.derivative(1)
        builder = DiagramBuilder()
        flat = builder.AddNamedSystem(
            "flat_outputs", TrajectorySource(trajectory, 4, zero_derivatives_beyond_limits=True)
        )
        yaw = builder.AddNamedSystem(
            "yaw", TrajectorySource(self.yaw, 1, zero_derivatives_beyond_limits=True)
        )
        mux = builder.AddNamedSystem("reference_mux", Multiplexer([15, 2]))
        builder.Connect(flat.get_output_port(), mux.get_input_port(0))
        builder.Connect(yaw.get_output_port(), mux.get_input_port(1))
        builder.ExportOutput(mux.get_output_port(), "reference")
        builder.BuildInto(self)
        self._port = self.GetOutputPort("reference")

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
