"""Single integrator → unicycle, end to end as a Drake diagram with the tCBF filter.

The transfer itself is :func:`tcbf_drake.core.instances.unicycle_instance`; this module adds
the LeafSystems around it: a ``UnicyclePlant`` (TemplateSystem), a go-to-goal nominal
controller on the look-ahead point, and :func:`MakeUnicycleDiagram` wiring
plant → controller → ``TcbfFilter`` (the same generic filter as the quadrotor's) → plant.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem, LeafSystem_
from pydrake.systems.primitives import LogVectorOutput, ZeroOrderHold
from pydrake.systems.scalar_conversion import TemplateSystem

from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.safety.filter import FilterConfig, TcbfFilter


@TemplateSystem.define("UnicyclePlant_")
def UnicyclePlant_(T):
    class Impl(LeafSystem_[T]):
        """Unicycle ``ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω``.

        .. pydrake_system::

            name: UnicyclePlant
            input_ports:
            - u
            output_ports:
            - state

        ``u = (v [m/s], ω [rad/s])``; ``state = (x [m], y [m], θ [rad])``.
        """

        def _construct(self, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._u = self.DeclareVectorInputPort("u", 2)
            self.DeclareContinuousState(3)
            self._y = self.DeclareVectorOutputPort(
                "state",
                3,
                lambda ctx, out: out.SetFromVector(
                    ctx.get_continuous_state_vector().CopyToVector()
                ),
                prerequisites_of_calc={self.all_state_ticket()},
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, converter=converter)

        def get_u_input_port(self):
            return self._u

        def get_state_output_port(self):
            return self._y

        def DoCalcTimeDerivatives(self, context, derivatives):
            from pydrake.math import cos, sin

            x = context.get_continuous_state_vector().CopyToVector()
            u = self._u.Eval(context)
            derivatives.get_mutable_vector().SetFromVector(
                np.array([u[0] * cos(x[2]), u[0] * sin(x[2]), u[1]])
            )

    return Impl


UnicyclePlant = UnicyclePlant_[None]


class GoToGoalController(LeafSystem):
    """Nominal controller: drive the look-ahead point ``q`` straight to ``goal``,
    ``q̇_des = k (goal − q)`` saturated at ``v_max``, mapped through ``Jq(θ)⁻¹``.

    .. pydrake_system::

        name: GoToGoalController
        input_ports:
        - state
        output_ports:
        - u_nom
    """

    def __init__(self, goal, lookahead: float = 0.2, gain: float = 1.0, v_max: float = 1.0):
        super().__init__()
        self.goal = np.asarray(goal, dtype=float)
        self.ell, self.k, self.v_max = float(lookahead), float(gain), float(v_max)
        self._x = self.DeclareVectorInputPort("state", 3)
        self._u = self.DeclareVectorOutputPort("u_nom", 2, self._calc)

    def get_state_input_port(self):
        return self._x

    def get_u_nom_output_port(self):
        return self._u

    def _calc(self, context, output: BasicVector):
        x = self._x.Eval(context)
        c, s = np.cos(x[2]), np.sin(x[2])
        q = x[:2] + self.ell * np.array([c, s])
        qd = self.k * (self.goal - q)
        n = np.linalg.norm(qd)
        if n > self.v_max:
            qd *= self.v_max / n
        Jq = np.array([[c, -self.ell * s], [s, self.ell * c]])
        output.SetFromVector(np.linalg.solve(Jq, qd))


@dataclass
class UnicycleDiagram:
    diagram: object
    plant: object
    controller: GoToGoalController
    filter: TcbfFilter | None
    loggers: dict = field(default_factory=dict)


def MakeUnicycleDiagram(
    transfer: TransferredBarrier,
    goal,
    *,
    use_filter: bool = True,
    rate: float = 100.0,
    u_max=(1.5, 3.0),
) -> UnicycleDiagram:
    """Plant → go-to-goal controller → ``TcbfFilter`` (or a hold) → plant, with loggers.

    ``u_max``: box ``|v| ≤ v_max, |ω| ≤ ω_max`` given to the filter as a polytope.
    """
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("unicycle", UnicyclePlant())
    ell = float(np.linalg.norm(transfer.sigma2.g(np.zeros(3))))  # look-ahead ℓ = ‖q(0)‖
    ctrl = builder.AddNamedSystem("go_to_goal", GoToGoalController(goal, lookahead=ell))
    builder.Connect(plant.get_state_output_port(), ctrl.get_state_input_port())
    loggers = {}
    filt = None
    if use_filter:
        vmax, wmax = u_max
        G = np.vstack([np.eye(2), -np.eye(2)])
        h = np.array([vmax, wmax, vmax, wmax])
        verts = np.array([[a * vmax, b * wmax] for a in (-1, 1) for b in (-1, 1)])
        filt = builder.AddNamedSystem(
            "tcbf_filter", TcbfFilter(transfer, G, h, FilterConfig(rate=rate), verts)
        )
        builder.Connect(plant.get_state_output_port(), filt.get_state_input_port())
        builder.Connect(ctrl.get_u_nom_output_port(), filt.get_u_nom_input_port())
        u = filt.get_u_safe_output_port()
        loggers["min_b2"] = LogVectorOutput(filt.get_min_b2_output_port(), builder, 1 / rate)
        loggers["status"] = LogVectorOutput(filt.get_status_output_port(), builder, 1 / rate)
    else:
        hold = builder.AddNamedSystem("hold", ZeroOrderHold(1 / rate, 2))
        builder.Connect(ctrl.get_u_nom_output_port(), hold.get_input_port())
        u = hold.get_output_port()
    builder.Connect(u, plant.get_u_input_port())
    loggers["state"] = LogVectorOutput(plant.get_state_output_port(), builder, 1 / rate)
    loggers["u"] = LogVectorOutput(u, builder, 1 / rate)
    diagram = builder.Build()
    return UnicycleDiagram(diagram, plant, ctrl, filt, loggers)
