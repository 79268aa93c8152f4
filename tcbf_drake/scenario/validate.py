"""The scenario's rules, each written once: :func:`validate_scenario` checks every section's
ranges and the rules between sections (formulation and shapes, the fleet, the braking gains,
the disturbances) and expands ``models:`` into obstacles; every error a
:class:`~tcbf_drake.scenario.schema.ScenarioError` naming the field and the value."""

import dataclasses
import math
import re

import numpy as np

from tcbf_drake.messages import cut, show
from tcbf_drake.safety.braking import BrakingGains, braking_thrust_set
from tcbf_drake.safety.formulations import (
    ThrustVectorSet,
)
from tcbf_drake.safety.qp import SOLVERS
from tcbf_drake.safety.registry import formulation_names
from tcbf_drake.scenario.schema import (
    FLEET_PATTERNS,
    MAX_FLEET,
    GainsSection,
    Obstacle,
    Scenario,
    ScenarioError,
)

PLANNERS = ("rrt_star", "straight")


#: [m] Positions (bounds, start, goal, obstacle centres) and radii must lie within this of the
#: origin: beyond ~1e154 m the barriers' squared distances overflow and the filter would fall
#: back on every tick, silently (issue 28); a world of ±1000 km is far past any use.
MAX_COORDINATE_M = 1e6


def _vec3(value, field_name, bound=None, what="coordinate", unit="m"):
    """``value`` as 3 finite numbers, each within ``±bound`` (default
    :data:`MAX_COORDINATE_M`; ``what`` and ``unit`` name them in the message)."""
    bound = MAX_COORDINATE_M if bound is None else bound
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{field_name}: expected 3 numbers, got {show(value)}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{field_name}: expected 3 finite numbers, got {show(value)}")
    if np.any(np.abs(arr) > bound):
        raise ScenarioError(
            f"{field_name}: every {what} must be within ±{bound:g} {unit}, got {show(value)}"
        )
    return arr


#: Documented ranges of the scenario's numbers (validate_scenario): the filter and control
#: rate [Hz], the flight duration [s] and the planner's wall-clock cap [s], the RRT* budget.
MAX_RATE_HZ = 5000.0
MAX_DURATION_S = 3600.0
MAX_ITERATIONS = 10_000_000
#: A scenario name names its output folder: letters, digits, ``_ . -``, not starting with a dot.
NAME_PATTERN = r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}"


def _finite_in(value, name, lo, hi, *, lo_open=True, unit=""):
    """Raise unless ``value`` is a finite number in ``(lo, hi]`` (``[lo, hi]`` if not
    ``lo_open``)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ScenarioError(
            f"{name}: must be a finite number in {bracket}{lo:g}, {hi:g}]{unit}, got {show(value)}"
        )


def validate_scenario(s: Scenario) -> Scenario:
    """Check a scenario; raise :class:`ScenarioError` naming the field and the value.

    Ranges: every gain in [1e-6, 1e6]; ``planner.v_max``, ``a_max`` in [1e-3, 1e3];
    ``filter.rate`` in (0, :data:`MAX_RATE_HZ`] Hz;
    ``duration`` and ``planner.time_budget`` in (0, :data:`MAX_DURATION_S`] s;
    ``planner.max_iterations`` an integer in [1, :data:`MAX_ITERATIONS`]; margins finite and
    ≥ 0; the name a file name (:data:`NAME_PATTERN`)."""
    if not isinstance(s.name, str) or not re.fullmatch(NAME_PATTERN, s.name):
        raise ScenarioError(
            "name: must be 1-100 characters of letters, digits, '_', '.', '-' (not starting "
            f"with '.'; it names the output folder), got {show(s.name)}"
        )
    for f in dataclasses.fields(GainsSection):
        _finite_in(getattr(s.gains, f.name), f"gains.{f.name}", 1e-6, 1e6, lo_open=False)
    lo = _vec3(s.bounds.lower, "bounds.lower")
    hi = _vec3(s.bounds.upper, "bounds.upper")
    if np.any(hi <= lo):
        raise ScenarioError(f"bounds: upper {s.bounds.upper} must exceed lower {s.bounds.lower}")
    if s.is_fleet:
        _validate_fleet_section(s, lo, hi)
    start, goal = _vec3(s.start, "start"), _vec3(s.goal, "goal")
    _expand_models(s)
    for i, ob in enumerate(s.obstacles):
        _validate_obstacle(ob, f"obstacles[{i}]" + (f" ({cut(ob.name, 80)})" if ob.name else ""))
    if s.duration is not None:
        _finite_in(s.duration, "duration", 0.0, MAX_DURATION_S, unit=" s")
    if s.filter.solver not in SOLVERS:
        raise ScenarioError(
            f"filter.solver: unknown solver {s.filter.solver!r}; valid names are {sorted(SOLVERS)}"
        )
    _finite_in(s.filter.rate, "filter.rate", 0.0, MAX_RATE_HZ, unit=" Hz")
    _finite_in(s.filter.slack_penalty, "filter.slack_penalty", 0.0, 1e12)
    _finite_in(s.filter.residual_tol, "filter.residual_tol", 0.0, 1e-1)
    _finite_in(s.planner.goal_bias, "planner.goal_bias", 0.0, 1.0, lo_open=False)
    _finite_in(s.planner.range, "planner.range", 0.0, MAX_COORDINATE_M, lo_open=False, unit=" m")
    if isinstance(s.seed, bool) or not isinstance(s.seed, int) or not 0 <= s.seed < 2**63:
        raise ScenarioError(f"seed: must be an integer in [0, 2^63), got {show(s.seed)}")
    for key, value in (
        ("filter.prune_rows", s.filter.prune_rows),
        ("filter.fast_paths", s.filter.fast_paths),
        ("planner.simplify", s.planner.simplify),
    ):
        if not isinstance(value, bool):
            raise ScenarioError(f"{key}: expected true or false, got {show(value)}")
    if s.filter.formulation not in formulation_names():
        raise ScenarioError(
            f"filter.formulation: unknown formulation {s.filter.formulation!r}; valid names "
            f"are {list(formulation_names())}"
        )
    if not (np.isfinite(s.filter.epsilon) and s.filter.epsilon >= 0):
        raise ScenarioError(f"filter.epsilon: must be finite and >= 0 m/s², got {s.filter.epsilon}")
    if not (np.isfinite(s.filter.circulation) and s.filter.circulation >= 0):
        raise ScenarioError(
            f"filter.circulation: must be finite and >= 0, got {s.filter.circulation}"
        )
    for name in ("mu", "nu"):
        value = getattr(s.filter, name)
        if not (np.isfinite(value) and value > 0):
            raise ScenarioError(f"filter.{name}: must be finite and > 0, got {value}")
    if not 1.0 <= s.filter.max_tilt_deg <= 89.0:
        raise ScenarioError(
            f"filter.max_tilt_deg: must be in [1, 89] degrees, got {show(s.filter.max_tilt_deg)}"
        )
    if s.planner.algorithm not in PLANNERS:
        raise ScenarioError(
            f"planner.algorithm: unknown planner {s.planner.algorithm!r}; valid "
            f"names are {list(PLANNERS)}"
        )
    _finite_in(s.planner.time_budget, "planner.time_budget", 0.0, MAX_DURATION_S, unit=" s")
    for name in ("v_max", "a_max"):
        _finite_in(getattr(s.planner, name), f"planner.{name}", 1e-3, 1e3, lo_open=False)
    it = s.planner.max_iterations
    if isinstance(it, bool) or not isinstance(it, int) or not 1 <= it <= MAX_ITERATIONS:
        raise ScenarioError(
            f"planner.max_iterations: must be an integer in [1, {MAX_ITERATIONS}], got {show(it)}"
        )
    if not 0.0 <= s.filter.rotor_floor < 1.0:
        raise ScenarioError(f"filter.rotor_floor: must be in [0, 1), got {s.filter.rotor_floor}")
    _finite_in(s.filter.margin, "filter.margin", 0.0, 1e3, lo_open=False, unit=" m")
    _finite_in(s.planner.margin, "planner.margin", 0.0, 1e3, lo_open=False, unit=" m")
    _validate_disturbances(s)
    params = s.vehicle_params()
    if not isinstance(s.bounds.keep_inside, bool):
        raise ScenarioError(
            f"bounds.keep_inside: expected true or false, got {show(s.bounds.keep_inside)}"
        )
    if s.filter.formulation == "acceleration":  # its thrust-vector set must exist
        try:
            ThrustVectorSet(
                floor_fraction=s.filter.rotor_floor, max_tilt_deg=s.filter.max_tilt_deg
            ).polytope(params.mass, params.gravity, params.max_thrust)
        except ValueError as e:
            raise ScenarioError(f"filter.rotor_floor / filter.max_tilt_deg: {e}") from None
    elif s.filter.formulation == "braking":  # its set, and the braking ball inside it
        _validate_braking(s, params)
    rho = np.maximum(s.inflated_radii(params), s.planner_radii(params))
    inflation = params.body_radius + s.filter.margin
    for label, p in (("start", start), ("goal", goal)):
        if np.any(p < lo) or np.any(p > hi):
            raise ScenarioError(
                f"{label}: {p.tolist()} is outside the bounds [{lo.tolist()}, {hi.tolist()}]"
            )
        if p[2] < lo[2] + inflation and label == "start":
            raise ScenarioError(
                f"start: {p.tolist()} is within the inflated ground (z < {lo[2] + inflation:.3f}"
                " m: bounds.lower[2] + body radius + filter.margin)"
            )
        if s.filter.formulation == "braking" and s.bounds.keep_inside and label == "start":
            if np.any(p < lo + inflation) or np.any(p > hi - inflation):
                raise ScenarioError(
                    f"start: {p.tolist()} is within {inflation:.3f} m (body radius + "
                    "filter.margin) of a face of the bounds box, which bounds.keep_inside "
                    "makes an obstacle; move it inward or set bounds.keep_inside: false"
                )
        if len(s.centers):
            d = np.linalg.norm(s.centers - p, axis=1) - rho
            j = int(np.argmin(d))
            if d[j] <= 0:
                i = s.spheres[j]
                raise ScenarioError(
                    f"{label}: {p.tolist()} is inside inflated obstacle obstacles[{i}] "
                    f"(center {s.obstacles[i].center}, inflated radius {rho[j]:.3f} m)"
                )
        shapes = s.shape_set(inflation)
        if len(shapes):
            d = shapes.distance(p, 0.0)
            j = int(np.argmin(d))
            if d[j] <= 0:
                raise ScenarioError(
                    f"{label}: {p.tolist()} is inside inflated obstacle {shapes.labels[j]} (a "
                    f"{s.obstacles[s.shape_indices[j]].shape}, at t = 0; {-d[j]:.3f} m inside "
                    "its shell of body radius + filter.margin)"
                )
    if s.is_fleet:
        _validate_fleet_endpoints(s, params)
    if s.shape_indices and s.filter.formulation not in ("braking", "acceleration", "paper"):
        i = s.shape_indices[0]
        raise ScenarioError(
            f"obstacles[{i}]: a {'moving ' if s.obstacles[i].shape == 'sphere' else ''}"
            f"{s.obstacles[i].shape} is flown by the braking, acceleration and paper "
            f"formulations only (the rows of {s.filter.formulation!r} are written for static "
            "spheres); use filter: {formulation: braking} (the default)"
        )
    return s


def _validate_fleet_section(s: Scenario, lo, hi) -> None:
    """The fleet's own fields; then ``start``/``goal`` become vehicle 0's (a fleet scenario
    may leave them out: it is also vehicle 0's single-vehicle scenario)."""
    if s.fleet is not None and s.vehicles:
        raise ScenarioError("fleet / vehicles: give one of them, not both")
    if s.fleet is not None:
        f = s.fleet
        if f.pattern not in FLEET_PATTERNS:
            raise ScenarioError(
                f"fleet.pattern: unknown pattern {show(f.pattern)}; valid names are "
                f"{list(FLEET_PATTERNS)}"
            )
        if (
            isinstance(f.count, bool)
            or not isinstance(f.count, int)
            or not 1 <= f.count <= MAX_FLEET
        ):
            raise ScenarioError(
                f"fleet.count: must be an integer in [1, {MAX_FLEET}], got {show(f.count)}"
            )
        _finite_in(f.radius, "fleet.radius", 0.0, MAX_COORDINATE_M, unit=" m")
        _finite_in(f.spacing, "fleet.spacing", 0.0, MAX_COORDINATE_M, unit=" m")
        if len(f.center):
            _vec3(f.center, "fleet.center")
    else:
        if len(s.vehicles) > MAX_FLEET:
            raise ScenarioError(f"vehicles: at most {MAX_FLEET} vehicles, got {len(s.vehicles)}")
        for k, v in enumerate(s.vehicles):
            _vec3(v.start, f"vehicles[{k}].start")
            _vec3(v.goal, f"vehicles[{k}].goal")
            c = v.controller
            if not isinstance(c, str) or (c and not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", c)):
                raise ScenarioError(
                    f"vehicles[{k}].controller: must be a registered controller name (letters, "
                    f"digits, '_', '.', '-'; up to 64) or empty, got {show(c)}"
                )
    starts, goals = s.fleet_endpoints()
    for k in range(len(starts)):
        for label, p in (("start", starts[k]), ("goal", goals[k])):
            if np.any(p < lo) or np.any(p > hi):
                raise ScenarioError(
                    f"vehicle {k} {label}: {np.round(p, 6).tolist()} is outside the bounds "
                    f"[{lo.tolist()}, {hi.tolist()}]"
                )
    s.start, s.goal = starts[0].tolist(), goals[0].tolist()


def _validate_fleet_endpoints(s: Scenario, params) -> None:
    """Every vehicle's start and goal as a single vehicle's (obstacles, ground, box faces),
    and no two starts or goals closer than the pair separation ``2 r_B + filter.margin``."""
    if s.fleet_size > 1 and s.filter.formulation != "braking":
        raise ScenarioError(
            f"filter.formulation: a fleet is flown by the braking formulation only (its pair "
            f"rows keep the vehicles apart), got {s.filter.formulation!r}"
        )
    if s.fleet_size > 1 and s.filter.braking.backup_horizon:
        raise ScenarioError(
            "filter.braking.backup_horizon: the backup check covers a single vehicle among static "
            "obstacles, not a fleet (the other vehicles move: braking to rest is no refuge from "
            f"them; measured, it cost a pair collision); set it to 0, got "
            f"{s.filter.braking.backup_horizon}"
        )
    starts, goals = s.fleet_endpoints()
    for k in range(1, len(starts)):
        try:
            validate_scenario(dataclasses.replace(
                s, fleet=None, vehicles=[], start=starts[k].tolist(), goal=goals[k].tolist()
            ))  # fmt: skip
        except ScenarioError as e:
            raise ScenarioError(f"vehicle {k}: {e}") from None
    sep = 2.0 * params.body_radius + s.filter.margin
    for label, P in (("start", starts), ("goal", goals)):
        if len(P) < 2:
            continue
        d = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
        d[np.diag_indices(len(P))] = np.inf
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[i, j] < sep:
            raise ScenarioError(
                f"vehicles {min(i, j)} and {max(i, j)}: their {label}s are {d[i, j]:.3f} m "
                f"apart, closer than the pair separation {sep:.3f} m (2 body radii + "
                "filter.margin); spread them out"
            )


#: The fields each shape reads (the others must keep their defaults: a typo is an error).
SHAPE_FIELDS = {
    "sphere": ("center", "radius"),
    "box": ("center", "size", "rpy_deg"),
    "cylinder": ("center", "radius", "length", "rpy_deg"),
    "capsule": ("center", "radius", "length", "rpy_deg"),
    "ellipsoid": ("center", "radii", "rpy_deg"),
    "halfspace": ("point", "normal"),
    "mesh": ("center", "file", "scale", "rpy_deg"),
}
#: Most path points a moving obstacle may have.
MAX_PATH_POINTS = 1000


#: Most model files a scenario may name.
MAX_MODELS = 100


def _expand_models(s: Scenario) -> None:
    """Append the collision geometries of ``s.models`` to ``s.obstacles`` (named after the
    file's geometries) and empty ``s.models``; a bad entry raises :class:`ScenarioError`."""
    from tcbf_drake.model_obstacles import ModelObstacleError, obstacles_from_model

    if not isinstance(s.models, list) or len(s.models) > MAX_MODELS:
        raise ScenarioError(f"models: expected a list of at most {MAX_MODELS} model files")
    added = []
    for k, m in enumerate(s.models):
        label = f"models[{k}]"
        if not isinstance(m.file, str) or not m.file:
            raise ScenarioError(f"{label}.file: expected a model file, got {show(m.file)}")
        translation = _vec3(m.translation, f"{label}.translation")
        rpy = _vec3(m.rpy_deg, f"{label}.rpy_deg", 1e4, "angle", "deg")
        try:
            entries = obstacles_from_model(m.file, translation, rpy, label)
        except ModelObstacleError as e:
            raise ScenarioError(str(e)) from None
        for name, entry in entries:
            added.append(Obstacle(**{k2: (list(v) if isinstance(v, tuple) else v)
                                     for k2, v in entry.items()}, name=name))  # fmt: skip
    s.obstacles = list(s.obstacles) + added
    s.models = []


def _validate_obstacle(ob, label: str) -> None:
    """One obstacle entry (:class:`Obstacle`): its shape, the fields it uses and only those,
    sizes in ``(0, MAX_COORDINATE_M]``, positions in range, a unit normal, the motion."""
    from tcbf_drake.core.shapes import registered_shapes, shape_from_spec

    fields = dict(SHAPE_FIELDS)
    fields.update({name: shape.fields for name, shape in registered_shapes().items()})
    if not isinstance(ob.shape, str) or ob.shape not in fields:
        raise ScenarioError(f"{label}.shape: expected one of {list(fields)}, got {show(ob.shape)}")
    defaults = Obstacle()
    used = fields[ob.shape]
    for f in ("center", "radius", "size", "length", "radii", "rpy_deg", "point", "normal",
              "file", "scale"):  # fmt: skip
        if f not in used and getattr(ob, f) != getattr(defaults, f):
            raise ScenarioError(
                f"{label}.{f}: a {ob.shape} has no {f!r} (its fields: {', '.join(used)})"
            )
    if not (ob.path is not None and "center" in used):
        _vec3(ob.point if ob.shape == "halfspace" else ob.center,
              f"{label}.{'point' if ob.shape == 'halfspace' else 'center'}")  # fmt: skip
    elif ob.center:
        raise ScenarioError(f"{label}: give either center or path, not both")
    for f in ("radius", "length"):
        if f in used and not (
            isinstance(getattr(ob, f), int | float)
            and np.isfinite(getattr(ob, f))
            and 0 < getattr(ob, f) <= MAX_COORDINATE_M
        ):
            raise ScenarioError(
                f"{label}.{f}: must be in (0, {MAX_COORDINATE_M:g}] m, got {show(getattr(ob, f))}"
            )
    for f in ("size", "radii"):
        if f in used:
            arr = _vec3(getattr(ob, f), f"{label}.{f}")
            if np.any(arr <= 0):
                raise ScenarioError(f"{label}.{f}: every entry must be > 0 m, got {getattr(ob, f)}")
    if "rpy_deg" in used:
        _vec3(ob.rpy_deg, f"{label}.rpy_deg")
    vel = _vec3(ob.velocity, f"{label}.velocity", 1e3, "entry", "m/s")
    if ob.path is not None:
        if any(vel):
            raise ScenarioError(f"{label}: give either velocity or path, not both")
        times = ob.path.times
        if not (2 <= len(times) <= MAX_PATH_POINTS) or len(ob.path.positions) != len(times):
            raise ScenarioError(
                f"{label}.path: expected 2 to {MAX_PATH_POINTS} times and as many positions, "
                f"got {len(times)} times and {len(ob.path.positions)} positions"
            )
        for k, t in enumerate(times):
            _finite_in(t, f"{label}.path.times[{k}]", -MAX_DURATION_S, MAX_DURATION_S,
                       lo_open=False, unit=" s")  # fmt: skip
            _vec3(ob.path.positions[k], f"{label}.path.positions[{k}]")
        if not all(b > a for a, b in zip(times, times[1:], strict=False)):
            raise ScenarioError(f"{label}.path.times: must increase, got {times}")
    try:
        shape_from_spec(ob, label)
    except ValueError as e:
        raise ScenarioError(str(e)) from None


def _validate_braking(s: Scenario, params) -> None:
    """The ``filter.braking`` gains, and ``a_brake + epsilon + disturbances.bound`` inside the
    ball the thrust-vector set contains (every row feasible on its own)."""
    g = s.filter.braking
    for f in dataclasses.fields(BrakingGains):
        value = getattr(g, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"filter.braking.{f.name}: expected a number, got {show(value)}")
    try:
        g.validate()
    except ValueError as e:
        raise ScenarioError(f"filter.braking: {e}") from None
    # fmt: off
    for name, hi in (("a_brake", 100.0), ("k_brake", 1e3), ("epsilon", 100.0), ("k_R", 1e6),
                     ("k_Omega", 1e4), ("t_in", 10.0), ("t_out", 10.0), ("intent_horizon", 1.0),
                     ("rate_envelope", 1e3), ("k_envelope", 1e4), ("circulation", 1e3),
                     ("speed_smoothing", 10.0), ("reaction_time", 1.0),
                     ("pair_slide_speed", 100.0), ("pair_release_speed", 100.0),
                     ("fleet_speed_limit", 1e3), ("backup_horizon", 30.0), ("backup_gain", 100.0),
                     ("backup_brake", 100.0), ("escalation_time", 100.0),
                     ("escalation_speed", 10.0), ("escalation_slide", 10.0)):
        # fmt: on
        _finite_in(getattr(g, name), f"filter.braking.{name}", 0.0, hi, lo_open=False)
    if not 0.0 < g.thrust_floor < 1.0:
        raise ScenarioError(f"filter.braking.thrust_floor: must be in (0, 1), got {g.thrust_floor}")
    _finite_in(g.thrust_ceiling, "filter.braking.thrust_ceiling", 1.0, 1e3, lo_open=True)
    try:
        tvs = braking_thrust_set(params, g, s.filter.rotor_floor, s.filter.max_tilt_deg)
        _, h_set, _ = tvs.polytope(params.mass, params.gravity, params.max_thrust)
    except ValueError as e:
        raise ScenarioError(
            f"filter.braking.thrust_floor / thrust_ceiling / filter.max_tilt_deg: {e}"
        ) from None
    radius = float(np.min(h_set))
    need = g.a_brake + g.epsilon + s.disturbances.bound
    if need > radius:
        raise ScenarioError(
            f"filter.braking: a_brake + epsilon + disturbances.bound = {need:.3g} m/s² must fit "
            f"in the ball of radius {radius:.3g} m/s² that the thrust-vector set contains "
            "(filter.max_tilt_deg, filter.braking.thrust_floor); lower them"
        )


def _validate_disturbances(s: Scenario) -> None:
    """Ranges of the ``disturbances:`` section (raise naming the field)."""
    d = s.disturbances
    name = "disturbances"
    if isinstance(d.seed, bool) or not isinstance(d.seed, int) or not 0 <= d.seed < 2**63:
        raise ScenarioError(f"{name}.seed: must be an integer >= 0, got {show(d.seed)}")
    for key, limit, unit in (("external_force", 1e3, "N"), ("external_torque", 1e2, "N m")):
        v = _vec3(getattr(d, key), f"{name}.{key}")
        if np.any(np.abs(v) > limit):
            raise ScenarioError(
                f"{name}.{key}: each entry must be in [-{limit:g}, {limit:g}] {unit}"
            )
    mean = _vec3(d.wind.mean, f"{name}.wind.mean")
    if np.linalg.norm(mean) > 50.0:
        raise ScenarioError(f"{name}.wind.mean: at most 50 m/s, got {np.linalg.norm(mean):.3g}")
    _finite_in(d.wind.gust_sigma, f"{name}.wind.gust_sigma", 0.0, 30.0, lo_open=False, unit=" m/s")
    _finite_in(d.wind.gust_length, f"{name}.wind.gust_length", 0.1, 1e4, lo_open=False, unit=" m")
    _finite_in(d.wind.airspeed, f"{name}.wind.airspeed", 0.01, 100.0, lo_open=False, unit=" m/s")
    r = d.rotor_efficiency
    if isinstance(r.rotor, bool) or not isinstance(r.rotor, int) or not 1 <= r.rotor <= 4:
        raise ScenarioError(
            f"{name}.rotor_efficiency.rotor: must be 1, 2, 3 or 4, got {show(r.rotor)}"
        )
    _finite_in(r.factor, f"{name}.rotor_efficiency.factor", 0.0, 1.0, lo_open=False)
    _finite_in(
        r.onset, f"{name}.rotor_efficiency.onset", 0.0, MAX_DURATION_S, lo_open=False, unit=" s"
    )
    n = d.sensor_noise
    for key, hi, unit in (
        ("position", 10.0, " m"),
        ("velocity", 10.0, " m/s"),
        ("attitude_deg", 90.0, " deg"),
        ("rates", 100.0, " rad/s"),
    ):
        _finite_in(getattr(n, key), f"{name}.sensor_noise.{key}", 0.0, hi, lo_open=False, unit=unit)
    k = d.delay_ticks
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= 100:
        raise ScenarioError(f"{name}.delay_ticks: must be an integer in [0, 100], got {show(k)}")
    _finite_in(d.bound, f"{name}.bound", 0.0, 100.0, lo_open=False, unit=" m/s²")
    _finite_in(d.monitor_floor, f"{name}.monitor_floor", 0.0, 100.0, lo_open=False, unit=" m/s²")
    if d.bound > 0 and s.filter.formulation not in ("acceleration", "braking"):
        raise ScenarioError(
            f"{name}.bound: only the acceleration and braking formulations take a disturbance "
            f"bound (they tighten their rows by ε + bound); got formulation "
            f"{s.filter.formulation!r}"
        )
