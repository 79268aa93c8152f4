"""The flat-output reference and the nominal-controller contract.

Reference vector (17 numbers), produced by ``MinimumSnapSource`` and read by every nominal
controller, all in the world frame W (z up):

=======  ======  ==========================================
index    symbol  meaning [unit]
=======  ======  ==========================================
0:3      p_d     desired position [m]
3:6      v_d     desired velocity [m/s]
6:9      a_d     desired acceleration [m/s²]
9:12     j_d     desired jerk [m/s³]
12:15    s_d     desired snap [m/s⁴]
15       ψ_d     desired yaw [rad] (unwrapped, continuous)
16       ψ̇_d     desired yaw rate [rad/s]
=======  ======  ==========================================

**Nominal-controller contract.** A nominal controller is a ``LeafSystem`` (or ``Diagram``)
with

* input port ``state`` (18): the quadrotor state, layout :mod:`tcbf_drake.quadrotor.state`;
* input port ``reference`` (17): this vector;
* output port ``u_nom`` (4): ``(f [N], M_x, M_y, M_z [N m])``, thrust along the body z axis
  and moment in the body frame,

and accessors ``get_state_input_port()``, ``get_reference_input_port()``,
``get_u_nom_output_port()``. Optionally:

* output port ``a_nom`` (3) (optional): the desired acceleration ``a`` [m/s²] in W, gravity
  included (the SE(3) controller's ``F_d/m − g e3``). The default ``braking`` formulation reads
  it as a hint for its QP's target only (without it: the acceleration ``u_nom``'s moments steer
  toward, :meth:`~tcbf_drake.safety.braking.BrakingFormulation.intent`); its safety does not
  depend on it. The ``acceleration`` formulation needs it (without it, it uses the
  acceleration ``u_nom`` realises, ``(f/m) R e3 − g e3``, and its correction can fight the
  controller's attitude loop). Accessor ``get_a_nom_output_port()``.

:class:`NominalController` provides all of that for a subclass
that implements ``compute(x, r)`` (and the optional ``a_nom`` port when it also implements
``desired_acceleration(x, r)``); :func:`check_controller_contract` verifies any system.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from tcbf_drake.drake_compat import object_value

REFERENCE_SIZE = 17
P_D, V_D, A_D, J_D, S_D = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
YAW, YAW_RATE = 15, 16
U_NOM_SIZE = 4
A_NOM_SIZE = 3


class NominalController(LeafSystem):
    """Base class that declares the contract's ports and accessors; a subclass implements
    :meth:`compute` ``(x (18), r (17)) -> u_nom (4)``, and optionally
    ``desired_acceleration(x, r) -> a_nom (3)``, which adds the ``a_nom`` output port."""

    def __init__(self):
        super().__init__()
        if not callable(getattr(self, "compute", None)):
            raise TypeError(f"{type(self).__name__}: a NominalController defines compute(x, r)")
        self._state = self.DeclareVectorInputPort("state", 18)
        self._ref = self.DeclareVectorInputPort("reference", REFERENCE_SIZE)
        # u_nom and a_nom share one evaluation per (state, reference): a cache entry
        inputs = {self._state.ticket(), self._ref.ticket()}
        self._both = self.DeclareCacheEntry(
            "u_nom_and_a_nom",
            ValueProducer(allocate=object_value, calc=self._calc_both),
            prerequisites_of_calc=inputs,
        )
        only_cache = {self._both.ticket()}
        self._out = self.DeclareVectorOutputPort(
            "u_nom", U_NOM_SIZE, self._calc_u_nom, prerequisites_of_calc=only_cache
        )
        self._a_out = None
        if callable(getattr(self, "desired_acceleration", None)):
            self._a_out = self.DeclareVectorOutputPort(
                "a_nom", A_NOM_SIZE, self._calc_a_nom, prerequisites_of_calc=only_cache
            )

    def compute_both(self, x, r):
        """``(u_nom, a_nom or None)`` in one evaluation (what the output ports read).

        Default: :meth:`compute` and, when defined, ``desired_acceleration``; a subclass that
        shares work between them overrides this."""
        a = self.desired_acceleration(x, r) if self._a_out is not None else None
        return self.compute(x, r), a

    def get_state_input_port(self):
        return self._state

    def get_reference_input_port(self):
        return self._ref

    def get_u_nom_output_port(self):
        return self._out

    def get_a_nom_output_port(self):
        """The optional ``a_nom`` output (``None`` when the controller has none)."""
        return self._a_out

    def _calc_both(self, context, value):
        value.set_value(self.compute_both(self._state.Eval(context), self._ref.Eval(context)))

    def _calc_u_nom(self, context, output: BasicVector):
        output.SetFromVector(self._both.Eval(context)[0])

    def _calc_a_nom(self, context, output: BasicVector):
        output.SetFromVector(self._both.Eval(context)[1])


def check_controller_contract(system) -> None:
    """Raise ``TypeError`` if ``system`` does not meet the nominal-controller contract: inputs
    ``state`` (18) and ``reference`` (:data:`REFERENCE_SIZE`), output ``u_nom`` (4: f [N],
    M [N m]), optional output ``a_nom`` (3, m/s²), and the accessors
    ``get_state_input_port``, ``get_reference_input_port``, ``get_u_nom_output_port``. The
    message names the system and the port, and what was expected and got."""
    who = f"nominal controller {system.get_name() or type(system).__name__!r}"
    contract = "the contract is inputs 'state' (18), 'reference' (17), output 'u_nom' (4)"
    expected = {"state": 18, "reference": REFERENCE_SIZE}
    for name, size in expected.items():
        if not system.HasInputPort(name):
            raise TypeError(f"{who}: missing input port '{name}' ({size}); {contract}")
        got = system.GetInputPort(name).size()
        if got != size:
            raise TypeError(f"{who}: input port '{name}' must have size {size}, got {got}")
    if not system.HasOutputPort("u_nom"):
        raise TypeError(f"{who}: missing output port 'u_nom' ({U_NOM_SIZE}: f, M); {contract}")
    got = system.GetOutputPort("u_nom").size()
    if got != U_NOM_SIZE:
        raise TypeError(
            f"{who}: output port 'u_nom' must have size {U_NOM_SIZE} (f [N], M [N m]), got {got}"
        )
    if system.HasOutputPort("a_nom") and system.GetOutputPort("a_nom").size() != A_NOM_SIZE:
        got = system.GetOutputPort("a_nom").size()
        raise TypeError(
            f"{who}: the optional output port 'a_nom' must have size {A_NOM_SIZE} (m/s²), got {got}"
        )
    for accessor in ("get_state_input_port", "get_reference_input_port", "get_u_nom_output_port"):
        if not hasattr(system, accessor):
            raise TypeError(f"{who}: lacks the accessor {accessor}()")


def hover_reference(p, yaw: float = 0.0) -> np.ndarray:
    """Reference that holds position ``p`` at yaw ``yaw``."""
    r = np.zeros(REFERENCE_SIZE)
    r[P_D] = p
    r[YAW] = yaw
    return r
