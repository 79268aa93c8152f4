"""Run a navigation diagram: :func:`simulate` (any diagram made by
:func:`~tcbf_drake.builder.MakeNavigationDiagram`, on its own or inside a user's diagram),
:func:`fly` (one flight of a scenario) and :func:`fly_both` (the nominal and the filtered
flight on one nominal plan).

    nav = MakeNavigationDiagram(scenario)
    result = simulate(nav, 10.0)
    result.metrics.min_clearance_true, result.logs["state"]

A Ctrl-C (``KeyboardInterrupt``) during a simulation ends it where it is: the result holds the
logs and metrics of the part flown, with ``complete = False``.
"""

from __future__ import annotations

import hashlib
import pickle
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from pydrake.systems.framework import EventStatus

from tcbf_drake import kernels
from tcbf_drake.builder import MakeNavigationDiagram, NominalPlan, plan_nominal, world_shape
from tcbf_drake.metrics import FlightLogs, FlightMetrics
from tcbf_drake.scenario import Scenario
from tcbf_drake.simconfig import FLIGHT_SIMULATOR_CONFIG, make_simulator
from tcbf_drake.threads import single_threaded_blas

#: ``progress(t, duration)`` is called about this many times per flight (and at its end).
PROGRESS_STEPS = 100


@dataclass
class FlightResult:
    """One simulated flight.

    Attributes:
        label: ``"filtered"`` or ``"nominal"``.
        metrics: :class:`~tcbf_drake.metrics.FlightMetrics` of the part flown.
        logs: :class:`~tcbf_drake.metrics.FlightLogs`.
        complete: ``False`` if the flight was interrupted (Ctrl-C) before its duration.
    """

    label: str
    metrics: FlightMetrics
    logs: FlightLogs
    complete: bool = True


class Flight(NamedTuple):
    """What :func:`fly` returns: the flight's result and the diagram that flew it. Reads as
    the result (``fly(s).metrics``, ``.logs``, ``.complete``, ``.label``) and unpacks as the
    pair (``result, nav = fly(s)``).

    Attributes:
        result: the :class:`FlightResult`.
        nav: the :class:`~tcbf_drake.builder.NavigationDiagram` (its ``filter``, ``params``,
            ``plan``, ...).
    """

    result: FlightResult
    nav: object

    @property
    def metrics(self) -> FlightMetrics:
        return self.result.metrics

    @property
    def logs(self) -> FlightLogs:
        return self.result.logs

    @property
    def complete(self) -> bool:
        return self.result.complete

    @property
    def label(self) -> str:
        return self.result.label


def _logs(nav, context) -> FlightLogs:
    """The flight's signals, split out of the one telemetry logger; ``saturated`` is the
    mixer's clipping recomputed from its logged input (the same formula, vectorized)."""
    log = nav.telemetry.sink.FindLog(context)
    data, t = log.data(), log.sample_times().copy()
    signals = {name: data[rows].copy() for name, rows in nav.telemetry.layout.items()}
    u_mixer = signals.pop("u_mixer", signals["u_applied"])
    signals["saturated"] = nav.mixer.saturation_of(u_mixer)
    times = {name: t for name in signals}
    if nav.telemetry.wide_sink is not None:  # the per-obstacle signals, sampled slower
        wide = nav.telemetry.wide_sink.FindLog(context)
        wdata, wt = wide.data(), wide.sample_times().copy()
        for name, rows in nav.telemetry.wide_layout.items():
            signals[name], times[name] = wdata[rows].copy(), wt
    return FlightLogs(signals, times, filtered=nav.filter is not None)


def simulate(
    nav,
    duration: float,
    *,
    diagram=None,
    initial_state=None,
    progress: Callable[[float, float], None] | None = None,
    record: bool = False,
    simulator_config=FLIGHT_SIMULATOR_CONFIG,
) -> FlightResult:
    """Simulate the navigation diagram ``nav`` for ``duration`` seconds.

    Args:
        nav: a :class:`~tcbf_drake.builder.NavigationDiagram`.
        duration: simulated time [s], > 0.
        diagram: the root diagram, when ``nav`` was added into a user's builder (its
            ``Build()``); default ``nav.root``.
        initial_state: x2 at t = 0 (default: hover at the start, ``nav.initial_state()``).
        progress: ``progress(t, duration)``, called from the simulator's monitor about
            :data:`PROGRESS_STEPS` times (and once at the end).
        record: keep a meshcat recording (needs the diagram built with a ``meshcat``).
        simulator_config: Drake ``SimulatorConfig`` (default: fixed-step RK3 at 2 ms,
            :data:`tcbf_drake.simconfig.FLIGHT_SIMULATOR_CONFIG`).

    Raises:
        ValueError: a non-positive or non-finite ``duration``; no root diagram.
    """
    duration = float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"simulate: duration must be a finite number > 0 s, got {duration}")
    root = diagram if diagram is not None else nav.root
    if root is None:
        raise ValueError(
            "simulate: this navigation diagram was added into your DiagramBuilder; pass the "
            "built diagram: simulate(nav, T, diagram=builder.Build())"
        )
    if record and nav.visualizer is None:
        raise ValueError("simulate: record=True needs a diagram built with meshcat=...")
    sim = make_simulator(root, simulator_config)
    ctx = sim.get_mutable_context()
    nav.set_world(ctx)  # a record flying another world of its shape (NavigationDiagram.with_world)
    x0 = nav.initial_state() if initial_state is None else np.asarray(initial_state, float)
    nav.plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(x0)
    if progress is not None:
        step = duration / PROGRESS_STEPS
        state = {"next": 0.0}

        def monitor(context):
            t = context.get_time()
            if t >= state["next"]:
                state["next"] = t + step
                progress(t, duration)
            return EventStatus.Succeeded()

        sim.set_monitor(monitor)
    if record:
        nav.visualizer.StartRecording(set_transforms_while_recording=False)
    complete = True
    kernels.warm_up()  # compiled (or loaded from Numba's cache) once per process, off the clock
    t0 = time.perf_counter()
    try:
        with single_threaded_blas():  # the per-tick solves are tiny (tcbf_drake.threads)
            sim.Initialize()
            sim.AdvanceTo(duration)
    except KeyboardInterrupt:
        complete = False
    wall = time.perf_counter() - t0
    if record:
        nav.visualizer.StopRecording()
    if progress is not None and complete:
        progress(ctx.get_time(), duration)
    logs = _logs(nav, ctx)
    if len(logs.t("state")) < 2:  # interrupted before the second sample: nothing to measure
        raise KeyboardInterrupt
    metrics = FlightMetrics.from_logs(nav, logs, nav.scenario, wall)
    label = "filtered" if nav.filter is not None else "nominal"
    return FlightResult(label, metrics, logs, complete)


def default_duration(scenario: Scenario, plan: NominalPlan) -> float:
    """``scenario.duration``, else the trajectory's end + 3 s."""
    return float(scenario.duration or (plan.trajectory.end_time() + 3.0))


#: How many navigation diagrams :func:`fly` keeps for reuse, one per world shape (least
#: recently flown dropped first). Generous: pydrake never frees a Python ``LeafSystem``, so
#: dropping a diagram frees nothing, and a campaign's worlds come in a few dozen shapes
#: (nominal and filtered: two per obstacle count).
REUSE_CAPACITY = 256
_REUSED: OrderedDict = OrderedDict()

#: The controllers :func:`fly` reuses across worlds: registered factories that read nothing
#: of the scenario but its gains (another registered name is reused only for an equal
#: scenario, since its factory may read the start, the goal or the obstacles).
WORLD_FREE_CONTROLLERS = frozenset({"se3", "lqr"})


def _content(scenario) -> str | None:
    """A digest of the scenario and its vehicle file's parameters (``None``: not picklable)."""
    try:
        # the vehicle file's parameters too: the file may change under the same scenario
        data = pickle.dumps((scenario, scenario.vehicle_params()), protocol=5)
    except (pickle.PicklingError, TypeError, AttributeError):
        return None
    return hashlib.sha256(data).hexdigest()


def _reuse_key(scenario, controller, use_filter, meshcat):
    """The key under which :func:`fly` reuses a diagram, or ``None`` (not reusable: a
    controller given as a factory or a system rather than a registered name, or a fleet):
    the world shape (:func:`~tcbf_drake.builder.world_shape`) for the controllers of
    :data:`WORLD_FREE_CONTROLLERS`, else the scenario's whole content; and the meshcat drawn
    in (a diagram's visualizer draws in one; the cache holds it, so its ``id`` stays its)."""
    if not isinstance(controller, str) or scenario.is_fleet:
        return None
    where = None if meshcat is None else id(meshcat)
    if controller in WORLD_FREE_CONTROLLERS:
        try:
            shape = world_shape(scenario)
        except (pickle.PicklingError, TypeError, AttributeError):
            return None
        return ("shape", shape, controller, bool(use_filter), where)
    content = _content(scenario)
    if content is None:
        return None
    return ("content", content, controller, bool(use_filter), where)


def fly(
    scenario: Scenario,
    *,
    use_filter: bool = True,
    controller="se3",
    plan: NominalPlan | None = None,
    duration: float | None = None,
    meshcat=None,
    record: bool = False,
    simulator_config=FLIGHT_SIMULATOR_CONFIG,
    progress: Callable[[float, float], None] | None = None,
    reuse: bool = True,
) -> Flight:
    """One flight: ``simulate(MakeNavigationDiagram(scenario, ...))``. Returns a
    :class:`Flight`: ``fly(s).metrics``, or ``result, nav = fly(s)``.

    **Reuse.** pydrake never frees a Python ``LeafSystem``, so every diagram built stays in
    the process (≈ 3 MB a flight). With ``reuse`` (the default), a flight flies a diagram
    built before for a world of the same shape (:func:`~tcbf_drake.builder.world_shape`: the
    same vehicle, controller, filter configuration and formulation, disturbances, obstacle
    kinds and meshcat; the obstacles' places and sizes, the bounds, start, goal, plan, seed
    and the barrier and formulation gains may differ): the world goes into a fresh context
    (:meth:`~tcbf_drake.builder.NavigationDiagram.with_world`), and the flight equals one of
    a diagram built for it (tested to the bit). So a campaign, a notebook re-flying, the live
    sliders, or repeated flights keep the memory flat (``python -m
    benchmarks.flight_memory``). Not reused: controllers given as factories or systems (and,
    across worlds, registered names outside :data:`WORLD_FREE_CONTROLLERS`), fleets, gains
    that change the filter's input set, and after :data:`REUSE_CAPACITY` other shapes. The
    returned ``nav`` is the record of the world flown (its ``scenario``, ``plan``,
    ``transfer``).

    Args:
        scenario: a validated scenario.  use_filter: insert the tCBF filter.
        duration: [s]; default :func:`default_duration`.
        meshcat: visualize in this Meshcat; ``record`` keeps an animation recording.
        controller, plan: as :func:`~tcbf_drake.builder.MakeNavigationDiagram`.
        simulator_config, progress: as :func:`simulate`.
        reuse: fly a diagram built for a world of this shape before (above).
    """
    if scenario.is_fleet:
        raise ValueError(
            f"fly: {scenario.name!r} is a fleet of {scenario.fleet_size} vehicles; fly it with "
            "tcbf_drake.fleet.fly_fleet (or one vehicle: fly(scenario.vehicle_scenario(k)) "
            "with the fleet removed)"
        )
    key = _reuse_key(scenario, controller, use_filter, meshcat) if reuse else None
    hit = None if key is None else _REUSED.get(key)
    content = None if key is None else _content(scenario)  # (before anything reads it)
    nav = None
    if hit is not None:
        _REUSED.move_to_end(key)
        base, built_from = hit  # the diagram and the digest of the scenario it was built from
        if (plan is None or plan is base.plan) and content == built_from:
            nav = base  # the diagram's own world (its plan too)
        else:
            try:
                nav = base.with_world(base.make_world(scenario, plan))
            except ValueError:  # gains that change the filter's input set: build anew
                nav = None
    if nav is None:
        nav = MakeNavigationDiagram(
            scenario, controller=controller, use_filter=use_filter, meshcat=meshcat, plan=plan
        )
        if key is not None:  # (a scenario changed in place later is another world)
            _REUSED[key] = (nav, content)
            while len(_REUSED) > REUSE_CAPACITY:
                _REUSED.popitem(last=False)
    if duration is None:
        duration = default_duration(scenario, nav.plan)
    result = simulate(
        nav,
        duration,
        progress=progress,
        record=meshcat is not None and record,
        simulator_config=simulator_config,
    )
    return Flight(result, nav)


def fly_both(
    scenario: Scenario,
    controller="se3",
    duration=None,
    meshcat=None,
    progress=None,
    flight_progress=None,
):
    """The nominal-only and the filtered flight on the same nominal plan; the filtered one in
    ``meshcat`` (recorded) when given. Returns ``(nominal, filtered, nav_of_filtered)``; if
    the nominal flight is interrupted, ``filtered`` is ``None`` and ``nav`` the nominal's.

    Args:
        scenario: a validated scenario.  duration: [s] (default :func:`default_duration`).
        meshcat: fly the filtered flight in this Meshcat, recorded.
        controller: a registered name or a factory (a fresh controller per flight).
        progress: ``progress(message)``, a line per stage.
        flight_progress: ``flight_progress(t, duration)`` during each flight (:func:`simulate`).
    """
    say = progress or (lambda msg: None)
    say("planning (RRT* + minimum snap)")
    plan = plan_nominal(scenario)
    say(f"  {len(plan.waypoints)} waypoints, trajectory {plan.trajectory.end_time():.1f} s")
    say("flying nominal (no filter)")
    nominal, nav = fly(
        scenario,
        use_filter=False,
        controller=controller,
        plan=plan,
        duration=duration,
        progress=flight_progress,
    )
    if not nominal.complete:
        return nominal, None, nav
    say("flying filtered (tCBF-QP)")
    filtered, nav = fly(
        scenario,
        use_filter=True,
        controller=controller,
        plan=plan,
        duration=duration,
        meshcat=meshcat,
        record=meshcat is not None,
        progress=flight_progress,
    )
    return nominal, filtered, nav
