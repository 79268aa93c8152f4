"""The formulation protocol: every member :class:`~tcbf_drake.safety.filter.TcbfFilter` reads
of a formulation, in one place.

A formulation is an object with the members of :class:`Formulation`. The optional abilities
have defaults in :class:`FormulationDefaults`; a formulation inherits them and defines the
rest::

    class Mine(FormulationDefaults):
        name, nominal_input_size = "mine", 0
        ...  # num_x2, num_u2, num_decision, num_rows, G, h, vertices, rows, nominal,
             # realise, error_of

The filter checks the members when it is built (:func:`check_formulation`: a ``TypeError``
that names the missing ones) and then reads them directly. The shipped formulations
(:mod:`tcbf_drake.safety.formulations`, :mod:`tcbf_drake.safety.braking`) inherit the defaults
too, and the test suite flies a toy one defined only there (``tests/test_registry.py``).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Formulation(Protocol):
    """What :class:`~tcbf_drake.safety.filter.TcbfFilter` reads of a formulation.

    Sizes and the input set:
        name: the registered name.  num_x2: the filter's ``state`` input size.
        num_u2: the size of ``u_nom`` and of the filter's output.  num_decision: ``m``, the
        QP's decision size.  num_rows: ``N``, the rows ``A w ≥ b``.  nominal_input_size: the
        ``a_nom`` input's size (0: no such input).  G, h, vertices: the input set ``G w ≤ h``
        on the decision and its vertices (``None``: unbounded).

    The tick:
        rows(x2[, t]) -> (A (N, m), b (N,), b2 (N,)).  nominal(x2, u_nom, a_nom) -> w_nom.
        realise(x2, u_nom, w_nom, w) -> (u2, realisation error).  error_of(x2, u2, w) ->
        the realisation error of ``u2``.

    Abilities (defaults in :class:`FormulationDefaults`):
        transfer: the transferred barrier the rows come from, or ``None``.
        time_varying: the rows read the time (``rows(x2, t=t)``).
        memory_size: the size of a memory kept between ticks (the last telemetry entry), and
        initial_memory.  uses_previous_input: the rows read the previous ``u2``
        (``rows(x2, u_prev)``) and ``initial_input`` starts it.
        kernel_tick_data() -> ``(kind, data)`` of a compiled whole tick, or ``None``.
        adjust_nominal(x2, w_nom, A, b, a_nom, ...) -> the QP's target where ``w_nom`` breaks
        a row, or ``None`` (the target is ``w_nom``).  neutral_nominal(x2, w) -> a nominal
        input consistent with ``w`` for an absurd ``u_nom``, or ``None``.
        rows_and_correction(x2, u_prev) -> ``(A, b, b2, correction)`` with a tangent-cut
        oracle, or ``None``.
    """

    name: str
    num_x2: int
    num_u2: int
    num_decision: int
    num_rows: int
    nominal_input_size: int
    G: Any
    h: Any
    vertices: Any
    transfer: Any
    time_varying: bool
    memory_size: int
    uses_previous_input: bool
    adjust_nominal: Any
    neutral_nominal: Any
    rows_and_correction: Any

    def rows(self, x2, *args, **kwargs): ...

    def nominal(self, x2, u_nom, a_nom=None): ...

    def realise(self, x2, u_nom, w_nom, w): ...

    def error_of(self, x2, u2, w) -> float: ...

    def kernel_tick_data(self): ...


class FormulationDefaults:
    """The defaults of :class:`Formulation`'s abilities: no transfer, static rows, no memory,
    no previous input, no compiled tick, no adjustment of the target, no neutral nominal, no
    tangent cuts."""

    transfer = None
    time_varying = False
    memory_size = 0
    uses_previous_input = False
    adjust_nominal = None
    neutral_nominal = None
    rows_and_correction = None

    def kernel_tick_data(self):
        """``None``: the filter runs its general path."""
        return None


#: The members every formulation has (:class:`Formulation`).
MEMBERS = (
    "name", "num_x2", "num_u2", "num_decision", "num_rows", "nominal_input_size", "G", "h",
    "vertices", "transfer", "time_varying", "memory_size", "uses_previous_input",
    "adjust_nominal", "neutral_nominal", "rows_and_correction", "rows", "nominal", "realise",
    "error_of", "kernel_tick_data",
)  # fmt: skip


def check_formulation(form) -> None:
    """Raise ``TypeError`` naming the members of :class:`Formulation` that ``form`` lacks."""
    missing = [name for name in MEMBERS if not hasattr(form, name)]
    if missing:
        raise TypeError(
            f"TcbfFilter: the formulation {type(form).__name__} lacks {missing} of the "
            "formulation protocol (tcbf_drake.safety.protocol.Formulation); inherit "
            "FormulationDefaults for the optional ones"
        )
