"""``MakeNavigationDiagram``: the whole navigation diagram from a scenario (Sec. 4).

planner output → ``MinimumSnapSource`` → nominal controller (swappable) → ``TcbfFilter`` in
the scenario's formulation (``filter.formulation``: ``acceleration``, ``paper`` or
``backstep``; the controller's optional ``a_nom`` output feeds the acceleration formulation)
(or a ``ZeroOrderHold`` at the same rate when the filter is off) → ``RotorMixer`` →
``QuadrotorPlant``; a ``WitnessMapBlock`` evaluates ``V`` and ``b2`` in both cases (logged, and
read by the metrics); ``SceneGraph`` and ``MeshcatVisualizer`` are optional; every subsystem
is named and every signal goes through one C++ ``Multiplexer`` into one ``VectorLogSink``
(:class:`Telemetry`). The whole is one Diagram named ``navigation`` that exports the
plant's ``disturbance`` input and the outputs of :data:`EXPORTED_OUTPUTS`; it can be its own
root or be added into a user's ``DiagramBuilder`` (``builder=``) and wired to a wind source,
an estimator or a logger there.
"""

from __future__ import annotations

import dataclasses
import hashlib
import pickle
import warnings
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role, SceneGraph
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    ConstantVectorSource,
    Demultiplexer,
    DiscreteTimeDelay,
    LogVectorOutput,
    Multiplexer,
    VectorLogSink,
    ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial

from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.disturbances import (
    DisturbanceMonitor,
    RotorEfficiency,
    SensorNoise,
    WindDrag,
    WrenchSum,
    noise_allowance,
)
from tcbf_drake.factories import (  # noqa: F401 (handed on: users import them from here too)
    FLOOR_SPHERE_RADIUS,
    fleet_index,
    floor_sphere,
    make_braking,
    make_formulation,
    make_transfer,
)
from tcbf_drake.nominal.lqr import LqrController
from tcbf_drake.nominal.minsnap import minimum_snap
from tcbf_drake.nominal.planner import plan_rrt_star
from tcbf_drake.nominal.reference import check_controller_contract
from tcbf_drake.nominal.se3 import SE3Controller
from tcbf_drake.nominal.source import MinimumSnapSource, ReferencePlan, yaw_profile
from tcbf_drake.obstacle_geometry import MAX_REGISTERED, ObstacleGeometry
from tcbf_drake.quadrotor.params import QuadrotorParams, mixer_matrix
from tcbf_drake.quadrotor.plant import QuadrotorGeometry, QuadrotorPlant, RotorMixer
from tcbf_drake.safety.filter import FilterWorld, TcbfFilter
from tcbf_drake.safety.witness_block import WitnessMapBlock
from tcbf_drake.scenario import Scenario
from tcbf_drake.viz import VEHICLE_PREFIX

#: Registered nominal controllers: name -> factory(params, scenario) -> LeafSystem.
CONTROLLERS: dict[str, Callable] = {
    "se3": lambda params, scenario: SE3Controller(params, scenario.gains.se3()),
    "lqr": lambda params, scenario: LqrController(params),
}


def rotor_box(params):
    """``(mixer⁻¹, 0, ω²_max)``: the quadrotor's input set on ``(f, M)`` as
    :class:`~tcbf_drake.safety.filter.TcbfFilter`'s ``input_box`` (the rotor limits the mixer
    clips to)."""
    return np.linalg.inv(mixer_matrix(params)), 0.0, float(params.omega2_max)


def register_controller(name: str, factory: Callable) -> None:
    """Register a nominal controller factory ``factory(params, scenario)`` under ``name``."""
    CONTROLLERS[name] = factory


@dataclass
class NominalPlan:
    """RRT* waypoints (K, 3) and the minimum-snap trajectory through them; ``yaw`` is the
    reference's yaw spline (:func:`~tcbf_drake.nominal.source.yaw_profile`), computed by the
    first diagram built on the plan and reused by the next (the nominal and filtered flights
    of one plan share it)."""

    waypoints: np.ndarray
    trajectory: PiecewisePolynomial
    yaw: PiecewisePolynomial | None = None


def plan_nominal(
    scenario: Scenario, params: QuadrotorParams | None = None, seed: int | None = None
) -> NominalPlan:
    """RRT* (seeded; memoized) then minimum snap, as in Sec. 4.3 (or the straight segment when
    ``scenario.planner.algorithm == "straight"``). RRT* avoids the static spheres and shapes
    inflated by the body radius and ``planner.margin``; moving obstacles are the filter's."""
    params = params or scenario.vehicle_params()
    if scenario.planner.algorithm == "straight":
        waypoints = np.array([scenario.start, scenario.goal], dtype=float)
        return NominalPlan(waypoints, minimum_snap(waypoints, config=scenario.planner.minsnap()))
    waypoints = plan_rrt_star(
        scenario.bounds.lower,
        scenario.bounds.upper,
        scenario.start,
        scenario.goal,
        scenario.centers,
        scenario.planner_radii(params),
        seed=scenario.seed if seed is None else seed,
        config=scenario.planner.planner(),
        shapes=scenario.shape_set(params.body_radius + scenario.planner.margin, static_only=True),
    )
    return NominalPlan(waypoints, minimum_snap(waypoints, config=scenario.planner.minsnap()))


#: Output ports the navigation diagram exports: name -> what (see :func:`MakeNavigationDiagram`).
EXPORTED_OUTPUTS = {
    "state": "x2, the plant's 18 states",
    "u_nom": "the nominal (f, M) as sampled at the control ticks",
    "u_applied": "the (f, M) the filter outputs (u_safe), or the held u_nom without filter; "
    "with disturbances.delay_ticks the mixer gets it that many ticks later",
    "filter_status": "0 hard QP, 1 slack, 2 fallback (only with the filter)",
    "filter_min_b2": "min_i of the barrier the formulation keeps (only with the filter)",
    "filter_intervention": "‖u_safe − u_nom‖ (only with the filter)",
    "filter_slack": "σ of the slack stage (only with the filter)",
}


#: Signals wider than this many numbers (a row per obstacle: the filter's ``b2``, the witness's
#: ``witness_b2``) go to a second logger sampled every :data:`WIDE_LOG_PERIOD` seconds, so that a
#: flight among thousands of obstacles logs megabytes, not gigabytes; their minimum is logged at
#: every tick (``min_b2``, ``witness_min_b2``).
WIDE_SIGNAL = 64
WIDE_LOG_PERIOD = 0.1


@dataclass
class Telemetry:
    """The navigation diagram's loggers: every logged signal goes through one C++
    ``Multiplexer`` into one ``VectorLogSink`` (named ``telemetry``), sampled at the log
    period; ``layout[name]`` is the rows of signal ``name`` (:data:`~tcbf_drake.metrics.
    SIGNALS`) in the logged vector. Signals wider than :data:`WIDE_SIGNAL` go instead to
    ``wide_sink`` (named ``telemetry_wide``, every :data:`WIDE_LOG_PERIOD` s), rows
    ``wide_layout[name]``."""

    sink: VectorLogSink
    layout: dict[str, slice]
    wide_sink: WideRecorder | None = None
    wide_layout: dict[str, slice] = field(default_factory=dict)


def _split_wide(builder, logged):
    """``(narrow, wide)`` lists of ``logged``'s entries: a port that holds a signal wider than
    :data:`WIDE_SIGNAL` is cut by a C++ ``Demultiplexer`` into its named pieces (in the order of
    its rows, which must cover it without gaps), each piece going to the list of its width."""
    narrow, wide = [], []
    for k, (names, port) in enumerate(logged):
        if max(r.stop - r.start for r in names.values()) <= WIDE_SIGNAL:
            narrow.append((names, port))
            continue
        pieces = sorted(names.items(), key=lambda item: item[1].start)
        sizes = [r.stop - r.start for _, r in pieces]
        if (
            pieces[0][1].start != 0
            or sum(sizes) != port.size()
            or any(a[1].stop != b[1].start for a, b in zip(pieces, pieces[1:], strict=False))
        ):
            raise ValueError(f"telemetry: the rows of {sorted(names)} do not tile their port")
        demux = builder.AddNamedSystem(f"telemetry_split_{k}", Demultiplexer(sizes))
        builder.Connect(port, demux.get_input_port(0))
        for i, ((name, _), size) in enumerate(zip(pieces, sizes, strict=True)):
            entry = ({name: slice(0, size)}, demux.get_output_port(i))
            (wide if size > WIDE_SIGNAL else narrow).append(entry)
    return narrow, wide


def _mux(builder, logged, name: str):
    """``(output port, layout)`` of one C++ ``Multiplexer`` over ``logged``'s ports."""
    mux = builder.AddNamedSystem(f"{name}_mux", Multiplexer([port.size() for _, port in logged]))
    layout, start = {}, 0
    for i, (names, port) in enumerate(logged):
        builder.Connect(port, mux.get_input_port(i))
        for key, rows in names.items():
            layout[key] = slice(start + rows.start, start + rows.stop)
        start += port.size()
    return mux.get_output_port(), layout


class WideRecorder(LeafSystem):
    """A logger for wide signals: records its input every ``period`` seconds into a list that
    an initialization event clears (so a re-simulated diagram records afresh). Drake's
    ``VectorLogSink`` reserves 1000 samples at context creation (160 MB for a 20 000-number
    signal); this keeps only the samples taken. ``FindLog(context)`` returns itself, with the
    ``data()`` (size × K) and ``sample_times()`` (K,) of a ``VectorLog``."""

    def __init__(self, size: int, period: float):
        super().__init__()
        self._in = self.DeclareVectorInputPort("data", size)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._record)
        self.DeclareInitializationPublishEvent(self._restart)
        self._size = size
        self._t, self._x = [], []

    def _restart(self, context):
        self._t, self._x = [], []
        self._record(context)

    def _record(self, context):
        if self._t and context.get_time() <= self._t[-1]:
            return
        self._t.append(context.get_time())
        self._x.append(np.array(self._in.Eval(context), dtype=float))

    def FindLog(self, context):
        return self

    def data(self) -> np.ndarray:
        return np.array(self._x).T if self._x else np.zeros((self._size, 0))

    def sample_times(self) -> np.ndarray:
        return np.array(self._t)


def _add_telemetry(builder, logged, period: float) -> Telemetry:
    """Multiplex ``logged`` (``[({name: rows within the port}, port), ...]``) into one logger
    (and the wide signals into a second, slower one: :class:`Telemetry`)."""
    narrow, wide = _split_wide(builder, logged)
    out, layout = _mux(builder, narrow, "telemetry")
    sink = LogVectorOutput(out, builder, period)
    sink.set_name("telemetry")
    if not wide:
        return Telemetry(sink, layout)
    out, wide_layout = _mux(builder, wide, "telemetry_wide")
    recorder = builder.AddNamedSystem(
        "telemetry_wide", WideRecorder(out.size(), max(period, WIDE_LOG_PERIOD))
    )
    builder.Connect(out, recorder.get_input_port())
    return Telemetry(sink, layout, recorder, wide_layout)


# controllers already placed in a navigation diagram (a LeafSystem has one owner)
_PLACED = weakref.WeakSet()


@dataclass
class NavigationDiagram:
    """The navigation diagram (a Drake ``Diagram`` named ``navigation``) and handles to its
    named parts and loggers.

    ``diagram`` is the navigation diagram itself; ``root`` is the diagram to simulate: the same
    one, or — when it was added into a user's ``DiagramBuilder`` — ``None`` until that builder
    is built (pass the built diagram to :func:`tcbf_drake.simulate.simulate`). Its exported
    ports: input ``disturbance`` (6: world-frame force [N], body torque [N m]; unconnected
    means zero) and the outputs of :data:`EXPORTED_OUTPUTS`.
    """

    diagram: Diagram
    params: QuadrotorParams
    plan: NominalPlan
    transfer: TransferredBarrier
    plant: QuadrotorPlant
    source: MinimumSnapSource
    controller: object
    filter: TcbfFilter | None
    mixer: RotorMixer
    monitor: WitnessMapBlock
    telemetry: Telemetry | None = None
    visualizer: MeshcatVisualizer | None = None
    scene_graph: SceneGraph | None = None
    obstacle_geometry: ObstacleGeometry | None = None
    root: Diagram | None = None
    scenario: Scenario | None = None
    world: NavigationWorld | None = None
    shape: str | None = None
    seeded: tuple = ()

    @property
    def disturbance_input(self):
        """The exported ``disturbance`` input port (6: F_W [N], τ_B [N m])."""
        return self.diagram.GetInputPort("disturbance")

    def output(self, name: str):
        """The exported output port ``name`` (one of :data:`EXPORTED_OUTPUTS`)."""
        if not self.diagram.HasOutputPort(name):
            have = [
                self.diagram.get_output_port(i).get_name()
                for i in range(self.diagram.num_output_ports())
            ]
            raise KeyError(f"navigation diagram: no output port {name!r}; it has {have}")
        return self.diagram.GetOutputPort(name)

    @property
    def formulation(self):
        """The formulation of the world this record flies (``None`` without a filter).
        ``filter.formulation`` is the one the filter was built with: another world's, on a
        record from :meth:`with_world` (what :func:`~tcbf_drake.simulate.fly` returns when it
        reuses a diagram)."""
        if self.world is not None and self.world.filter is not None:
            return self.world.filter.formulation
        return None if self.filter is None else self.filter.formulation

    def reference(self, t: float) -> np.ndarray:
        """The 17-vector reference of the world this record flies at ``t`` [s]
        (``source.evaluate`` is the built world's)."""
        if self.world is None:
            return self.source.evaluate(t)
        out = np.zeros(17)
        self.world.reference.fill(t, out)
        return out

    def initial_state(self) -> np.ndarray:
        """Hover at the start at the reference's initial yaw."""
        from tcbf_drake.quadrotor.state import QuadrotorState

        r0 = self.reference(self.plan.trajectory.start_time())
        return QuadrotorState.hover(self.plan.waypoints[0], yaw=r0[15])

    # -- worlds: one diagram, many flights (the world's data lives in the context) ----------
    def make_world(self, scenario: Scenario, plan: NominalPlan | None = None) -> NavigationWorld:
        """The :class:`NavigationWorld` of ``scenario``, another world of this diagram's
        shape (:func:`world_shape`: the same vehicle, controller, filter configuration,
        formulation, disturbances, and obstacles of the same kinds in the same order; their
        places and sizes, the bounds, the start, the goal, the plan and the seed may differ).

        Args:
            scenario: a validated scenario.  plan: its nominal plan (default: planned here).

        Raises:
            ValueError: ``scenario`` is not of this diagram's shape, or its formulation's
                sizes or input set differ from the filter's (build a diagram for it).
        """
        shape = world_shape(scenario)
        if self.shape is None or shape != self.shape:
            raise ValueError(
                f"make_world: scenario {scenario.name!r} is not of this navigation diagram's "
                "shape (vehicle, controller and filter settings, disturbances, obstacle kinds "
                "and their order must be equal); build a diagram for it"
            )
        params = scenario.vehicle_params()
        plan = plan or plan_nominal(scenario, params)
        if plan.yaw is None:
            plan.yaw = yaw_profile(plan.trajectory, self.source.speed_threshold)
        transfer = make_transfer(scenario, params)
        reference = self.source.make_plan(plan.trajectory, plan.yaw)
        filter_world = None
        if self.filter is not None:
            filter_world = self.filter.world(make_formulation(scenario, params, transfer))
        seed = scenario.disturbances.seed
        return NavigationWorld(scenario, plan, transfer, reference, filter_world, seed)

    def with_world(self, world: NavigationWorld) -> NavigationDiagram:
        """This diagram flying ``world``: the same systems (nothing is built), with the
        world's ``scenario``, ``plan`` and ``transfer`` in the record;
        :func:`tcbf_drake.simulate.simulate` puts the world into the flight's context
        (:meth:`set_world`), so the flight equals one of a diagram built for the world (to the
        bit, ``tests/test_reuse.py``)."""
        if not isinstance(world, NavigationWorld):
            raise TypeError(f"with_world: expected a NavigationWorld, got {type(world).__name__}")
        return dataclasses.replace(
            self, scenario=world.scenario, plan=world.plan, transfer=world.transfer, world=world
        )

    def set_world(self, root_context) -> None:
        """Put this record's world into ``root_context`` (a context of the root diagram; no-op
        for the world the diagram was built for)."""
        w = self.world
        if w is None:
            return
        self.source.set_plan(self.source.GetMyMutableContextFromRoot(root_context), w.reference)
        self.monitor.set_transfer(
            self.monitor.GetMyMutableContextFromRoot(root_context), w.transfer
        )
        if self.filter is not None:
            self.filter.set_world(self.filter.GetMyMutableContextFromRoot(root_context), w.filter)
        for system in self.seeded:  # the wind's gusts and the sensor noise of the world's seed
            system.set_seed(system.GetMyMutableContextFromRoot(root_context), w.seed)
        if self.obstacle_geometry is not None:  # Drake's geometry answers for the world flown
            self.obstacle_geometry.set_obstacles(
                self.obstacle_geometry.GetMyMutableContextFromRoot(root_context),
                self.scene_graph,
                self.scene_graph.GetMyMutableContextFromRoot(root_context),
                w.scenario.obstacle_set(),
            )


@dataclass(frozen=True)
class NavigationWorld:
    """What changes between flights of one navigation diagram (:meth:`NavigationDiagram.
    make_world`): the scenario, its plan, its transferred barrier, the reference the source
    flies (:class:`~tcbf_drake.nominal.source.ReferencePlan`), the filter's formulation
    (:class:`~tcbf_drake.safety.filter.FilterWorld`, ``None`` without a filter) and the seed
    of the wind's gusts and the sensor noise (``disturbances.seed``). Each lives in the
    flight's context (abstract parameters), not in the systems."""

    scenario: Scenario
    plan: NominalPlan
    transfer: TransferredBarrier
    reference: ReferencePlan
    filter: FilterWorld | None
    seed: int = 0


def world_shape(scenario: Scenario) -> str:
    """A digest of what a navigation diagram's systems are built from: the vehicle and its
    parameters, the SE(3) gains (the controller's), the filter's configuration
    (:class:`~tcbf_drake.safety.filter.FilterConfig`: rate, solver, ...) and formulation name,
    the disturbances but their seed, the bounds' ``keep_inside``, the model files, and per
    obstacle its shape and whether it moves. What it leaves out is the world, rebuilt per
    flight into the context: the obstacles' places and sizes, the bounds, start, goal, plan,
    the planner's and the disturbances' seeds, the transfer gains and the formulation's gains
    (a slider's). Two scenarios with one digest fly in one
    diagram (:meth:`NavigationDiagram.make_world`; the filter still checks that the new
    formulation has its sizes and input set)."""
    kinds = [
        (o.shape, bool(o.path is not None or any(o.velocity)), o.file, o.scale)
        for o in scenario.obstacles
    ]
    data = (
        scenario.vehicle_params(),
        scenario.vehicle,
        scenario.gains.se3(),
        scenario.filter.config(),
        scenario.filter.formulation,
        dataclasses.replace(scenario.disturbances, seed=0),  # (the seed is the world's)
        scenario.bounds.keep_inside,
        scenario.models,
        kinds,
        scenario.is_fleet,
    )
    return hashlib.sha256(pickle.dumps(data, protocol=5)).hexdigest()


def _make_controller(controller, params, scenario):
    """A fresh controller system from a registered name, a factory, or an unused instance."""
    if isinstance(controller, str):
        if controller not in CONTROLLERS:
            raise ValueError(
                f"unknown controller {controller!r}; valid names are {sorted(CONTROLLERS)}"
            )
        return CONTROLLERS[controller](params, scenario)
    if isinstance(controller, LeafSystem | Diagram):
        if controller in _PLACED:
            raise TypeError(
                f"controller {controller.get_name() or type(controller).__name__!r} is already "
                "part of a navigation diagram (a Drake system has one owner): pass a factory "
                "`lambda params, scenario: MyController(...)` or a registered name to fly again"
            )
        return controller
    if isinstance(controller, type):  # a class is callable, but not a factory (params, scenario)
        name = controller.__name__
        raise TypeError(
            f"controller: got the class {name}, expected a Drake system, a registered name or a "
            f"factory; pass an instance {name}(...) or `lambda params, scenario: {name}(params)`"
        )
    if callable(controller):
        system = controller(params, scenario)
        if not isinstance(system, LeafSystem | Diagram):
            raise TypeError(
                f"controller factory {getattr(controller, '__name__', controller)!r} must return "
                f"a Drake system, got {type(system).__name__}"
            )
        return system
    raise TypeError(
        "controller must be a registered name, a Drake system or a factory "
        f"(params, scenario) -> system, got {type(controller).__name__}"
    )


def MakeNavigationDiagram(
    scenario: Scenario,
    *,
    builder: DiagramBuilder | None = None,
    controller="se3",
    use_filter: bool = True,
    meshcat=None,
    plan: NominalPlan | None = None,
    log_period: float | None = None,
    name: str = "navigation",
    geometry: bool = False,
) -> NavigationDiagram:
    """Build the navigation diagram of Sec. 4 for ``scenario``.

    planner output → ``MinimumSnapSource`` → nominal controller → ``TcbfFilter`` (or a
    ``ZeroOrderHold``) → ``RotorMixer`` → ``QuadrotorPlant``, with a ``WitnessMapBlock``, the
    loggers and, with ``meshcat``, ``SceneGraph`` and ``MeshcatVisualizer``: one Diagram named
    ``navigation`` that exports the ``disturbance`` input and the outputs of
    :data:`EXPORTED_OUTPUTS`.

    Args:
        scenario: a validated :class:`Scenario`.
        builder: add the navigation diagram into this ``DiagramBuilder`` (connect to its ports,
            build, then ``simulate(nav, T, diagram=built)``); default: it is its own root.
        controller: a registered name (``"se3"``, ``"lqr"``, ...), a factory
            ``(params, scenario) -> system`` (a fresh controller per diagram), or a system not
            yet used, meeting the nominal-controller contract
            (:mod:`tcbf_drake.nominal.reference`; checked here, naming the port).
        use_filter: insert the ``TcbfFilter``; otherwise a ``ZeroOrderHold`` at the same rate.
        meshcat: a ``pydrake.geometry.Meshcat`` to visualize in (adds ``SceneGraph``).
        geometry: add the ``SceneGraph`` without a ``meshcat`` too. With a ``SceneGraph`` the
            vehicle's model and the world's obstacles (:mod:`tcbf_drake.obstacle_geometry`;
            at most :data:`~tcbf_drake.obstacle_geometry.MAX_REGISTERED`, no half-spaces) are
            registered in it, and the diagram exports its ``QueryObject`` as the output
            ``geometry_query`` (Drake's signed-distance queries on the world flown; a
            ``MeshcatVisualizer`` with ``Role.kProximity`` draws it).
        plan: reuse a nominal plan (so nominal and filtered flights share one trajectory).
        log_period: logging period [s] (default: the control period).
        name: the diagram's name (each vehicle of a fleet has its own, :mod:`tcbf_drake.fleet`).

    A vehicle of a fleet (``scenario.fleet_size > 1``, filtered) exports one more input,
    ``fleet``: every vehicle's position and velocity (6 K, :class:`tcbf_drake.fleet.
    FleetPositions`), which its filter reads after its own state (the pair rows).

    Raises:
        TypeError: the controller breaks the contract, or the instance is already used.
        ValueError: an unknown controller name or formulation.
    """
    params = scenario.vehicle_params()
    ctrl = _make_controller(controller, params, scenario)
    check_controller_contract(ctrl)
    plan = plan or plan_nominal(scenario, params)
    transfer = make_transfer(scenario, params)
    period = 1.0 / scenario.filter.rate
    log_period = log_period or period

    inner = DiagramBuilder()
    plant = inner.AddNamedSystem("quadrotor", QuadrotorPlant(params))
    source = inner.AddNamedSystem(
        "minimum_snap_source", MinimumSnapSource(plan.trajectory, yaw=plan.yaw)
    )
    plan.yaw = source.yaw
    inner.AddNamedSystem("nominal_controller", ctrl)
    mixer = inner.AddNamedSystem("rotor_mixer", RotorMixer(params))
    monitor = inner.AddNamedSystem("witness_map", WitnessMapBlock(transfer))
    dist = scenario.disturbances
    seeded = []  # the systems that draw random numbers (their seed is the world's)
    sensed = plant.get_state_output_port()  # what the controller and the filter see
    if dist.sensor_noise.active():
        n = dist.sensor_noise
        noise = inner.AddNamedSystem(
            "sensor_noise",
            SensorNoise(n.position, n.velocity, n.attitude_deg, n.rates, period, seed=dist.seed),
        )
        seeded.append(noise)
        inner.Connect(plant.get_state_output_port(), noise.get_input_port(0))
        sensed = noise.GetOutputPort("measured_state")
    inner.Connect(sensed, ctrl.get_state_input_port())
    inner.Connect(source.get_reference_output_port(), ctrl.get_reference_input_port())
    inner.Connect(plant.get_state_output_port(), monitor.get_state_input_port())
    logged = []  # (names and their rows, port): one Multiplexer and one logger below
    filt = None
    if use_filter:
        formulation = make_formulation(scenario, params, transfer)
        if (
            formulation.nominal_input_size
            and formulation.name == "acceleration"
            and not ctrl.HasOutputPort("a_nom")
        ):
            warnings.warn(
                f"nominal controller {ctrl.get_name() or type(ctrl).__name__!r} has no 'a_nom' "
                f"output: the {formulation.name} formulation reads a_nom off u_nom, and its "
                "realisation can then fight the controller's attitude loop (measured: the LQR "
                "on head_on collides); give the controller desired_acceleration(x, r), or use "
                "filter.formulation paper or backstep",
                RuntimeWarning,
                stacklevel=2,
            )
        filt = inner.AddNamedSystem(
            "tcbf_filter",
            TcbfFilter(formulation, config=scenario.filter.config(), input_box=rotor_box(params)),
        )
        fleet_in = None
        if formulation.num_x2 > 18:  # a fleet's vehicle: its state, then the fleet's (p, v)
            mux = inner.AddNamedSystem("fleet_state", Multiplexer([18, formulation.num_x2 - 18]))
            inner.Connect(sensed, mux.get_input_port(0))
            inner.Connect(mux.get_output_port(0), filt.get_state_input_port())
            fleet_in = mux.get_input_port(1)
        else:
            inner.Connect(sensed, filt.get_state_input_port())
        inner.Connect(ctrl.get_u_nom_output_port(), filt.get_u_nom_input_port())
        a_in = filt.get_a_nom_input_port()
        if a_in is not None and ctrl.HasOutputPort("a_nom"):
            inner.Connect(ctrl.GetOutputPort("a_nom"), a_in)
        u_out = filt.get_u_safe_output_port()
        u_nom_log = filt.get_u_nom_sampled_output_port()
        layout = dict(filt.telemetry_layout)
        layout["u_nom"] = layout.pop("u_nom_sampled")  # the nominal input as sampled at ticks
        logged.append((layout, filt.get_telemetry_output_port()))
    else:
        zoh = inner.AddNamedSystem("control_hold", ZeroOrderHold(period, 4))
        inner.Connect(ctrl.get_u_nom_output_port(), zoh.get_input_port())
        u_out = u_nom_log = zoh.get_output_port()
        logged.append(({"u_nom": slice(0, 4)}, u_nom_log))
    u_mix = u_out  # what the mixer gets: u_out, delayed by whole ticks with a control delay
    if dist.delay_ticks:
        delay = inner.AddNamedSystem(
            "control_delay", DiscreteTimeDelay(period, int(dist.delay_ticks), 4)
        )
        inner.Connect(u_out, delay.get_input_port())
        u_mix = delay.get_output_port()
        logged.append(({"u_mixer": slice(0, 4)}, u_mix))
    inner.Connect(u_mix, mixer.get_thrust_moment_input_port())
    rotor_out = mixer.get_rotor_speeds_squared_output_port()
    if dist.rotor_efficiency.active():
        r = dist.rotor_efficiency
        fault = inner.AddNamedSystem("rotor_fault", RotorEfficiency(r.rotor, r.factor, r.onset))
        inner.Connect(rotor_out, fault.get_input_port(0))
        rotor_out = fault.get_output_port(0)
    inner.Connect(rotor_out, plant.get_rotor_speeds_squared_input_port())
    wrenches = []
    if dist.wind.active():
        w = dist.wind
        wind = inner.AddNamedSystem(
            "wind",
            WindDrag(
                params.drag_coefficient,
                w.mean,
                w.gust_sigma,
                w.gust_length,
                w.airspeed,
                seed=dist.seed,
            ),
        )
        seeded.append(wind)
        inner.Connect(plant.get_state_output_port(), wind.get_input_port(0))
        wrenches.append(wind.GetOutputPort("wrench"))
        logged.append(({"wind": slice(0, 3)}, wind.GetOutputPort("wind")))
    if any(dist.external_force) or any(dist.external_torque):
        wrench = np.concatenate([dist.external_force, dist.external_torque]).astype(float)
        const = inner.AddNamedSystem("external_wrench", ConstantVectorSource(wrench))
        wrenches.append(const.get_output_port())
    disturbance_in = plant.get_disturbance_input_port()
    if wrenches:
        total = inner.AddNamedSystem("wrench_sum", WrenchSum(len(wrenches)))
        for i, port in enumerate(wrenches):
            inner.Connect(port, total.get_input_port(i))
        inner.Connect(total.GetOutputPort("wrench"), plant.get_disturbance_input_port())
        disturbance_in = total.get_external_input_port()
    if dist.active() or dist.monitor:
        threshold = (
            dist.bound + dist.monitor_floor + noise_allowance(dist.sensor_noise.velocity, period)
        )
        watch = inner.AddNamedSystem(
            "disturbance_monitor",
            DisturbanceMonitor(params.mass, params.gravity, params.k_f, threshold, period),
        )
        inner.Connect(sensed, watch.get_input_port(0))
        inner.Connect(mixer.get_rotor_speeds_squared_output_port(), watch.get_input_port(1))
        for name in ("disturbance_estimate", "certificate_violated"):
            port = watch.GetOutputPort(name)
            logged.append(({name: slice(0, port.size())}, port))
    logged.append(({"state": slice(0, 18)}, plant.get_state_output_port()))
    if filt is not None:  # without the filter, u_applied is the held u_nom, logged above
        logged.append(({"u_applied": slice(0, 4)}, u_out))
    N = transfer.num_constraints
    if N > WIDE_SIGNAL:  # the minimum at every tick, every row at the wide logger's rate
        logged.append(
            ({"witness_V": slice(0, 1), "witness_min_b2": slice(1, 2)},
             monitor.get_V_min_b2_output_port())
        )  # fmt: skip
        logged.append(({"witness_b2": slice(0, N)}, monitor.get_b2_output_port()))
    else:
        logged.append(
            ({"witness_V": slice(0, 1), "witness_b2": slice(1, 1 + N)},
             monitor.get_V_b2_output_port())
        )  # fmt: skip
    telemetry = _add_telemetry(inner, logged, log_period)
    if filt is None:
        telemetry.layout["u_applied"] = telemetry.layout["u_nom"]
    inner.ExportInput(disturbance_in, "disturbance")
    if filt is not None and fleet_in is not None:
        inner.ExportInput(fleet_in, "fleet")
    inner.ExportOutput(plant.get_state_output_port(), "state")
    inner.ExportOutput(u_nom_log, "u_nom")
    inner.ExportOutput(u_out, "u_applied")
    if filt is not None:
        for port in ("status", "min_b2", "intervention", "slack"):
            inner.ExportOutput(filt.GetOutputPort(port), f"filter_{port}")

    visualizer = scene_graph = obstacles = None
    if meshcat is not None or geometry:
        scene_graph = inner.AddNamedSystem("scene_graph", SceneGraph())
        QuadrotorGeometry.AddToBuilder(inner, plant, scene_graph)
        if not scenario.is_fleet and len(scenario.obstacles) <= MAX_REGISTERED:
            obstacles = ObstacleGeometry.AddToBuilder(inner, scene_graph, scenario.obstacle_set())
        inner.ExportOutput(scene_graph.get_query_output_port(), "geometry_query")
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            inner,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(
                role=Role.kIllustration,
                publish_period=1 / 30.0,
                prefix=VEHICLE_PREFIX["filtered" if use_filter else "nominal"],
            ),
        )
    diagram = inner.Build()
    diagram.set_name(name)
    root = diagram
    if builder is not None:
        builder.AddNamedSystem(name, diagram)
        root = None
    _PLACED.add(ctrl)
    return NavigationDiagram(
        diagram,
        params,
        plan,
        transfer,
        plant,
        source,
        ctrl,
        filt,
        mixer,
        monitor,
        telemetry,
        visualizer,
        scene_graph,
        obstacles,
        root,
        scenario,
        shape=None if scenario.is_fleet else world_shape(scenario),
        seeded=tuple(seeded),
    )
