"""``MinimumSnapSource``: the flat-output reference of a position trajectory."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import AbstractParameterIndex, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from tcbf_drake.drake_compat import Shared, shared_value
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


def _check_trajectory(trajectory) -> None:
    if trajectory.rows() != 3 or trajectory.cols() != 1:
        raise ValueError(
            f"MinimumSnapSource: trajectory must be 3x1, got "
            f"{trajectory.rows()}x{trajectory.cols()}"
        )


def _stacked(trajectories) -> PiecewisePolynomial:
    """One ``PiecewisePolynomial`` whose rows are those of ``trajectories`` (same breaks),
    stacked: its ``value(t)`` equals the trajectories' values, stacked, bit for bit (the same
    polynomials evaluated by the same code), in one call."""
    first = trajectories[0]
    segments = [
        np.vstack([np.asarray(tr.getPolynomialMatrix(k)) for tr in trajectories])
        for k in range(first.get_number_of_segments())
    ]
    return PiecewisePolynomial(segments, first.get_segment_times())


class ReferencePlan:
    """The reference of one trajectory, ready to evaluate: what a :class:`MinimumSnapSource`
    holds in its context (its ``plan`` parameter), so that one source flies any trajectory.

    Shared, never copied, between contexts (:func:`~tcbf_drake.drake_compat.shared_value`):
    treat it as immutable.

    Args:
        trajectory: (3×1) ``PiecewisePolynomial`` position [m], at least C⁴.
        yaw: its yaw spline (:func:`yaw_profile`).
    """

    def __init__(self, trajectory: PiecewisePolynomial, yaw: PiecewisePolynomial):
        _check_trajectory(trajectory)
        self.trajectory, self.yaw = trajectory, yaw
        self.t0, self.t1 = trajectory.start_time(), trajectory.end_time()
        derivs = [trajectory] + [trajectory.derivative(n) for n in range(1, 5)]
        self._flat = _stacked(derivs)  # p, ṗ, p̈, p⃛, p⁗ (15)
        # the yaw spline has a segment per 5 ms: stacking it with its rate would cost more to
        # build (≈ 30 µs a segment) than the second call per tick costs in a flight
        self._yaw_rate = yaw.derivative(1)

    def fill(self, t: float, out: np.ndarray) -> None:
        """Write the 17-vector reference at ``t`` into ``out``: inside ``[t0, t1]`` the flat
        outputs and the yaw with its rate; outside, the end point held and every derivative
        zero (Drake's ``zero_derivatives_beyond_limits``)."""
        tc = min(max(t, self.t0), self.t1)
        flat = self._flat.value(tc)
        if self.t0 <= t <= self.t1:
            out[0:15] = flat[:, 0]
            out[ref.YAW_RATE] = self._yaw_rate.value(tc)[0, 0]
        else:
            out[0:3] = flat[0:3, 0]
            out[3:15] = 0.0
            out[ref.YAW_RATE] = 0.0
        out[ref.YAW] = self.yaw.value(tc)[0, 0]


class MinimumSnapSource(LeafSystem):
    """Outputs the flat outputs ``p_d, v_d, a_d, j_d, s_d`` of a position trajectory and the
    velocity-aligned yaw ``ψ_d`` and its rate (layout in :mod:`tcbf_drake.nominal.reference`).

    .. pydrake_system::

        name: MinimumSnapSource
        output_ports:
        - reference

    The yaw follows the velocity direction through a rate-limited filter, see
    :func:`yaw_profile`. Before the trajectory's start and after its end the reference holds
    the end points (zero velocity and higher derivatives).

    **The trajectory is a parameter.** The context's abstract parameter ``plan`` holds a
    :class:`ReferencePlan` (default: the constructor's trajectory); :meth:`set_plan` puts
    another one into a context, so one source (and one navigation diagram) flies any
    trajectory without being built again (:meth:`tcbf_drake.builder.NavigationDiagram.
    with_world`). Per tick one Python callback evaluates the five position derivatives as one
    stacked ``PiecewisePolynomial`` and the yaw spline and its rate: bit for bit what
    Drake's ``TrajectorySource`` of the trajectory and its derivatives gives, and
    :meth:`evaluate`, the same signal written out per derivative (tested).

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
        _check_trajectory(trajectory)
        self.speed_threshold = float(speed_threshold)
        self.trajectory = trajectory
        self._derivs = [trajectory] + [trajectory.derivative(n) for n in range(1, 5)]
        self.yaw = yaw if yaw is not None else yaw_profile(trajectory, speed_threshold)
        self._yaw_rate = self.yaw.derivative(1)
        self.default_plan = ReferencePlan(trajectory, self.yaw)
        self._plan = self.DeclareAbstractParameter(shared_value(self.default_plan))
        self._port = self.DeclareVectorOutputPort(
            "reference",
            ref.REFERENCE_SIZE,
            self._calc,
            prerequisites_of_calc={
                self.time_ticket(),
                self.abstract_parameter_ticket(AbstractParameterIndex(self._plan)),
            },
        )

    def _calc(self, context, output):
        plan = context.get_abstract_parameter(self._plan).get_value().value
        plan.fill(context.get_time(), output.get_mutable_value())

    def make_plan(self, trajectory: PiecewisePolynomial, yaw=None) -> ReferencePlan:
        """The :class:`ReferencePlan` of another trajectory (its yaw computed with this
        source's speed threshold unless given)."""
        if yaw is None:
            yaw = yaw_profile(trajectory, self.speed_threshold)
        return ReferencePlan(trajectory, yaw)

    def set_plan(self, context, plan: ReferencePlan) -> None:
        """Fly ``plan`` (a :class:`ReferencePlan`) in ``context`` (this system's context)."""
        if not isinstance(plan, ReferencePlan):
            raise TypeError(
                f"MinimumSnapSource.set_plan: expected a ReferencePlan, got {type(plan).__name__}"
            )
        context.get_mutable_abstract_parameter(self._plan).set_value(Shared(plan))

    def plan_of(self, context) -> ReferencePlan:
        """The :class:`ReferencePlan` ``context`` flies."""
        return context.get_abstract_parameter(self._plan).get_value().value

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
