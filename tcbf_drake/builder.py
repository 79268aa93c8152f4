"""``MakeNavigationDiagram``: the whole navigation diagram from a scenario (Sec. 4).

planner output → ``MinimumSnapSource`` → nominal controller (swappable) → ``TcbfFilter`` in
the scenario's formulation (``filter.formulation``: ``acceleration`` or ``paper``; the
controller's optional ``a_nom`` output feeds the acceleration formulation)
(or a ``ZeroOrderHold`` at the same rate when the filter is off) → ``RotorMixer`` →
``QuadrotorPlant``; a ``WitnessMapBlock`` monitors ``b2`` in both cases; ``SceneGraph`` and
``MeshcatVisualizer`` are optional; every subsystem is named and signals are logged with
Drake's ``VectorLogSink``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role, SceneGraph
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink, ZeroOrderHold
from pydrake.trajectories import PiecewisePolynomial

from tcbf_drake.core.backstep import BackstepBarrier, BackstepGains
from tcbf_drake.core.instances import paper_instance
from tcbf_drake.core.reduced_order import SphereAccelerationRows
from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.nominal.lqr import LqrController
from tcbf_drake.nominal.minsnap import minimum_snap
from tcbf_drake.nominal.planner import plan_rrt_star
from tcbf_drake.nominal.reference import check_controller_contract
from tcbf_drake.nominal.se3 import SE3Controller
from tcbf_drake.nominal.source import MinimumSnapSource
from tcbf_drake.quadrotor.params import QuadrotorParams
from tcbf_drake.quadrotor.plant import QuadrotorGeometry, QuadrotorPlant, RotorMixer
from tcbf_drake.safety.filter import TcbfFilter, rotor_polytope
from tcbf_drake.safety.formulations import (
    FORMULATIONS,
    AccelerationFormulation,
    BackstepFormulation,
    PaperFormulation,
    ThrustVectorSet,
)
from tcbf_drake.safety.witness_block import WitnessMapBlock
from tcbf_drake.scenario import Scenario
from tcbf_drake.viz import VEHICLE_PREFIX

#: Registered nominal controllers: name -> factory(params, scenario) -> LeafSystem.
CONTROLLERS: dict[str, Callable] = {
    "se3": lambda params, scenario: SE3Controller(params, scenario.gains.se3()),
    "lqr": lambda params, scenario: LqrController(params),
}


def register_controller(name: str, factory: Callable) -> None:
    """Register a nominal controller factory ``factory(params, scenario)`` under ``name``."""
    CONTROLLERS[name] = factory


@dataclass
class NominalPlan:
    """RRT* waypoints (K, 3) and the minimum-snap trajectory through them."""

    waypoints: np.ndarray
    trajectory: PiecewisePolynomial


def plan_nominal(
    scenario: Scenario, params: QuadrotorParams | None = None, seed: int | None = None
) -> NominalPlan:
    """RRT* (seeded; memoized) then minimum snap, as in Sec. 4.3 (or the straight segment when
    ``scenario.planner.algorithm == "straight"``)."""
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
    )
    return NominalPlan(waypoints, minimum_snap(waypoints, config=scenario.planner.minsnap()))


def make_transfer(scenario: Scenario, params: QuadrotorParams) -> TransferredBarrier:
    """The paper's instance for the scenario's obstacles (inflated radii ρ_i)."""
    return paper_instance(
        params, scenario.centers, scenario.inflated_radii(params), scenario.gains.transfer()
    )


def make_formulation(scenario: Scenario, params: QuadrotorParams, transfer: TransferredBarrier):
    """The filter's formulation named by ``scenario.filter.formulation`` (see
    :mod:`tcbf_drake.safety.formulations`), on the obstacles of ``transfer``."""
    sec = scenario.filter
    if sec.formulation == "paper":
        G, h, vertices = rotor_polytope(params, sec.rotor_floor)
        return PaperFormulation(transfer, G, h, vertices)
    if sec.formulation == "acceleration":
        rows = SphereAccelerationRows(
            transfer.sigma1, transfer.barrier, transfer.witness, sec.epsilon
        )
        thrust_set = ThrustVectorSet(floor_fraction=sec.rotor_floor, max_tilt_deg=sec.max_tilt_deg)
        return AccelerationFormulation(
            rows, params, thrust_set, k_R=scenario.gains.k_R, circulation=sec.circulation
        )
    if sec.formulation == "backstep":
        G, h, vertices = rotor_polytope(params, sec.rotor_floor)
        k2 = scenario.gains.k_b2
        barrier = BackstepBarrier(
            transfer.barrier.centers,
            transfer.barrier.radii,
            scenario.gains.k_b1,
            k2,
            params.mass,
            params.gravity,
            params.J,
            BackstepGains(mu=sec.mu, nu=sec.nu, gamma=k2),
        )
        return BackstepFormulation(
            barrier,
            params,
            G,
            h,
            vertices,
            period=1.0 / sec.rate,
            circulation=sec.circulation,
            k_R=scenario.gains.k_R,
        )
    raise ValueError(
        f"unknown formulation {sec.formulation!r}; valid names are {list(FORMULATIONS)}"
    )


@dataclass
class NavigationDiagram:
    """The built diagram and handles to its named parts and loggers."""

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
    loggers: dict[str, VectorLogSink] = field(default_factory=dict)
    visualizer: MeshcatVisualizer | None = None
    scene_graph: SceneGraph | None = None

    def initial_state(self) -> np.ndarray:
        """Hover at the start at the reference's initial yaw."""
        from tcbf_drake.quadrotor.state import QuadrotorState

        r0 = self.source.evaluate(self.plan.trajectory.start_time())
        return QuadrotorState.hover(self.plan.waypoints[0], yaw=r0[15])


def MakeNavigationDiagram(
    scenario: Scenario,
    *,
    controller: str | object = "se3",
    use_filter: bool = True,
    meshcat=None,
    plan: NominalPlan | None = None,
    log_period: float | None = None,
) -> NavigationDiagram:
    """Build the navigation diagram of Sec. 4 for ``scenario``.

    Args:
        scenario: a validated :class:`Scenario`.
        controller: a registered name (``"se3"``, ``"lqr"``, ...) or a system meeting the
            nominal-controller contract (:mod:`tcbf_drake.nominal.reference`).
        use_filter: insert the ``TcbfFilter``; otherwise a ``ZeroOrderHold`` at the same rate.
        meshcat: a ``pydrake.geometry.Meshcat`` to visualize in (adds ``SceneGraph``).
        plan: reuse a nominal plan (so nominal and filtered flights share one trajectory).
        log_period: logging period [s] (default: the control period).
    """
    params = scenario.vehicle_params()
    plan = plan or plan_nominal(scenario, params)
    transfer = make_transfer(scenario, params)
    period = 1.0 / scenario.filter.rate
    log_period = log_period or period
    if isinstance(controller, str):
        if controller not in CONTROLLERS:
            raise ValueError(
                f"unknown controller {controller!r}; valid names are {sorted(CONTROLLERS)}"
            )
        ctrl = CONTROLLERS[controller](params, scenario)
    else:
        ctrl = controller
    check_controller_contract(ctrl)

    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("quadrotor", QuadrotorPlant(params))
    source = builder.AddNamedSystem("minimum_snap_source", MinimumSnapSource(plan.trajectory))
    builder.AddNamedSystem("nominal_controller", ctrl)
    mixer = builder.AddNamedSystem("rotor_mixer", RotorMixer(params))
    monitor = builder.AddNamedSystem("witness_map", WitnessMapBlock(transfer))
    builder.Connect(plant.get_state_output_port(), ctrl.get_state_input_port())
    builder.Connect(source.get_reference_output_port(), ctrl.get_reference_input_port())
    builder.Connect(plant.get_state_output_port(), monitor.get_state_input_port())
    loggers = {}
    filt = None
    if use_filter:
        formulation = make_formulation(scenario, params, transfer)
        filt = builder.AddNamedSystem(
            "tcbf_filter", TcbfFilter(formulation, config=scenario.filter.config())
        )
        builder.Connect(plant.get_state_output_port(), filt.get_state_input_port())
        builder.Connect(ctrl.get_u_nom_output_port(), filt.get_u_nom_input_port())
        a_in = filt.get_a_nom_input_port()
        if a_in is not None and ctrl.HasOutputPort("a_nom"):
            builder.Connect(ctrl.GetOutputPort("a_nom"), a_in)
        u_out = filt.get_u_safe_output_port()
        u_nom_log = filt.get_u_nom_sampled_output_port()
        for name in (
            "status",
            "slack",
            "min_b2",
            "active_rows",
            "intervention",
            "b2",
            "qp_solution",
            "realisation_error",
        ):
            loggers[name] = LogVectorOutput(filt.GetOutputPort(name), builder, log_period)
    else:
        zoh = builder.AddNamedSystem("control_hold", ZeroOrderHold(period, 4))
        builder.Connect(ctrl.get_u_nom_output_port(), zoh.get_input_port())
        u_out = u_nom_log = zoh.get_output_port()
    builder.Connect(u_out, mixer.get_thrust_moment_input_port())
    builder.Connect(
        mixer.get_rotor_speeds_squared_output_port(), plant.get_rotor_speeds_squared_input_port()
    )
    loggers["state"] = LogVectorOutput(plant.get_state_output_port(), builder, log_period)
    loggers["u_nom"] = LogVectorOutput(u_nom_log, builder, log_period)  # as sampled at ticks
    loggers["u_applied"] = LogVectorOutput(u_out, builder, log_period)
    loggers["saturated"] = LogVectorOutput(mixer.get_saturated_output_port(), builder, log_period)
    for name, sink in loggers.items():
        sink.set_name(f"log_{name}")

    visualizer = scene_graph = None
    if meshcat is not None:
        scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
        QuadrotorGeometry.AddToBuilder(builder, plant, scene_graph)
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(
                role=Role.kIllustration,
                publish_period=1 / 30.0,
                prefix=VEHICLE_PREFIX["filtered" if use_filter else "nominal"],
            ),
        )
    diagram = builder.Build()
    diagram.set_name("navigation")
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
        loggers,
        visualizer,
        scene_graph,
    )
