"""``TcbfFilter``: the tCBF-QP safety filter of Algorithm 1 as a discrete LeafSystem.

This module owns the LeafSystem: its ports, the rows of each tick, the pass-through, the
compiled whole tick and the outputs; the QP's programs and stages live in
:mod:`tcbf_drake.safety.qp`. Every control tick (default 500 Hz, zero-order hold) it solves

    u_safe = argmin_u ‖u − u_nom‖²   s.t.   A(x2) u ≥ b(x2)   (one row per obstacle, eq. 19)
                                            G u ≤ h           (input polytope, e.g. rotor limits)

with the rows from :meth:`TransferredBarrier.qp_rows` (or the transfer's vectorized
``fast_qp_rows`` when it has one). Two ``MathematicalProgram`` s are built once (hard and
slack); with ``solver="clarabel"`` or ``"osqp"`` each tick only updates their coefficients
(``UpdateCoefficients``) and calls that Drake solver with tight tolerances. The default
``solver="active_set"`` solves the very same problems exactly as least-distance programs
(Lawson-Hanson NNLS, :mod:`tcbf_drake.safety.ldp`) — ~10 µs instead of ~80 µs per solve — and
falls back to Clarabel on the ``MathematicalProgram`` if that fails. Every stage's result is
accepted only after the residual check. Infeasibility is handled in stages:

0. **hard** — the QP above (skipped, with ``u_safe = u_nom`` exactly, when ``u_nom`` already
   satisfies every row). Accepted if the solver succeeds *and* the residual
   ``max(b − A u, G u − h)`` is ≤ ``residual_tol`` (1e-6).
1. **slack** — ``min ‖u − u_nom‖² + ρ σ²`` s.t. ``A u + σ 1 ≥ b``, ``σ ≥ 0``, ``G u ≤ h``
   (ρ = ``slack_penalty``), the input polytope stays hard. Solved by the exact active-set
   path for every solver choice (the chosen Drake solver is its fallback): under the ρσ² cost
   neither Clarabel nor OSQP resolves ``u`` to 1e-6 at their relative tolerances. The
   reported slack is the smallest σ that makes the returned ``u`` feasible,
   ``max(0, max_i (b_i − A_i u))`` (the optimum's σ up to rounding).
2. **fallback** — if both fail (solver error, non-finite data, residual too large): ``u_nom``
   projected onto the input polytope by the second program with the barrier rows removed;
   if even that fails, ``u_nom`` itself (clipped by the mixer downstream). A nominal decision
   more than :data:`ABSURD_FACTOR` box widths outside the input set is clipped to the set's
   bounding box before the stages (no solver resolves such a target to tolerance), and the
   tick is reported as a fallback even when the QP then solves.

The status output carries the stage (0, 1, 2) and never a NaN: every output is finite.

Formulations whose first-order rows relax a concave per-row condition ``g(u) ≥ 0`` (the
backstep formulation's tick correction) provide it through ``rows_and_correction``; after the
hard stage the filter adds tangent cuts of the violated ``g_i`` at the solution and solves
again, up to :data:`MAX_CUT_ROUNDS` rounds (every cut keeps the exact set; pass-through also
requires ``g(u_nom) ≥ −residual_tol``).

Rows that cannot be active anywhere in the input polytope (``min_{u ∈ vertices} A_i u ≥ b_i``,
exact for a polytope given by its vertices) are relaxed to ``−∞`` before the solve; this does
not change the solution.

**Fast paths** (``FilterConfig.fast_paths``, on by default; each tested to give the reference
result, tests/test_speed_equivalence.py): before the full hard-stage solve, the projection onto
the single most violated row, accepted only if every other row and the input set then hold
exactly (then it is the QP's minimizer); and, for the ``paper``, ``acceleration`` and
``braking`` formulations, the whole tick compiled (:func:`tcbf_drake.kernels.paper_tick`,
:func:`~tcbf_drake.kernels.acceleration_tick`,
:func:`~tcbf_drake.safety.braking_tick.braking_tick`: rows,
pass-through, the one-row path, the exact hard stage by NNLS, realisation, outputs), which
hands every other case (non-finite data, an absurd nominal, the slack stage) to the general
path below unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import LeafSystem

from tcbf_drake import kernels
from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.drake_compat import Shared, shared_value
from tcbf_drake.quadrotor.plant import ROTOR_FLOOR_FRACTION, rotor_polytope  # noqa: F401
from tcbf_drake.safety.braking_tick import braking_tick
from tcbf_drake.safety.formulations import PaperFormulation
from tcbf_drake.safety.protocol import check_formulation
from tcbf_drake.safety.qp import MAX_CUT_ROUNDS, QpStages

STATUS_HARD, STATUS_SLACK, STATUS_FALLBACK = 0, 1, 2
#: A nominal decision farther outside the input set's bounding box than this many box widths is
#: absurd (e.g. a 1e6 N thrust from a broken nominal controller): the filter aims the QP at the
#: box-clipped nominal instead, returns the safe solution, and reports the tick as a fallback.
ABSURD_FACTOR = 1e3


@dataclass
class FilterConfig:
    """Settings of :class:`TcbfFilter`.

    Attributes:
        rate: control rate [Hz] (default 500).
        solver: ``"active_set"`` (default): exact least-distance projection by Lawson-Hanson
            NNLS on the same problem data, with Clarabel on the ``MathematicalProgram`` as the
            fallback when it fails; ``"clarabel"`` (interior point, tolerances 1e-10) or
            ``"osqp"`` (tolerances 1e-10, polishing) on the ``MathematicalProgram``.
        residual_tol: accepted constraint residual (1e-6).
        slack_penalty: ρ of stage 1.
        prune_rows: relax rows that cannot be active over the input polytope.
        fast_paths: try the exact one-half-space projection before the full solve of the
            hard stage (:meth:`tcbf_drake.safety.qp.QpStages.one_row`); ``False`` always runs
            the full solve (the reference path the equivalence tests compare against).
    """

    rate: float = 500.0
    solver: str = "active_set"
    residual_tol: float = 1e-6
    slack_penalty: float = 1e6
    prune_rows: bool = True
    fast_paths: bool = True


def _finite_norm(v) -> float:
    """``‖v‖`` without overflow (``math.hypot`` scales), capped at 1e300 (outputs are always
    finite; NaN entries give 1e300 too)."""
    r = math.hypot(*v.tolist())
    return r if r < 1e300 else 1e300


class FilterWorld:
    """What a :class:`TcbfFilter` reads of one world: the formulation (its rows hold the
    world's obstacles) and its compiled tick's arguments (or ``None``). The filter's context
    holds one (its abstract parameter ``world``); :meth:`TcbfFilter.world` makes another of
    the same shape. Shared between contexts, read-only.

    Attributes:
        formulation: the formulation object.  fused: ``(kind, args)`` of the compiled tick.
    """

    __slots__ = ("formulation", "fused")

    def __init__(self, formulation, fused):
        self.formulation, self.fused = formulation, fused


class TcbfFilter(LeafSystem):
    """The tCBF-QP safety filter (Algorithm 1, eq. 19) at a fixed control rate.

    .. pydrake_system::

        name: TcbfFilter
        input_ports:
        - state
        - u_nom
        - a_nom (optional)
        output_ports:
        - u_safe
        - status
        - slack
        - b2
        - min_b2
        - active_rows
        - intervention
        - u_nom_sampled
        - qp_solution
        - realisation_error
        - telemetry

    * ``state`` (n2), ``u_nom`` (m2): the concrete state and the nominal input.
    * ``a_nom`` (k): the nominal decision (e.g. the SE(3) controller's desired acceleration),
      declared only for formulations with ``nominal_input_size = k > 0``; may stay unconnected.
    * ``u_safe`` (m2): the filtered input (held between ticks). For formulations with
      ``uses_previous_input`` it is also the dynamic extension's state (the input applied at
      the previous tick; ``initial_input`` before the first).
    * ``status`` (1): 0 hard QP, 1 slack QP, 2 fallback (see module docstring).
    * ``slack`` (1): σ of stage 1 (0 otherwise).  ``b2`` (N), ``min_b2`` (1): the barrier the
      formulation keeps (eq. (8); ``b3`` for the backstep formulation).
    * ``active_rows`` (1): rows with ``A_i u − b_i ≤ 1e-6``.
    * ``intervention`` (1): ``‖u_safe − u_nom‖``.
    * ``u_nom_sampled`` (m2): the nominal input sampled at the tick (for logging).
    * ``qp_solution`` (m): the QP's decision ``w``; ``realisation_error`` (1): the
      formulation's realisation error of ``u_safe`` against it.
    * ``telemetry``: the outputs above (all but ``u_safe``) in one vector, sliced by
      :attr:`telemetry_layout` (``{name: slice}``).

    Every output is computed at the tick from the state and ``u_nom`` sampled then (no direct
    feedthrough). Also runs at initialization, so ``u_safe`` is valid from t = 0.

    **The world is a parameter.** The context's abstract parameter ``world`` holds a
    :class:`FilterWorld` (default: the constructor's formulation, :attr:`default_world`);
    :meth:`set_world` puts another formulation of the same kind and sizes into a context (its
    obstacles moved: :meth:`world`), so one filter flies many worlds of one shape
    (:meth:`tcbf_drake.builder.NavigationDiagram.with_world`). :meth:`step` and :meth:`filter`
    (outside a simulation) use the constructor's.

    Args:
        transfer: the transferred barrier (supplies ``qp_rows``).
        G, h: optional input polytope ``G u ≤ h`` (hard in every stage).
        vertices: optional (K, m) vertices of that polytope, for exact row pruning.
        config: :class:`FilterConfig`.
        input_box: optional ``(T, lo, hi)``: the vehicle's input set on ``u_safe`` itself,
            ``lo ≤ T u ≤ hi`` with ``T`` invertible (the quadrotor: ``T`` = mixer⁻¹, the rotor
            box ``[0, ω²_max]``). Every tick's ``u_safe`` is inside it: a decision outside (a
            fallback, a ``u_nom`` passed beyond the rotor limits) is put inside the way the
            actuators would clip it, ``u = T⁻¹ clip(T u, lo, hi)`` (a non-finite ``T u``
            entry: the box's middle), so the filter's output is always an input the vehicle
            can apply; a ``u_safe`` inside it is left bit for bit.
    """

    def __init__(
        self,
        transfer,
        G=None,
        h=None,
        config: FilterConfig | None = None,
        vertices=None,
        input_box=None,
    ):
        super().__init__()
        if isinstance(transfer, TransferredBarrier):
            form = PaperFormulation(transfer)
        else:
            form = transfer
            if G is not None or vertices is not None:
                raise ValueError(
                    f"TcbfFilter: the {form.name!r} formulation carries its own input set; "
                    "pass G, h and vertices only with a TransferredBarrier"
                )
            check_formulation(form)
            G, h, vertices = form.G, form.h, form.vertices
        self.formulation = form
        self.transfer = form.transfer
        self._input_box = None
        if input_box is not None:
            T, lo, hi = (np.asarray(v, dtype=float) for v in input_box)
            if T.shape != (form.num_u2, form.num_u2) or not np.all(lo <= hi):
                raise ValueError(
                    f"TcbfFilter: input_box must be (T ({form.num_u2}×{form.num_u2}), lo, hi) "
                    f"with lo <= hi, got T of shape {T.shape}"
                )
            n2 = form.num_u2
            box = (T, np.linalg.inv(T), np.broadcast_to(lo, (n2,)), np.broadcast_to(hi, (n2,)))
            self._input_box = tuple(np.ascontiguousarray(v, dtype=float) for v in box)
            self._clip_buf = np.empty(n2)  # _admissible's scratch (no allocation a tick)
        self.config = config or FilterConfig()
        if not self.config.rate > 0:
            raise ValueError(f"TcbfFilter: rate must be > 0 Hz, got {self.config.rate}")
        self.period = 1.0 / self.config.rate
        n2, m, m2 = form.num_x2, form.num_decision, form.num_u2
        N = form.num_rows
        self.m, self.m2, self.N = m, m2, N
        if (G is None) != (h is None):
            raise ValueError("TcbfFilter: give both G and h, or neither")
        self.G = self.h = None
        if G is not None:  # unit-norm rows: same set, residuals in the units of u
            G = np.asarray(G, dtype=float).reshape(-1, m)
            scale = np.linalg.norm(G, axis=1)
            if np.any(scale == 0):
                raise ValueError("TcbfFilter: the input polytope G u <= h has a zero row")
            self.G = G / scale[:, None]
            self.h = np.asarray(h, dtype=float).reshape(-1) / scale
        vertices = None if vertices is None else np.asarray(vertices, float).reshape(-1, m)
        self._box = None  # the input set's bounding box, for absurd nominal inputs
        if vertices is not None and len(vertices):
            lo, hi = vertices.min(axis=0), vertices.max(axis=0)
            self._box = (lo, hi, ABSURD_FACTOR * np.maximum(hi - lo, 1e-12))
            # |w − center| > half width + reach  ⇔  w < lo − reach or w > hi + reach
            self._box_reach = (((lo + hi) / 2).tolist(), ((hi - lo) / 2 + self._box[2]).tolist())
        self._with_correction = form.rows_and_correction is not None
        # formulations whose rows depend on time (moving obstacles) get it as ``rows(x2, t=t)``
        self._timed = bool(form.time_varying)
        # the QP: the input polytope, the programs and the stages (tcbf_drake.safety.qp)
        self._qp = QpStages(m, N, self.G, self.h, vertices, self.config, self._with_correction)
        # Outputs, from two discrete-state groups: ``u_safe`` (what the mixer reads, and the
        # dynamic extension's state) and ``telemetry`` (everything else, in the order of
        # ``telemetry_layout``), each a state output port (copied by Drake, no Python callback
        # per evaluation). The named telemetry outputs slice that group; a logger reads
        # ``telemetry`` itself.
        sizes = {
            "status": 1,
            "slack": 1,
            "min_b2": 1,
            "active_rows": 1,
            "intervention": 1,
            "u_nom_sampled": m2,
            "b2": N,
            "qp_solution": m,
            "realisation_error": 1,
        }
        # formulations that keep a memory between ticks (the braking formulation's engagement
        # weight): it is the last telemetry entry, read back at the next tick
        self._memory_size = int(form.memory_size)
        if self._memory_size:
            sizes["memory"] = self._memory_size
        self.telemetry_layout = {}
        start = 0
        for name, size in sizes.items():
            self.telemetry_layout[name] = slice(start, start + size)
            start += size
        self._telemetry_size = start
        self._uses_prev = bool(form.uses_previous_input)
        u0 = np.asarray(form.initial_input, float) if self._uses_prev else np.zeros(m2)
        self._u_group = self.DeclareDiscreteState(u0)  # the dynamic extension's initial state
        t0 = np.zeros(start)
        if self._memory_size:
            t0[self.telemetry_layout["memory"]] = np.asarray(form.initial_memory, dtype=float)
        self._t_group = self.DeclareDiscreteState(t0)
        usable = self.G is not None and self._box is not None and m2 == 4 and N > 0
        self._fusable = kernels.ENABLED and self.config.fast_paths and usable
        self._fused = self._fuse(form)  # the compiled whole-tick path (kernels.*_tick), if any
        if self._fusable:
            self._work = (np.empty((N, m)), np.empty(N), np.empty(N))
            # the braking tick's broad phase: candidate rows, compacted telemetry
            self._braking_work = (np.empty(N, dtype=np.int64), np.empty(self._telemetry_size))
            self._no_a = np.zeros(3)
        self.default_world = FilterWorld(form, self._fused)
        self._world = self.DeclareAbstractParameter(shared_value(self.default_world))
        self._state = self.DeclareVectorInputPort("state", n2)
        self._u_nom = self.DeclareVectorInputPort("u_nom", m2)
        k = form.nominal_input_size
        self._a_nom = self.DeclareVectorInputPort("a_nom", k) if k else None
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self._outs = {"u_safe": self.DeclareStateOutputPort("u_safe", self._u_group)}
        only_state = {self.discrete_state_ticket(self._t_group)}
        for name, sl in self.telemetry_layout.items():
            self._outs[name] = self.DeclareVectorOutputPort(
                name, sl.stop - sl.start, self._slice_of(sl), prerequisites_of_calc=only_state
            )
        self._outs["telemetry"] = self.DeclareStateOutputPort("telemetry", self._t_group)

    def _fuse(self, form):
        """The compiled whole tick's arguments for ``form`` (``(kind, args)``), or ``None``
        (the general path)."""
        data = form.kernel_tick_data()
        if not self._fusable or data is None:
            return None
        m = self.m
        kind, args = data
        center, reach = (np.array(v) for v in self._box_reach)
        tol = float(self.config.residual_tol)
        V = self._qp.vertices if self._qp.vertices is not None else np.zeros((0, m))
        # the exact hard stage inside the kernel only for the exact solver (else Drake's)
        solve = (np.ascontiguousarray(V), bool(self.config.prune_rows and len(V)),
                 self._qp.active_set)  # fmt: skip
        if kind == "acceleration" and m == 3:
            c, rho2, k1, k2, eps, kappa, mass, g, Jk = args
            return (kind, (c, rho2, k1, k2, eps, self.G, self.h, center, reach,
                           kappa, mass, g, Jk, tol, *solve))  # fmt: skip
        if kind == "braking" and m == 3:
            return (kind, (*args["rows"], self.G, self.h, center, reach,
                           *args["target"], *args["own"], tol, *solve))  # fmt: skip
        if kind == "paper" and m == 4:
            return (kind, (*args, self.G, self.h, center, reach, tol, *solve))
        return None

    def world(self, form) -> FilterWorld:
        """The :class:`FilterWorld` of ``form``, a formulation of the same kind and sizes as
        this filter's (another world of the same shape: its obstacles moved), for
        :meth:`set_world`.

        Raises:
            ValueError: ``form`` differs from the filter's formulation in its kind, its sizes
                (state, input, decision, rows, memory), its input set or whether its rows
                move.
        """
        check_formulation(form)
        own = self.formulation
        for name in ("name", "num_x2", "num_u2", "num_decision", "num_rows",
                     "nominal_input_size"):  # fmt: skip
            a, b = getattr(form, name), getattr(own, name)
            if a != b:
                raise ValueError(
                    f"TcbfFilter.world: the formulation's {name} is {a!r}, but this filter was "
                    f"built for {b!r} (build a filter for it)"
                )
        same = (
            type(form) is type(own)
            and int(form.memory_size) == self._memory_size
            and bool(form.uses_previous_input) == self._uses_prev
            and bool(form.time_varying) == self._timed
            and (form.rows_and_correction is not None) == self._with_correction
            and np.array_equal(form.G, own.G)
            and np.array_equal(form.h, own.h)
        )
        if not same:
            raise ValueError(
                "TcbfFilter.world: the formulation differs from this filter's in its type, "
                "memory, input set or moving rows (build a filter for it)"
            )
        return FilterWorld(form, self._fuse(form))

    def set_world(self, context, world: FilterWorld) -> None:
        """Filter with ``world`` (:meth:`world`) in ``context`` (this system's context)."""
        if not isinstance(world, FilterWorld):
            raise TypeError(
                f"TcbfFilter.set_world: expected a FilterWorld (TcbfFilter.world(formulation)), "
                f"got {type(world).__name__}"
            )
        context.get_mutable_abstract_parameter(self._world).set_value(Shared(world))

    def world_of(self, context) -> FilterWorld:
        """The :class:`FilterWorld` ``context`` filters with."""
        return context.get_abstract_parameter(self._world).get_value().value

    def _slice_of(self, sl):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(self._t_group).value()[sl])

        return calc

    # -- ports ------------------------------------------------------------------------------
    def get_state_input_port(self):
        return self._state

    def get_u_nom_input_port(self):
        return self._u_nom

    def get_a_nom_input_port(self):
        """The optional nominal abstract input (``None`` for formulations without one)."""
        return self._a_nom

    def get_u_safe_output_port(self):
        return self._outs["u_safe"]

    def get_status_output_port(self):
        return self._outs["status"]

    def get_slack_output_port(self):
        return self._outs["slack"]

    def get_b2_output_port(self):
        return self._outs["b2"]

    def get_min_b2_output_port(self):
        return self._outs["min_b2"]

    def get_active_rows_output_port(self):
        return self._outs["active_rows"]

    def get_intervention_output_port(self):
        return self._outs["intervention"]

    def get_u_nom_sampled_output_port(self):
        return self._outs["u_nom_sampled"]

    def get_qp_solution_output_port(self):
        return self._outs["qp_solution"]

    def get_realisation_error_output_port(self):
        return self._outs["realisation_error"]

    def get_telemetry_output_port(self):
        """All outputs but ``u_safe`` in one vector, in :attr:`telemetry_layout` order (a state
        output port; what the navigation diagram logs)."""
        return self._outs["telemetry"]

    # -- the filter -------------------------------------------------------------------------
    def _run_fused(self, x2, u_nom, a_nom, memory=None, t=0.0):
        """The compiled whole tick (:func:`tcbf_drake.kernels.acceleration_tick`,
        :func:`~tcbf_drake.kernels.paper_tick` or
        :func:`~tcbf_drake.safety.braking_tick.braking_tick`): ``(u_safe,
        telemetry)`` for the common cases (the nominal passes, or the one-half-space path or the
        exact hard stage solves the QP), ``None`` for the general path (the same results,
        tested)."""
        u, tel = np.empty(4), np.empty(self._telemetry_size)
        kind, args = self._fused
        x2, u_nom = np.ascontiguousarray(x2), np.ascontiguousarray(u_nom)
        if kind == "paper":
            code = kernels.paper_tick(x2, u_nom, *args, *self._work, u, tel)
            return (u, tel) if code == kernels.TICK_DONE else None
        has_a = a_nom is not None and len(a_nom) == 3
        a = np.ascontiguousarray(a_nom, dtype=float) if has_a else self._no_a
        if kind == "braking":
            mem = self.formulation.initial_memory if memory is None else memory
            mem = np.array(mem, dtype=float)  # writable: a read-only array is another Numba type
            code = braking_tick(x2, u_nom, a, has_a, mem, float(t), *args, *self._work,
                                *self._braking_work, u, tel)  # fmt: skip
        else:
            code = kernels.acceleration_tick(x2, u_nom, a, has_a, *args, *self._work, u, tel)
        return (u, tel) if code == kernels.TICK_DONE else None

    @property
    def input_box(self):
        """``(T, lo, hi)`` of the ``input_box`` argument, or ``None``."""
        return None if self._input_box is None else tuple(self._input_box[i] for i in (0, 2, 3))

    def _into_input_box(self, u):
        """``T⁻¹ clip(T u, lo, hi)`` (``input_box``), a non-finite entry of ``T u`` replaced
        by the box's middle."""
        T, Tinv, lo, hi = self._input_box
        with np.errstate(all="ignore"):
            w = T @ u
        w = np.clip(np.where(np.isfinite(w), w, 0.5 * (lo + hi)), lo, hi)
        return Tinv @ w

    def _fallback_nominal(self, x2, u_nom_finite):
        """The formulation's nominal decision from ``u_nom`` alone, when its data failed."""
        try:
            w = np.asarray(self.formulation.nominal(x2, u_nom_finite, None), dtype=float)
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError):
            w = None  # the formulation cannot map u_nom either: use u_nom (or 0) below
        if w is not None and w.shape == (self.m,) and np.all(np.isfinite(w)):
            return w
        return u_nom_finite if self.m == self.m2 else np.zeros(self.m)

    def _tick(self, x2, u_nom, a_nom, u_prev, memory=None, t=0.0) -> tuple:
        """One tick: ``(u_safe, status, slack, min_b2, active_rows, intervention,
        u_nom_sampled, b2, qp_solution, realisation_error, memory)`` (see :meth:`filter`;
        ``memory`` is ``None`` for formulations without one)."""
        form = self.formulation
        if self._memory_size and memory is None:
            memory = np.asarray(form.initial_memory, dtype=float)
        if type(x2) is not np.ndarray or x2.dtype != float:
            x2 = np.asarray(x2, dtype=float)
        if type(u_nom) is not np.ndarray or u_nom.dtype != float:
            u_nom = np.asarray(u_nom, dtype=float)
        u_sum = float(u_nom.sum())
        u_nom_finite = u_nom if math.isfinite(u_sum) else np.where(np.isfinite(u_nom), u_nom, 0.0)
        tol = self.config.residual_tol
        correction = None
        try:
            w_nom = np.asarray(form.nominal(x2, u_nom_finite, a_nom), dtype=float)
            args = (x2,)
            if self._uses_prev:
                args = (x2, form.initial_input if u_prev is None else np.asarray(u_prev, float))
            if self._with_correction:
                A, b, b2, correction = form.rows_and_correction(*args)
            elif self._timed:
                A, b, b2 = form.rows(*args, t=t)
            else:
                A, b, b2 = form.rows(*args)
            # one reduction: a sum is finite iff every term is (or overflows, → fallback)
            finite = math.isfinite(A.sum() + b.sum() + x2.sum() + u_sum + w_nom.sum())
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError):
            A, b, b2, finite = None, None, np.full(self.N, -np.inf), False
            w_nom = self._fallback_nominal(x2, u_nom_finite)
        w, sigma, status, passed = None, 0.0, STATUS_FALLBACK, False
        w_target = w_nom  # the QP's target: w_nom, or w_nom with the formulation's adjustment
        absurd, u_base = False, u_nom_finite  # u_base: what realise() corrects
        if finite and self._box is not None:
            lo, hi, reach = self._box
            center, reach_half = self._box_reach
            absurd = any(
                abs(w - c) > r for w, c, r in zip(w_nom.tolist(), center, reach_half, strict=True)
            )
            if absurd:  # no QP solver resolves a target 1e6× outside the set: aim at its box
                w_nom = np.clip(w_nom, lo, hi)
                w_target = w_nom
                neutral = form.neutral_nominal
                u_base = neutral(x2, w_nom) if neutral is not None else u_nom_finite
        Aw = None  # A @ w_nom, kept for the margins when w_nom passes
        if finite:
            Aw = A @ w_nom
            feasible = (float((b - Aw).max()) if len(b) else -np.inf) <= 0.0
            if feasible and self.G is not None:
                feasible = float((self.G @ w_nom - self.h).max()) <= 0.0
            if feasible and correction is not None:
                A, b, added = self._qp.add_cuts(correction, w_nom, A, b)
                feasible = not added
            lb = None  # b with the never-active rows relaxed, computed when a solve needs it
            if feasible:  # feasible: the QP's minimizer (u_nom itself, unless it was absurd)
                w, accepted, passed = w_nom.copy(), True, not absurd
            else:
                adjust = form.adjust_nominal
                if adjust is not None:  # realise() still starts from the unadjusted w_nom
                    try:
                        if self._memory_size:  # owned realisation: it may look at u_nom
                            w_target = adjust(
                                x2, w_nom, A, b, a_nom, u_nom=u_nom_finite, memory=memory
                            )
                        else:
                            w_target = adjust(x2, w_nom, A, b, a_nom)
                        w_target = np.asarray(w_target, dtype=float)
                    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError):
                        w_target = w_nom  # the adjustment is optional: solve without it
                    if not math.isfinite(w_target.sum()):
                        w_target = w_nom
                w = self._qp.one_row(w_target, A, b, b) if self.config.fast_paths else None
                accepted = w is not None
                if not accepted:
                    lb = self._qp.pruned(A, b)
                    w, accepted = self._qp.hard_stage(w_target, A, lb, b, fast=False)
                n0 = len(b)
                for _ in range(MAX_CUT_ROUNDS if correction is not None else 0):
                    if not accepted:
                        break
                    A, b, added = self._qp.add_cuts(correction, w, A, b)
                    if not added:
                        break
                    lb = np.concatenate(
                        [
                            self._qp.pruned(A[:n0], b[:n0]) if lb is None else lb,
                            b[n0 if lb is None else len(lb) :],
                        ]
                    )
                    w, accepted = self._qp.hard_stage(w_target, A, lb, b)
            if lb is None:
                lb = self._qp.pruned(A, b) if not accepted else b
            if accepted:
                status = STATUS_HARD
            else:
                w, sigma = self._qp.slack_stage(w_target, A, lb)
                ok = w is not None and np.all(np.isfinite(w)) and np.isfinite(sigma)
                if ok:  # the smallest σ that makes w feasible (= the optimum up to rounding;
                    sigma = max(0.0, float((b - A @ w).max()))  # repairs inexact solvers)
                if ok and self._qp.residual(A, b - sigma, w) <= tol:
                    status = STATUS_SLACK
                else:
                    w, sigma = None, 0.0
        if w is None:
            if not np.all(np.isfinite(w_nom)):
                w_nom = self._fallback_nominal(x2, u_nom_finite)
            w = self._qp.project_stage(w_nom)
        owned = None  # (u, err) of a formulation that owns its realisation (finish())
        if self._memory_size and finite:
            try:
                u_o, err_o, memory, passed = form.finish(
                    x2, u_base, w_nom, w, passed, memory, A[: self.N], b[: self.N], w_target
                )
                u_o = np.asarray(u_o, dtype=float)
                if not np.all(np.isfinite(u_o)):
                    raise ValueError("non-finite realisation")
                owned = (u_o, err_o)
            except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError):
                passed, owned = False, None
        if passed:  # u_nom itself, bit for bit (so the intervention is 0)
            u = u_nom.copy()
            err = owned[1] if owned is not None else form.error_of(x2, u_nom, w)
            if len(b) == self.N:
                active = float(np.count_nonzero(np.abs(Aw - b) <= tol))
            else:
                active = float(np.count_nonzero(np.abs(A[: self.N] @ w - b[: self.N]) <= tol))
            b2_safe = b2 if math.isfinite(b2.sum()) else np.where(np.isfinite(b2), b2, -1e300)
            return (
                u,
                float(STATUS_HARD),
                0.0,
                float(b2_safe.min()) if self.N else np.inf,
                active,
                0.0,
                u_nom_finite,
                b2_safe,
                w,
                float(err) if math.isfinite(err) else 1e300,
                memory,
            )
        elif owned is not None:
            u, err = owned
        else:
            try:
                u, err = form.realise(x2, u_base, w_nom, w)
                u = np.asarray(u, dtype=float)
                if not np.all(np.isfinite(u)):
                    raise ValueError("non-finite realisation")
            except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError):
                u, err, status = u_base.copy(), np.inf, STATUS_FALLBACK
        if absurd:  # safe, but the nominal input was not: report it as a fallback tick
            status = STATUS_FALLBACK
        if not np.all(np.isfinite(u)):  # last resort (e.g. a state with 1e308 entries): finite
            u, err, status = u_nom_finite.copy(), np.inf, STATUS_FALLBACK
        if status == STATUS_FALLBACK and self._input_box is not None:
            u = self._into_input_box(u)
        N = self.N
        if finite:
            margin = A[:N] @ w - b[:N] if len(b) > N else A @ w - b
            active = float(np.count_nonzero(np.abs(margin) <= tol))
        else:
            active = 0.0
        b2_safe = b2 if np.isfinite(b2.sum()) else np.where(np.isfinite(b2), b2, -1e300)
        return (
            u,
            float(status),
            float(max(sigma, 0.0)),
            float(b2_safe.min()) if N else np.inf,
            active,
            _finite_norm(u - u_nom_finite),
            u_nom_finite,
            b2_safe,
            w,
            float(err) if np.isfinite(err) else 1e300,
            memory,
        )

    def step(
        self, x2, u_nom, a_nom=None, u_prev=None, memory=None, t=0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """One tick: ``(u_safe, telemetry)``, the latter in :attr:`telemetry_layout` order (what
        the discrete update writes). The compiled whole tick when it applies (the nominal
        passes, or the hard stage solves the QP), else the general path :meth:`_tick`.
        ``memory``: the formulation's memory from the previous tick (the ``memory`` entry of
        the previous telemetry; ``None``: its ``initial_memory``). ``t`` [s]: the time, for
        formulations whose rows move (``time_varying``; the others ignore it)."""
        if type(x2) is not np.ndarray or x2.dtype != float:
            x2 = np.asarray(x2, dtype=float)
        if type(u_nom) is not np.ndarray or u_nom.dtype != float:
            u_nom = np.asarray(u_nom, dtype=float)
        if memory is not None and np.shape(memory) != (self._memory_size,):
            raise ValueError(
                f"TcbfFilter.step: memory must hold the {self._memory_size} numbers of "
                f"{type(self.formulation).__name__}.memory_size, got shape {np.shape(memory)}"
            )
        if self._fused is not None and x2.shape == (self.formulation.num_x2,):
            done = self._run_fused(x2, u_nom, a_nom, memory, t)
            if done is not None:
                return self._admissible(*done)
        out = self._tick(x2, u_nom, a_nom, u_prev, memory, t)
        t = np.empty(self._telemetry_size)
        t[0:5] = out[1:6]
        L = self.telemetry_layout
        t[L["u_nom_sampled"]] = out[6]
        t[L["b2"]] = out[7]
        t[L["qp_solution"]] = out[8]
        t[L["realisation_error"]] = out[9]
        if self._memory_size:
            t[L["memory"]] = out[10]
        return self._admissible(out[0], t)

    def _admissible(self, u, tel):
        """``(u, tel)`` with ``u`` inside the ``input_box`` (when given): a decision outside it
        (a passed ``u_nom`` beyond the rotor limits, a realisation rounded past them) is put
        inside the way the actuators would clip it, ``T⁻¹ clip(T u)``, and the telemetry's
        ``intervention`` says by how much (its ``qp_solution`` and ``realisation_error`` still
        describe the decision before the clip); a ``u`` inside is returned bit for bit."""
        if self._input_box is None:
            return u, tel
        T, Tinv, lo, hi = self._input_box
        L = self.telemetry_layout
        # u is never written: it may be the caller's own u_nom array
        moved = kernels.clip_into_box(T, Tinv, lo, hi, u, tel[L["u_nom_sampled"]], self._clip_buf)
        if moved < 0.0:
            return u, tel
        tel[L["intervention"]] = moved
        return self._clip_buf.copy(), tel

    def filter(self, x2, u_nom, a_nom=None, u_prev=None, memory=None, t=0.0) -> dict:
        """Run one tick of the filter (:meth:`step`); returns a dict with the output values
        (all finite): ``u_safe`` and the :attr:`telemetry_layout` entries (scalars as floats).

        ``a_nom``: the nominal abstract input for formulations that take one (else ignored;
        ``None`` lets the formulation derive it from ``u_nom``). ``u_prev``: the input applied
        at the previous tick, for formulations with ``uses_previous_input`` (``None``: their
        ``initial_input``; ignored by the others)."""
        u, tel = self.step(x2, u_nom, a_nom, u_prev, memory, t)
        out = {"u_safe": u}
        vectors = ("b2", "u_nom_sampled", "qp_solution", "memory")
        for name, sl in self.telemetry_layout.items():
            out[name] = (
                float(tel[sl][0]) if sl.stop - sl.start == 1 and name not in vectors else tel[sl]
            )
        return out

    def _update(self, context, discrete_state):
        a_nom = None
        if self._a_nom is not None and self._a_nom.HasValue(context):
            a_nom = self._a_nom.Eval(context)
        u_prev = context.get_discrete_state(self._u_group).value() if self._uses_prev else None
        memory = None
        if self._memory_size:
            memory = context.get_discrete_state(self._t_group).value()[
                self.telemetry_layout["memory"]
            ]
        world = context.get_abstract_parameter(self._world).get_value().value
        args = (self._state.Eval(context), self._u_nom.Eval(context), a_nom, u_prev, memory,
                context.get_time())  # fmt: skip
        if world is self.default_world:
            u, tel = self.step(*args)
        else:  # another world of the same shape: its formulation for this tick only
            self.formulation, self._fused = world.formulation, world.fused
            try:
                u, tel = self.step(*args)
            finally:
                self.formulation, self._fused = (
                    self.default_world.formulation,
                    self.default_world.fused,
                )
        discrete_state.get_mutable_vector(self._u_group).SetFromVector(u)
        discrete_state.get_mutable_vector(self._t_group).SetFromVector(tel)
