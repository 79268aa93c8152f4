"""The shipped formulations built from a scenario, and their registration.

Each factory takes ``(scenario, params, transfer)`` and returns the filter's formulation
(:mod:`tcbf_drake.safety.registry` maps the names to them; importing this module registers the
shipped four): ``paper`` (:func:`make_transfer` with the floor as :func:`floor_sphere`, over
the rotor box), ``acceleration`` (the reduced-order rows of the same spheres and the other
shapes' signed distances), ``backstep`` (the backstepped spheres, the floor's thrust row, the
attitude envelope) and ``braking`` (:func:`make_braking`: the braking-distance rows of every
obstacle, the floor and the box's faces, a fleet's pair rows). :func:`make_formulation` asks
the registry for ``scenario.filter.formulation``.
"""

from __future__ import annotations

import numpy as np

from tcbf_drake.core.backstep import BackstepBarrier, BackstepGains
from tcbf_drake.core.braking import BrakingBarrier, ReciprocalPairs, bounds_half_spaces
from tcbf_drake.core.instances import paper_instance
from tcbf_drake.core.reduced_order import ShapeAccelerationRows, SphereAccelerationRows
from tcbf_drake.core.transfer import TransferredBarrier
from tcbf_drake.quadrotor.params import QuadrotorParams
from tcbf_drake.quadrotor.plant import rotor_polytope
from tcbf_drake.safety.braking import BrakingFormulation, braking_thrust_set
from tcbf_drake.safety.formulations import (
    AccelerationFormulation,
    BackstepFormulation,
    PaperFormulation,
    ThrustVectorSet,
)
from tcbf_drake.safety.registry import formulation_factory, register_formulation
from tcbf_drake.scenario import Scenario

#: [m] Radius of the sphere that stands for the floor in the sphere-only formulations
#: (``paper``, ``acceleration``, ``backstep``): tangent to the inflated floor below the centre
#: of the bounds box, so within a horizontal distance L of that point it lies at most
#: ``L²/(2R)`` below the plane (2.5 mm at 7 m). The ``braking`` formulation has the exact plane.
FLOOR_SPHERE_RADIUS = 1e4


def floor_sphere(scenario: Scenario, params: QuadrotorParams):
    """``(centre (3,), radius)`` of the ground as a sphere (:data:`FLOOR_SPHERE_RADIUS`) whose
    top is ``bounds.lower[2]`` below the centre of the bounds box; it is inflated by
    ``r_B + filter.margin`` like every obstacle."""
    lo = np.asarray(scenario.bounds.lower, dtype=float)
    hi = np.asarray(scenario.bounds.upper, dtype=float)
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] - FLOOR_SPHERE_RADIUS])
    return centre, FLOOR_SPHERE_RADIUS


def make_transfer(
    scenario: Scenario, params: QuadrotorParams, *, floor: bool = False
) -> TransferredBarrier:
    """The paper's instance for the scenario's obstacles (inflated radii ρ_i); with ``floor``
    the ground is its last obstacle, as the sphere :func:`floor_sphere` (what the ``paper`` and
    ``acceleration`` formulations enforce; the witness block and the metrics' ``b2`` are the
    paper's, on the scenario's obstacles)."""
    centers = scenario.centers.reshape(-1, 3)
    radii = scenario.inflated_radii(params)
    if floor:
        c, r = floor_sphere(scenario, params)
        centers = np.vstack([centers, c])
        radii = np.append(radii, r + params.body_radius + scenario.filter.margin)
    return paper_instance(params, centers, radii, scenario.gains.transfer())


def make_braking(scenario: Scenario, params: QuadrotorParams):
    """The ``braking`` formulation (:mod:`tcbf_drake.safety.braking`) on the scenario's
    inflated spheres, the floor and (with ``bounds.keep_inside``) the other faces of the box,
    and its other shapes, static or moving (:meth:`~tcbf_drake.scenario.Scenario.shape_set`),
    each inflated by the body radius and ``filter.margin`` (with ``filter.braking.
    broad_phase_rows`` rows or more, the broad phase on: :mod:`tcbf_drake.core.broad_phase`);
    its ``ε`` is
    ``filter.braking.epsilon + disturbances.bound``."""
    sec, g = scenario.filter, scenario.filter.braking
    inflation = params.body_radius + sec.margin
    normals, offsets = bounds_half_spaces(
        scenario.bounds.lower, scenario.bounds.upper, inflation, scenario.bounds.keep_inside
    )
    thrust_set = braking_thrust_set(params, g, sec.rotor_floor, sec.max_tilt_deg)
    shapes = scenario.shape_set(inflation)
    rows = len(scenario.centers) + len(offsets) + len(shapes)
    reach_accel = 0.0  # the broad phase's a_r: the thrust-vector set's largest ‖a‖, 1% over
    if g.broad_phase_rows and rows >= g.broad_phase_rows:
        vertices = thrust_set.polytope(params.mass, params.gravity, params.max_thrust)[2]
        reach_accel = 1.01 * float(np.max(np.linalg.norm(vertices, axis=1)))
    barrier = BrakingBarrier(
        scenario.centers.reshape(-1, 3),
        scenario.inflated_radii(params),
        normals,
        offsets,
        a_brake=g.a_brake,
        k=g.k_brake,
        epsilon=g.epsilon + scenario.disturbances.bound,
        sigma=g.speed_smoothing,
        reaction=g.reaction_time,
        shapes=shapes,
        reach_accel=reach_accel,
    )
    pairs, index = None, 0
    if scenario.fleet_size > 1:  # the other vehicles: one pair row each (tcbf_drake.fleet)
        pairs = ReciprocalPairs(
            scenario.fleet_size - 1,
            2.0 * params.body_radius + sec.margin,
            a_brake=g.a_brake,
            k=g.k_brake,
            epsilon=g.epsilon + scenario.disturbances.bound,
            sigma=g.speed_smoothing,
            reaction=g.reaction_time,
        )
        index = fleet_index(scenario)
    return BrakingFormulation(
        barrier,
        params,
        period=1.0 / sec.rate,
        gains=g,
        thrust_set=thrust_set,
        pairs=pairs,
        fleet_index=index,
    )


def fleet_index(scenario: Scenario) -> int:
    """The place of ``scenario`` (a :meth:`~tcbf_drake.scenario.Scenario.vehicle_scenario`) in
    its fleet: the vehicle whose start it has."""
    starts, _ = scenario.fleet_endpoints()
    d = np.linalg.norm(starts - np.asarray(scenario.start, dtype=float), axis=1)
    return int(np.argmin(d))


def make_formulation(scenario: Scenario, params: QuadrotorParams, transfer: TransferredBarrier):
    """The filter's formulation named by ``scenario.filter.formulation``: the factory
    registered under that name (:mod:`tcbf_drake.safety.registry`), called as
    ``factory(scenario, params, transfer)``. The shipped ones, registered below, put the
    obstacles of ``transfer`` and the floor in their rows (``paper``, ``acceleration``: the
    floor as :func:`floor_sphere`; ``braking``: the exact half-space, and the box's other faces
    with ``bounds.keep_inside``; ``backstep``: the floor as a thrust row,
    :class:`~tcbf_drake.safety.formulations.BackstepFormulation`).

    Raises:
        ValueError: the name is not registered.
    """
    return formulation_factory(scenario.filter.formulation)(scenario, params, transfer)


def _spheres_only(scenario: Scenario, name: str) -> None:
    """Raise ``ValueError`` when ``scenario`` holds obstacles the ``name`` formulation has no
    rows for (anything but static spheres): never fly past them silently."""
    if scenario.shape_indices:
        i = scenario.shape_indices[0]
        raise ValueError(
            f"the {name!r} formulation has rows for static spheres only; obstacles[{i}] is a "
            f"{scenario.obstacles[i].shape} (moving or not): use the braking formulation"
        )


def _make_paper(scenario: Scenario, params: QuadrotorParams, transfer: TransferredBarrier):
    """``paper``: the paper's QP on ``(f, M)`` over the rotor box, the floor as a sphere, and
    the other shapes' rows from their signed distance (:meth:`~tcbf_drake.core.instances.
    PaperTransferredBarrier.shape_qp_rows`), inflated by the body radius and
    ``filter.margin``."""
    G, h, vertices = rotor_polytope(params, scenario.filter.rotor_floor)
    shapes = None
    if scenario.shape_indices:
        shapes = scenario.shape_set(params.body_radius + scenario.filter.margin)
    transfer = make_transfer(scenario, params, floor=True)
    return PaperFormulation(transfer, G, h, vertices, shapes=shapes)


def _make_acceleration(scenario: Scenario, params: QuadrotorParams, transfer: TransferredBarrier):
    """``acceleration``: the reduced-order rows on ``a``, the floor as a sphere, and the other
    shapes' rows from their signed distance (:class:`~tcbf_drake.core.reduced_order.
    ShapeAccelerationRows`), inflated by the body radius and ``filter.margin``."""
    sec = scenario.filter
    transfer = make_transfer(scenario, params, floor=True)
    rows = SphereAccelerationRows(
        transfer.sigma1,
        transfer.barrier,
        transfer.witness,
        sec.epsilon + scenario.disturbances.bound,  # the declared disturbance tightens too
    )
    if scenario.shape_indices:
        rows = ShapeAccelerationRows(rows, scenario.shape_set(params.body_radius + sec.margin))
    thrust_set = ThrustVectorSet(floor_fraction=sec.rotor_floor, max_tilt_deg=sec.max_tilt_deg)
    return AccelerationFormulation(
        rows, params, thrust_set, k_R=scenario.gains.k_R, circulation=sec.circulation
    )


def _make_backstep(scenario: Scenario, params: QuadrotorParams, transfer: TransferredBarrier):
    """``backstep``: the backstepped spheres, the floor's thrust row and the attitude envelope
    (``filter.braking``'s ``tilt_envelope_deg``, ``rate_envelope``, ``k_envelope``) over the
    rotor box."""
    _spheres_only(scenario, "backstep")
    sec = scenario.filter
    G, h, vertices = rotor_polytope(params, sec.rotor_floor)
    k2 = scenario.gains.k_b2
    # the scenario's spheres in the backstepped layers; the floor as its own row on the
    # thrust (BackstepFormulation: as a sphere of radius FLOOR_SPHERE_RADIUS it gave
    # hundreds of QP failures, and backstepped it pinned the rates on the floor; README)
    barrier = BackstepBarrier(
        scenario.centers.reshape(-1, 3),
        scenario.inflated_radii(params),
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
        floor=(
            float(scenario.bounds.lower[2]) + params.body_radius + sec.margin,
            scenario.gains.k_b1,
            k2,
        ),
        envelope=(sec.braking.tilt_envelope_deg, sec.braking.rate_envelope, sec.braking.k_envelope),
    )


for _name, _factory in (
    ("paper", _make_paper),
    ("acceleration", _make_acceleration),
    ("backstep", _make_backstep),
    ("braking", lambda scenario, params, transfer: make_braking(scenario, params)),
):
    register_formulation(_name, _factory, replace=True)  # replace: a re-import (importlib)
