"""``WitnessMapBlock``: the witness map and simulation function of a transfer as a LeafSystem.

Not a Drake witness *function* (``MakeWitnessFunction``, zero-crossing detection): this block
evaluates the witness *map* ``Π`` of eq. (4) and the simulation function at ``(Π(x2), x2)``.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import AbstractParameterIndex, LeafSystem, ValueProducer

from tcbf_drake.core.transfer import TransferEvaluation, TransferredBarrier
from tcbf_drake.drake_compat import Shared, object_value, shared_value


class WitnessMapBlock(LeafSystem):
    """Evaluates steps 1-4 of Algorithm 1 on the concrete state (built on the transfer core).

    .. pydrake_system::

        name: WitnessMapBlock
        input_ports:
        - state
        output_ports:
        - x1_bar
        - V
        - grad_x2_V
        - D_pi
        - b2
        - evaluation
        - V_b2

    * ``x1_bar`` (n1): ``Π(x2)``.  ``V`` (1): ``V(Π(x2), x2)``.
    * ``grad_x2_V`` (n2): ``∇x2 V(Π(x2), x2)``.  ``D_pi`` (n1·n2): ``DΠ(x2)`` row-major.
    * ``b2`` (N): the transferred barrier per obstacle (eq. 8).
    * ``evaluation`` (abstract): the full :class:`TransferEvaluation`.
    * ``V_b2`` (1 + N): ``(V̄, b2)`` from :meth:`TransferredBarrier.V_and_b2` (a closed form
      for the paper's instance), without the derivatives: what the navigation diagram logs at
      every tick.

    The other outputs share one cached evaluation per state.

    **The transfer is a parameter.** The context's abstract parameter ``transfer`` holds the
    :class:`TransferredBarrier` (default: the constructor's); :meth:`set_transfer` puts another
    one of the same sizes into a context (another world of the same shape: its obstacles
    moved, :meth:`tcbf_drake.builder.NavigationDiagram.with_world`).
    """

    def __init__(self, transfer: TransferredBarrier):
        super().__init__()
        self.transfer = transfer
        n1, n2 = transfer.sigma1.num_states, transfer.sigma2.num_states
        self._sizes = (n1, n2, transfer.num_constraints)
        self._transfer = self.DeclareAbstractParameter(shared_value(transfer))
        self._state = self.DeclareVectorInputPort("state", n2)
        inputs = {
            self._state.ticket(),
            self.abstract_parameter_ticket(AbstractParameterIndex(self._transfer)),
        }
        self._cache = self.DeclareCacheEntry(
            "evaluation",
            ValueProducer(allocate=object_value, calc=self._calc_eval),
            prerequisites_of_calc=inputs,
        )
        self._ports = {}
        for name, size, fn in (
            ("x1_bar", n1, lambda ev: ev.x1_bar),
            ("V", 1, lambda ev: [ev.V_bar]),
            ("grad_x2_V", n2, lambda ev: ev.grad_x2_V),
            ("D_pi", n1 * n2, lambda ev: ev.D_pi.reshape(-1)),
            ("b2", transfer.num_constraints, lambda ev: ev.b2),
        ):
            self._ports[name] = self.DeclareVectorOutputPort(
                name, size, self._make_calc(fn), prerequisites_of_calc={self._cache.ticket()}
            )
        self._ports["V_b2"] = self.DeclareVectorOutputPort(
            "V_b2",
            1 + transfer.num_constraints,
            self._calc_V_b2,
            prerequisites_of_calc=inputs,
        )
        self._ports["V_min_b2"] = self.DeclareVectorOutputPort(
            "V_min_b2", 2, self._calc_V_min_b2, prerequisites_of_calc=inputs
        )
        self._ports["evaluation"] = self.DeclareAbstractOutputPort(
            "evaluation",
            object_value,
            lambda ctx, out: out.set_value(self._evaluation(ctx)),
            prerequisites_of_calc={self._cache.ticket()},
        )

    def transfer_of(self, context) -> TransferredBarrier:
        """The :class:`TransferredBarrier` ``context`` evaluates."""
        return context.get_abstract_parameter(self._transfer).get_value().value

    def set_transfer(self, context, transfer: TransferredBarrier) -> None:
        """Evaluate ``transfer`` in ``context`` (this system's context).

        Raises:
            ValueError: its state sizes or number of obstacles differ from this block's.
        """
        sizes = (transfer.sigma1.num_states, transfer.sigma2.num_states, transfer.num_constraints)
        if sizes != self._sizes:
            raise ValueError(
                f"WitnessMapBlock.set_transfer: (n1, n2, obstacles) = {sizes}, but this block "
                f"was built for {self._sizes}"
            )
        context.get_mutable_abstract_parameter(self._transfer).set_value(Shared(transfer))

    def _calc_V_b2(self, context, output):
        V_bar, b2 = self.transfer_of(context).V_and_b2(self._state.Eval(context))
        out = output.get_mutable_value()
        out[0] = V_bar
        out[1:] = b2

    def _calc_V_min_b2(self, context, output):
        V_bar, b2 = self.transfer_of(context).V_and_b2(self._state.Eval(context))
        out = output.get_mutable_value()
        out[0] = V_bar
        out[1] = float(np.min(b2)) if len(b2) else np.inf

    def _calc_eval(self, context, value):
        value.set_value(self.transfer_of(context).evaluate(self._state.Eval(context)))

    def _evaluation(self, context) -> TransferEvaluation:
        return self._cache.Eval(context)

    def _make_calc(self, fn):
        def calc(context, output):
            output.SetFromVector(np.asarray(fn(self._evaluation(context)), dtype=float))

        return calc

    def get_state_input_port(self):
        return self._state

    def get_x1_bar_output_port(self):
        return self._ports["x1_bar"]

    def get_V_output_port(self):
        return self._ports["V"]

    def get_grad_x2_V_output_port(self):
        return self._ports["grad_x2_V"]

    def get_D_pi_output_port(self):
        return self._ports["D_pi"]

    def get_b2_output_port(self):
        return self._ports["b2"]

    def get_evaluation_output_port(self):
        return self._ports["evaluation"]

    def get_V_b2_output_port(self):
        return self._ports["V_b2"]

    def get_V_min_b2_output_port(self):
        """``(V̄, min_i b2_i)``: what the logger records at every tick among many obstacles."""
        return self._ports["V_min_b2"]
