"""Fleets: K quadrotors in one diagram, each with its own certified filter, kept apart from
each other by reciprocal pair rows (:class:`~tcbf_drake.core.braking.ReciprocalPairs`).

    scenario = load_scenario("antipodal_8")            # fleet: {pattern: antipodal, count: 8}
    flight = fly_fleet(scenario)                       # the default (braking) filter
    flight.metrics.min_separation, flight.metrics.goals_reached
    flight.vehicles[3].metrics.min_clearance_true      # one vehicle's FlightMetrics

**The diagram** (:func:`MakeFleetDiagram`). Vehicle ``k`` is a whole navigation diagram of
:func:`~tcbf_drake.builder.MakeNavigationDiagram` for :meth:`~tcbf_drake.scenario.Scenario.
vehicle_scenario` ``(k)`` (its start and goal, its own plan, nominal controller, filter, mixer,
plant and loggers), named ``vehicle_k`` in one ``DiagramBuilder``. One :class:`FleetPositions`
gathers every plant's position and velocity into the ``fleet`` input of each vehicle's filter
(a cached output: computed once per tick for all K filters). K = 1 is the single-vehicle
flight, to the bit (tested).

**Inter-vehicle safety.** Each vehicle's braking filter gets one row per other vehicle: its
half of the pair's braking barrier (R2), so that the two halves together are the pair's CBF
condition whatever else each vehicle does, and each vehicle solves its own small QP; the
world's obstacles stay in every vehicle's rows. The deadlock breaking is the formulation's
circulation push (:func:`~tcbf_drake.safety.formulations.circulation_push`): on a pair row
its direction ``e3 × n`` is opposite for the two vehicles, so two vehicles meeting head-on
both turn to their right and pass, and a ring of them converging on one point circulates
(measured in ``python -m benchmarks.fleet``).

What this is not (yet): the systems are not vectorised over K (each vehicle is its own
set of LeafSystems, so the dispatch is paid K times per tick; ``benchmarks.fleet`` reports
vehicle-ticks per CPU-second), the pair rows run the filter's general Python path (the
compiled whole tick has no pair rows), campaigns do not batch worlds into one diagram, and
``certify`` does not sample pairs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from tcbf_drake import kernels
from tcbf_drake.builder import CONTROLLERS, MakeNavigationDiagram, NavigationDiagram
from tcbf_drake.metrics import GOAL_TOLERANCE, FlightMetrics
from tcbf_drake.scenario import Scenario
from tcbf_drake.simconfig import FLIGHT_SIMULATOR_CONFIG, make_simulator
from tcbf_drake.simulate import FlightResult, _logs, default_duration
from tcbf_drake.threads import single_threaded_blas


class FleetPositions(LeafSystem):
    """Every vehicle's position and velocity in one vector.

    .. pydrake_system::

        name: FleetPositions
        input_ports:
        - state_0
        - ...
        - state_{K-1}
        output_ports:
        - fleet

    ``state_k`` (18): vehicle ``k``'s plant state; ``fleet`` (6 K): ``(p_k, v_k)`` for
    ``k = 0 … K−1`` [m, m/s].
    """

    def __init__(self, count: int):
        super().__init__()
        if not (isinstance(count, int) and count >= 1):
            raise ValueError(f"FleetPositions: count must be an integer >= 1, got {count!r}")
        self.count = count
        self._ins = [self.DeclareVectorInputPort(f"state_{k}", 18) for k in range(count)]
        self.DeclareVectorOutputPort("fleet", 6 * count, self._calc)

    def _calc(self, context, output):
        out = output.get_mutable_value()
        for k, port in enumerate(self._ins):
            out[6 * k : 6 * k + 6] = port.Eval(context)[0:6]


@dataclass
class FleetDiagram:
    """A fleet's diagram (:func:`MakeFleetDiagram`): the built ``diagram``, one
    :class:`~tcbf_drake.builder.NavigationDiagram` per vehicle (``vehicles``), the
    :class:`FleetPositions` and the fleet's ``scenario``."""

    diagram: object
    vehicles: list[NavigationDiagram]
    positions: FleetPositions
    scenario: Scenario


def MakeFleetDiagram(
    scenario: Scenario, *, controller="se3", use_filter: bool = True, log_period=None
) -> FleetDiagram:
    """The diagram of a fleet scenario (module docstring): vehicle ``k`` is ``vehicle_k``, a
    navigation diagram of its :meth:`~tcbf_drake.scenario.Scenario.vehicle_scenario`.

    Args:
        scenario: a validated scenario (a fleet, or a single vehicle: K = 1).
        controller: a registered name (``"se3"``, ``"lqr"``) or a factory
            ``(params, scenario) -> system`` called once per vehicle (a single system cannot
            fly K vehicles); a listed vehicle's own ``controller`` (a registered name) takes
            its place for that vehicle.
        use_filter: each vehicle's filter (with the pair rows), or the nominal flights only.
        log_period: as :func:`~tcbf_drake.builder.MakeNavigationDiagram`.

    Raises:
        TypeError: ``controller`` is a system instance and the fleet has more than one vehicle.
        ValueError: a vehicle's ``controller`` is not a registered name.
    """
    K = scenario.fleet_size
    if K > 1 and not (isinstance(controller, str) or isinstance(controller, type)):
        if isinstance(controller, LeafSystem) or not callable(controller):
            raise TypeError(
                "MakeFleetDiagram: a fleet needs one controller per vehicle; pass a registered "
                f"name or a factory (params, scenario) -> system, got {type(controller).__name__}"
            )
    own = [v.controller for v in scenario.vehicles] if scenario.vehicles else []
    for k, name in enumerate(own):
        if name and name not in CONTROLLERS:
            raise ValueError(
                f"vehicles[{k}].controller: unknown controller {name!r}; valid names are "
                f"{sorted(CONTROLLERS)}"
            )
    builder = DiagramBuilder()
    vehicles = [
        MakeNavigationDiagram(
            scenario.vehicle_scenario(k) if scenario.is_fleet else scenario,
            builder=builder,
            controller=own[k] if k < len(own) and own[k] else controller,
            use_filter=use_filter,
            log_period=log_period,
            name=f"vehicle_{k}",
        )
        for k in range(K)
    ]
    positions = builder.AddNamedSystem("fleet_positions", FleetPositions(K))
    for k, nav in enumerate(vehicles):
        builder.Connect(nav.diagram.GetOutputPort("state"), positions.get_input_port(k))
        if nav.diagram.HasInputPort("fleet"):
            builder.Connect(positions.get_output_port(), nav.diagram.GetInputPort("fleet"))
    diagram = builder.Build()
    diagram.set_name("fleet")
    return FleetDiagram(diagram, vehicles, positions, scenario)


@dataclass
class FleetMetrics:
    """What a fleet flight measured (each vehicle's own :class:`~tcbf_drake.metrics.
    FlightMetrics` is in :attr:`FleetResult.vehicles`).

    Attributes:
        vehicles: K.
        unsafe: vehicles whose flight was unsafe (obstacle, ground, box, loss of control).
        obstacle_collisions: vehicles that touched an obstacle.
        vehicle_collisions: pairs of vehicles whose bodies touched (centres closer than two
            body radii) at some time.
        min_separation: [m] the smallest distance between two vehicles' centres over the
            flight (``inf`` for one vehicle).
        min_pair_clearance: [m] ``min_separation`` minus two body radii (< 0: a collision).
        min_pair_clearance_inflated: [m] ``min_separation`` minus the pair separation the
            filters keep (``2 r_B + filter.margin``; < 0: the certified set was left).
        goals_reached: vehicles within :data:`~tcbf_drake.metrics.GOAL_TOLERANCE` of their goal
            at the end.
        completion_time: [s] the time after which every vehicle stays within the tolerance of
            its goal (``nan`` if one never arrives).
        qp_failures, slack_ticks: summed over the vehicles.
        min_clearance_true: [m] the smallest obstacle clearance of any vehicle.
        wall_time: [s] the simulation's wall-clock time; cpu_time: [s] its CPU time.
        vehicle_ticks_per_cpu_second: K × filter ticks / CPU time.
    """

    vehicles: int
    unsafe: int
    obstacle_collisions: int
    vehicle_collisions: int
    min_separation: float
    min_pair_clearance: float
    min_pair_clearance_inflated: float
    goals_reached: int
    completion_time: float
    qp_failures: int
    slack_ticks: int
    min_clearance_true: float
    wall_time: float
    cpu_time: float
    vehicle_ticks_per_cpu_second: float

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def safe(self) -> bool:
        """No unsafe vehicle and no pair of vehicles in contact."""
        return self.unsafe == 0 and self.vehicle_collisions == 0


@dataclass
class FleetResult:
    """A fleet flight: ``vehicles`` (one :class:`~tcbf_drake.simulate.FlightResult` per
    vehicle), the fleet's ``metrics``, ``label`` (``"filtered"`` or ``"nominal"``) and
    ``complete`` (``False`` after a Ctrl-C)."""

    label: str
    vehicles: list[FlightResult]
    metrics: FleetMetrics
    complete: bool = True


def fleet_metrics(fd: FleetDiagram, results, wall: float, cpu: float, duration: float):
    """:class:`FleetMetrics` of the flown ``results`` (one per vehicle of ``fd``)."""
    params = fd.vehicles[0].params
    sep = 2.0 * params.body_radius + fd.scenario.filter.margin
    n = min(r.logs.state.shape[1] for r in results)
    P = np.stack([r.logs.state[0:3, :n].T for r in results], axis=1)  # (T, K, 3)
    t = results[0].logs.t("state")[:n]
    K = len(results)
    dmin = np.full(n, np.inf)
    touching = set()
    for i in range(K):
        if i + 1 == K:
            break
        d = np.linalg.norm(P[:, i + 1 :, :] - P[:, i : i + 1, :], axis=2)  # (T, K - i - 1)
        dmin = np.minimum(dmin, d.min(axis=1))
        for j in np.flatnonzero(d.min(axis=0) < 2.0 * params.body_radius):
            touching.add((i, i + 1 + int(j)))
    goals = np.array([v.scenario.goal for v in fd.vehicles], dtype=float)
    err = np.linalg.norm(P - goals[None, :, :], axis=2)  # (T, K)
    away = np.flatnonzero(np.any(err > GOAL_TOLERANCE, axis=1))
    if not len(away):
        done = float(t[0])
    elif away[-1] + 1 < n:
        done = float(t[away[-1] + 1])
    else:
        done = math.nan
    ms = [r.metrics for r in results]
    period = 1.0 / fd.scenario.filter.rate
    ticks = K * (duration / period + 1.0)
    smin = float(dmin.min()) if K > 1 else math.inf
    return FleetMetrics(
        vehicles=K,
        unsafe=sum(not m.safe for m in ms),
        obstacle_collisions=sum(bool(m.collided) for m in ms),
        vehicle_collisions=len(touching),
        min_separation=smin,
        min_pair_clearance=smin - 2.0 * params.body_radius,
        min_pair_clearance_inflated=smin - sep,
        goals_reached=sum(bool(m.reached_goal) for m in ms),
        completion_time=done,
        qp_failures=sum(int(m.qp_failures) for m in ms),
        slack_ticks=sum(int(m.slack_ticks) for m in ms),
        min_clearance_true=min(float(m.min_clearance_true) for m in ms),
        wall_time=wall,
        cpu_time=cpu,
        vehicle_ticks_per_cpu_second=ticks / cpu if cpu > 0 else math.inf,
    )


def simulate_fleet(fd: FleetDiagram, duration: float, simulator_config=None) -> FleetResult:
    """Fly the fleet diagram ``fd`` for ``duration`` [s] from hover at every start.

    Raises:
        ValueError: a non-positive or non-finite ``duration``.
    """
    duration = float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"simulate_fleet: duration must be a finite number > 0 s, got {duration}")
    sim = make_simulator(fd.diagram, simulator_config or FLIGHT_SIMULATOR_CONFIG)
    ctx = sim.get_mutable_context()
    for nav in fd.vehicles:
        nav.plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(nav.initial_state())
    kernels.warm_up()
    complete = True
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with single_threaded_blas():
            sim.Initialize()
            sim.AdvanceTo(duration)
    except KeyboardInterrupt:
        complete = False
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    flown = ctx.get_time()
    results = []
    for nav in fd.vehicles:
        logs = _logs(nav, ctx)
        metrics = FlightMetrics.from_logs(nav, logs, nav.scenario, wall)
        label = "filtered" if nav.filter is not None else "nominal"
        results.append(FlightResult(label, metrics, logs, complete))
    label = results[0].label
    return FleetResult(label, results, fleet_metrics(fd, results, wall, cpu, flown), complete)


@dataclass
class FleetFlight:
    """What :func:`fly_fleet` returns: the :class:`FleetResult` (also read through
    ``.metrics`` and ``.vehicles``) and the :class:`FleetDiagram` that flew it."""

    result: FleetResult
    diagram: FleetDiagram

    @property
    def metrics(self) -> FleetMetrics:
        return self.result.metrics

    @property
    def vehicles(self) -> list[FlightResult]:
        return self.result.vehicles


def fly_fleet(
    scenario: Scenario,
    *,
    controller="se3",
    use_filter: bool = True,
    duration: float | None = None,
    simulator_config=None,
) -> FleetFlight:
    """One flight of every vehicle of ``scenario`` in one diagram (:func:`MakeFleetDiagram`);
    ``duration`` [s] defaults to the longest vehicle's :func:`~tcbf_drake.simulate.
    default_duration`."""
    fd = MakeFleetDiagram(scenario, controller=controller, use_filter=use_filter)
    if duration is None:
        duration = max(default_duration(nav.scenario, nav.plan) for nav in fd.vehicles)
    return FleetFlight(simulate_fleet(fd, duration, simulator_config), fd)


#: Replay colours of a fleet's filtered vehicles: at the goal, short of it (safe), unsafe.
FLEET_COLOURS = {
    "arrived": (0.55, 0.0, 0.85),
    "short": (0.35, 0.35, 0.35),
    "unsafe": (0.9, 0.0, 0.0),
}


def fleet_replay(meshcat, scenario: Scenario, fd: FleetDiagram, runs: dict, title: str) -> str:
    """Draw the world and animate every vehicle of each fleet flight in ``runs``
    (``{"nominal": FleetResult, "filtered": FleetResult}``, either or both) in one recording;
    return the replay's standalone HTML (titled, legend on the page, seekable with ``?t=``).

    The filtered vehicles are coloured by outcome (:data:`FLEET_COLOURS`: purple at the goal,
    grey short of it, red unsafe) and carry a pin and their start (blue) and goal (green);
    the nominal vehicles are orange."""
    from pydrake.geometry import Box, MeshcatAnimation, Rgba, Sphere
    from pydrake.math import RigidTransform

    from tcbf_drake import viz

    meshcat.Delete(viz.ROOT)
    params = fd.vehicles[0].params
    starts, goals = scenario.fleet_endpoints()
    viz.frame_camera(meshcat, scenario, np.vstack([starts, goals]))
    viz.draw_world(meshcat, scenario, params)
    for k in range(len(starts)):
        meshcat.SetObject(f"{viz.ROOT}/fleet/starts/{k}", Box(0.15, 0.15, 0.15), viz.START)
        meshcat.SetTransform(f"{viz.ROOT}/fleet/starts/{k}", RigidTransform(starts[k]))
        meshcat.SetObject(f"{viz.ROOT}/fleet/goals/{k}", Sphere(0.1), viz.GOAL)
        meshcat.SetTransform(f"{viz.ROOT}/fleet/goals/{k}", RigidTransform(goals[k]))
    animation = MeshcatAnimation(frames_per_second=30)
    height = viz.pin_height(scenario)
    for label, result in runs.items():
        for k, run in enumerate(result.vehicles):
            m = run.metrics
            if label == "nominal":
                rgba = viz.ORANGE
            else:
                key = "unsafe" if not m.safe else ("arrived" if m.reached_goal else "short")
                rgba = Rgba(*FLEET_COLOURS[key], 1.0)
            path = f"{viz.ROOT}/fleet/{label}/{k}"
            viz.animate_vehicle(meshcat, animation, path, run.logs, rgba, params)
            if label == "filtered":
                viz.animate_pin(meshcat, animation, f"{path}_pin", run.logs, height, rgba)
    meshcat.SetAnimation(animation)
    entries = [
        ("filtered vehicle at its goal", [Rgba(*FLEET_COLOURS["arrived"], 1.0)]),
        ("filtered vehicle short of its goal", [Rgba(*FLEET_COLOURS["short"], 1.0)]),
        ("filtered vehicle, unsafe", [Rgba(*FLEET_COLOURS["unsafe"], 1.0)]),
        ("nominal vehicle (no filter)", [viz.ORANGE]),
        ("start / goal", [viz.START, viz.GOAL]),
        ("obstacle / inflated shell", [viz.RED, viz.SHELL]),
    ]
    html = viz.titled_html(meshcat.StaticHtml(), title)
    return viz.seekable_html(viz.legend_html(html, entries))


def fleet_document(scenario: Scenario, controller: str, runs: dict) -> dict:
    """metrics.json of a fleet flight: per label the fleet's metrics and one RUN record per
    vehicle (strict JSON: non-finite values are ``null``)."""
    doc = {"scenario": scenario.name, "controller": controller, "vehicles": scenario.fleet_size,
           "formulation": scenario.filter.formulation}  # fmt: skip
    if any(v.controller for v in scenario.vehicles):  # a mixed fleet: each vehicle's
        doc["controllers"] = [v.controller or controller for v in scenario.vehicles]
    for label, result in runs.items():
        fleet = {
            k: (v if not isinstance(v, float) or math.isfinite(v) else None)
            for k, v in result.metrics.as_dict().items()
        }
        doc[label] = {
            "fleet": fleet,
            "complete": bool(result.complete),
            "vehicles": [r.metrics.to_json()[0] for r in result.vehicles],
        }
    return doc


def fleet_summary(runs: dict) -> str:
    """The fleet's summary table (one row per flight), with units."""
    cols = (
        ("vehicles", "", "{:d}"),
        ("vehicle_collisions", "pairs", "{:d}"),
        ("obstacle_collisions", "", "{:d}"),
        ("unsafe", "", "{:d}"),
        ("goals_reached", "", "{:d}"),
        ("completion_time", "s", "{:.2f}"),
        ("min_separation", "m", "{:.3f}"),
        ("qp_failures", "ticks", "{:d}"),
        ("slack_ticks", "ticks", "{:d}"),
    )
    labels = list(runs)
    width = max(len(f"{c} [{u}]" if u else c) for c, u, _ in cols) + 2
    lines = [" " * width + "".join(f"{label:>12s}" for label in labels)]
    for c, u, fmt in cols:
        name = f"{c} [{u}]" if u else c
        vals = []
        for label in labels:
            v = getattr(runs[label].metrics, c)
            vals.append(f"{(fmt.format(v) if math.isfinite(v) else str(v)):>12s}")
        lines.append(f"{name:<{width}s}" + "".join(vals))
    return "\n".join(lines)
