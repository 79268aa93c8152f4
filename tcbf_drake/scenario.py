"""Scenario files: typed YAML loaded with ``pydrake.common.yaml.yaml_load_typed``.

Schema (metres, world frame, z up)::

    name: forest_demo
    bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
    start: [1.0, 5.0, 2.0]
    goal: [9.0, 5.0, 2.0]
    obstacles:
      - {center: [5.0, 5.0, 2.0], radius: 1.0}     # a sphere, its physical radius
      # other convex shapes (braking, acceleration, paper; Obstacle below):
      - {shape: box, center: [3, 2, 1.5], size: [0.4, 3.0, 3.0], rpy_deg: [0, 0, 30]}
      - {shape: cylinder, center: [6, 4, 1.5], radius: 0.3, length: 3.0}   # axis: local z
      - {shape: halfspace, point: [0, 0, 3.5], normal: [0, 0, -1]}         # a ceiling
      - {center: [5, 0, 2], radius: 0.3, velocity: [0, 1, 0]}              # moving
    duration: 20.0     # optional [s]; default: trajectory end + 3 s
    seed: 0            # optional planner seed
    # optional sections overriding defaults:
    vehicle: {file: package://tcbf_drake/vehicles/hummingbird.yaml, mass: 0.5, ...}
    gains: {Kp: 4.0, Kv: 4.0, Q: 1.0, k_b1: 1.5, k_b2: 3.0, eta: 0.5, s0: 1.0,
            k_p: 8.0, k_v: 4.0, k_R: 300.0, k_Omega: 35.0}
    filter: {rate: 500.0, solver: clarabel, margin: 0.1, slack_penalty: 1.0e6,
             formulation: acceleration, epsilon: 0.1, max_tilt_deg: 45.0,
             circulation: 0.5}
    planner: {algorithm: rrt_star, time_budget: 30.0, max_iterations: 3000, margin: 0.3,
              v_max: 1.5, a_max: 2.0}

Every error is a :class:`ScenarioError` (a ``ValueError``) naming the field and the value.
"""

import dataclasses
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.common.yaml import yaml_load, yaml_load_typed

from tcbf_drake.core.backstep import BackstepGains
from tcbf_drake.core.instances import TransferGains
from tcbf_drake.messages import cut, show  # noqa: F401 (re-exported)
from tcbf_drake.nominal.minsnap import MinimumSnapConfig
from tcbf_drake.nominal.planner import PlannerConfig
from tcbf_drake.nominal.se3 import SE3Gains
from tcbf_drake.quadrotor.params import (
    QuadrotorParams,
    VehicleParameterError,
    load_vehicle,
    params_from_dict,
)
from tcbf_drake.resources import fleets_dir, resolve_uri, scenarios_dir
from tcbf_drake.safety.braking import BrakingGains, braking_thrust_set
from tcbf_drake.safety.filter import ROTOR_FLOOR_FRACTION, SOLVERS, FilterConfig
from tcbf_drake.safety.formulations import (
    DEFAULT_CIRCULATION,
    DEFAULT_EPSILON,
    DEFAULT_FORMULATION,
    ThrustVectorSet,
)
from tcbf_drake.safety.registry import formulation_names
from tcbf_drake.yamlcheck import UnsafeYamlError, check_yaml_file


class ScenarioError(ValueError):
    """A scenario file is malformed or describes an impossible flight."""


@dataclass
class Bounds:
    """``lower``, ``upper`` [m]: the world box (``lower[2]`` is the ground, an obstacle of the
    ``braking``, ``acceleration`` and ``paper`` formulations); ``keep_inside`` (default true):
    the ``braking`` formulation keeps the other five faces too (the vehicle stays inside the
    world the scenario declares; leaving it makes a flight unsafe); ``false`` keeps only the
    ground."""

    lower: list[float] = field(default_factory=list)
    upper: list[float] = field(default_factory=list)
    keep_inside: bool = True


@dataclass
class PathSection:
    """A moving obstacle's piecewise-linear path: ``times`` [s] (increasing, at least 2) and
    ``positions`` [m] (one centre per time); held at the ends."""

    times: list[float] = field(default_factory=list)
    positions: list[list[float]] = field(default_factory=list)


@dataclass
class Obstacle:
    """One obstacle (:mod:`tcbf_drake.core.shapes`), physical sizes [m] (the filter inflates
    them by the body radius and ``filter.margin``, the planner by the body radius and
    ``planner.margin``).

    ``shape``: ``sphere`` (``center``, ``radius``; the default), ``box`` (``center``, ``size``:
    full edge lengths, ``rpy_deg``), ``cylinder`` and ``capsule`` (``center``, ``radius``,
    ``length``: the axis, local z, of the cylinder or of the capsule's segment), ``ellipsoid``
    (``center``, ``radii``: semi-axes), ``halfspace`` (``point`` on its plane, unit ``normal``
    toward the free side), ``mesh`` (``file``: a Wavefront ``.obj``, a ``package://tcbf_drake/``
    URI or a path relative to the working folder, ``scale``; the obstacle is the convex hull of
    its vertices, placed with its own origin at ``center``), or a shape registered with
    :func:`~tcbf_drake.core.shapes.register_obstacle_shape` (a convex polytope from the fields
    it names). ``rpy_deg``: roll, pitch, yaw [deg]
    of the shape's frame. ``name``: optional, quoted in messages (a model file's geometry:
    ``models[k]/<model>::<geometry>``).
    Motion (any shape): a constant ``velocity`` [m/s], or a ``path``. Shapes other than a
    static sphere are flown by the ``braking`` (the default), ``acceleration`` and ``paper``
    formulations; ``backstep`` refuses them."""

    center: list[float] = field(default_factory=list)
    radius: float = 0.0
    shape: str = "sphere"
    size: list[float] = field(default_factory=list)
    length: float = 0.0
    radii: list[float] = field(default_factory=list)
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    point: list[float] = field(default_factory=list)
    normal: list[float] = field(default_factory=list)
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    path: Optional[PathSection] = None
    file: str = ""
    scale: float = 1.0
    name: str = ""

    @property
    def static_sphere(self) -> bool:
        """A sphere that does not move: what every formulation flies."""
        return self.shape == "sphere" and not any(self.velocity) and self.path is None

    def top(self) -> float:
        """[m] An upper bound on the highest point of the obstacle at ``t = 0`` (a half-space:
        its point's height)."""
        if self.shape == "halfspace":
            return float(self.point[2])
        if self.shape not in ("sphere", "box", "cylinder", "capsule", "ellipsoid"):
            from tcbf_drake.core.shapes import shape_from_spec  # a mesh or a registered shape

            _, c, _, d, _ = shape_from_spec(self, "obstacle")
            return float(c[2] + d[0])
        reach = {"sphere": self.radius, "box": 0.5 * float(np.linalg.norm(self.size or [0.0])),
                 "cylinder": math.hypot(self.radius, 0.5 * self.length),
                 "capsule": self.radius + 0.5 * self.length,
                 "ellipsoid": max(self.radii or [0.0])}.get(self.shape, 0.0)  # fmt: skip
        c = self.path.positions[0] if self.path is not None and self.path.positions else self.center
        return float(c[2]) + float(reach)


@dataclass
class VehicleSection:
    file: str = "package://tcbf_drake/vehicles/hummingbird.yaml"
    mass: Optional[float] = None
    arm_length: Optional[float] = None
    k_f: Optional[float] = None
    k_m: Optional[float] = None
    rotor_speed_max: Optional[float] = None
    body_radius: Optional[float] = None


def _subset(section, config_class):
    """``config_class`` built from the fields of ``section`` it defines (a section inherits
    them: each field and its default is written once, in the library's config class)."""
    return config_class(
        **{f.name: getattr(section, f.name) for f in dataclasses.fields(config_class)}
    )


@dataclass
class GainsSection(SE3Gains, TransferGains):
    """Transfer gains (Sec. 4.1-4.2; the fields of :class:`TransferGains`) and SE(3) gains
    (Sec. 4.3; the fields of :class:`SE3Gains`): the section *is* those classes' fields, so a
    new gain there is a new YAML key here, with its default."""

    def transfer(self) -> TransferGains:
        return _subset(self, TransferGains)

    def se3(self) -> SE3Gains:
        return _subset(self, SE3Gains)


@dataclass
class FilterSection(FilterConfig):
    """``margin`` [m] is added to obstacle + body radius to give the inflated ρ_i;
    ``rotor_floor`` is the filter's lowest rotor command as a fraction of hover
    (see :func:`tcbf_drake.safety.filter.rotor_polytope`; in the acceleration formulation, the
    lowest vertical specific thrust as a fraction of g).

    ``formulation``: ``braking`` (default; :mod:`tcbf_drake.safety.braking`), ``acceleration``
    (the QP solves for the thrust vector, see :mod:`tcbf_drake.safety.formulations`) or
    ``paper`` (the paper's QP on ``(f, M)``).
    ``epsilon`` [m/s²]: the bound on the realisation error compensated in the acceleration
    formulation's rows; ``max_tilt_deg``: the tilt limit of its thrust-vector set.
    ``formulation: backstep`` is the backstepped barrier of :mod:`tcbf_drake.core.backstep`
    (the moments enter the rows); ``mu`` [1/s³] and ``nu`` [1/(m² s)] are its linear margins
    (``b2 = b1 − (n·(ξ − k))²/(2μ)``, ``b3 = b2 − ‖Ω⊥ − Ω_s‖²/(2ν)``; larger is thinner), and its
    ``γ`` is ``gains.k_b2``.
    ``braking`` holds the gains of the ``braking`` formulation (the default;
    :class:`~tcbf_drake.safety.braking.BrakingGains`: ``a_brake``, ``k_brake``, ``epsilon``,
    the owned attitude loop, the hand-back times, the attitude envelope, ``circulation``).
    """

    # rate, solver, residual_tol, slack_penalty, prune_rows, fast_paths: from FilterConfig
    margin: float = 0.1
    rotor_floor: float = ROTOR_FLOOR_FRACTION
    formulation: str = DEFAULT_FORMULATION
    epsilon: float = DEFAULT_EPSILON
    max_tilt_deg: float = ThrustVectorSet.max_tilt_deg
    circulation: float = DEFAULT_CIRCULATION
    mu: float = BackstepGains.mu
    nu: float = BackstepGains.nu
    braking: BrakingGains = field(default_factory=BrakingGains)

    def config(self) -> FilterConfig:
        return _subset(self, FilterConfig)


@dataclass
class PlannerSection(PlannerConfig, MinimumSnapConfig):
    """``margin`` [m] is added to obstacle + body radius for RRT*'s collision checks.

    ``algorithm``: ``rrt_star`` (default, Sec. 4.3) or ``straight`` — the straight segment
    from start to goal, not collision-checked; for testing the filter against a nominal
    trajectory that goes through obstacles.
    """

    # v_max, a_max (MinimumSnapConfig); time_budget, max_iterations, range, goal_bias,
    # simplify (PlannerConfig): inherited
    algorithm: str = "rrt_star"
    margin: float = 0.3

    def planner(self) -> PlannerConfig:
        return _subset(self, PlannerConfig)

    def minsnap(self) -> MinimumSnapConfig:
        return _subset(self, MinimumSnapConfig)


def _resolve_field_types(*classes) -> None:
    """Replace string annotations (PEP 563, as in the config modules the sections inherit
    from) by the types: Drake's ``yaml_load_typed`` reads ``Field.type`` as it is."""
    for cls in classes:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if isinstance(f.type, str):
                f.type = hints[f.name]


_resolve_field_types(GainsSection, FilterSection, PlannerSection, BrakingGains, Bounds)


@dataclass
class WindSection:
    """``mean`` [m/s]: the mean wind, world frame; ``gust_sigma`` [m/s]: the gust's standard
    deviation per axis; ``gust_length`` [m]: the Dryden scale length L; ``airspeed`` [m/s]: V
    of the gust's correlation time L/V (:class:`tcbf_drake.disturbances.WindDrag`). Active
    when ``mean`` or ``gust_sigma`` is nonzero; the drag coefficient is the vehicle's."""

    mean: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    gust_sigma: float = 0.0
    gust_length: float = 10.0
    airspeed: float = 2.0

    def active(self) -> bool:
        return bool(any(self.mean) or self.gust_sigma > 0)


@dataclass
class RotorFaultSection:
    """Rotor ``rotor`` (1–4) delivers ``factor`` (in [0, 1]) of its commanded ω² from
    ``onset`` [s] on (:class:`tcbf_drake.disturbances.RotorEfficiency`)."""

    rotor: int = 1
    factor: float = 1.0
    onset: float = 0.0

    def active(self) -> bool:
        return self.factor != 1.0


@dataclass
class SensorNoiseSection:
    """Standard deviations of the noise on the state the controller and the filter see:
    ``position`` [m], ``velocity`` [m/s], ``attitude_deg`` [deg] per axis, ``rates``
    [rad/s] (:class:`tcbf_drake.disturbances.SensorNoise`)."""

    position: float = 0.0
    velocity: float = 0.0
    attitude_deg: float = 0.0
    rates: float = 0.0

    def active(self) -> bool:
        return bool(self.position or self.velocity or self.attitude_deg or self.rates)


@dataclass
class DisturbancesSection:
    """Disturbances and faults (:mod:`tcbf_drake.disturbances`), all off by default.

    ``external_force`` [N] (world) and ``external_torque`` [N m] (body) are constant;
    ``delay_ticks`` delays the applied input by whole control ticks; ``seed`` seeds the
    gusts and the noise. ``bound`` [m/s²] is the disturbance acceleration the certificate is
    told about: the acceleration formulation tightens its rows by it (``ε + bound``), and the
    ``DisturbanceMonitor`` flags the ticks where its estimate exceeds it (plus
    ``monitor_floor`` [m/s²], the estimate's error without disturbance, and an allowance for
    the declared velocity noise). ``monitor: true`` adds the monitor even without any
    disturbance (it is added whenever one is on)."""

    seed: int = 0
    wind: WindSection = field(default_factory=WindSection)
    external_force: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    external_torque: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    rotor_efficiency: RotorFaultSection = field(default_factory=RotorFaultSection)
    sensor_noise: SensorNoiseSection = field(default_factory=SensorNoiseSection)
    delay_ticks: int = 0
    bound: float = 0.0
    monitor_floor: float = 0.5
    monitor: bool = False

    def active(self) -> bool:
        """Whether any disturbance or fault is on (the monitor is added only then, or with a
        ``bound``)."""
        return bool(
            self.wind.active()
            or any(self.external_force)
            or any(self.external_torque)
            or self.rotor_efficiency.active()
            or self.sensor_noise.active()
            or self.delay_ticks
            or self.bound
        )


@dataclass
class ModelSection:
    """A Drake model file whose collision geometries are obstacles
    (:mod:`tcbf_drake.model_obstacles`): ``file`` (SDFormat, URDF or model directives; a
    ``package://tcbf_drake/`` URI or a path relative to the working folder), moved by
    ``translation`` [m] and ``rpy_deg`` [deg]. Expanded into ``obstacles`` when the scenario is
    validated (then ``models`` is empty)."""

    file: str = ""
    translation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class FleetVehicle:
    """One vehicle of a listed fleet (``vehicles:``): its ``start`` and ``goal`` [m], and
    optionally its own nominal ``controller`` (a registered name, e.g. ``lqr``; empty: the
    fleet's, ``tcbf-drake fly --controller``), so that one fleet mixes controllers."""

    start: list[float] = field(default_factory=list)
    goal: list[float] = field(default_factory=list)
    controller: str = ""


#: The fleet patterns :class:`FleetSection` generates.
FLEET_PATTERNS = ("antipodal", "grid_swap")
#: Most vehicles a fleet may have.
MAX_FLEET = 256


@dataclass
class FleetSection:
    """A generated fleet (:mod:`tcbf_drake.fleet`): ``count`` vehicles in a horizontal plane at
    ``center`` [m] (default: the centre of the bounds box, at the height of its middle).

    * ``antipodal``: on the circle of ``radius`` [m], evenly spaced, each flying to the
      opposite point (every straight nominal runs through the centre: the classic deadlock);
    * ``grid_swap``: on a square grid of pitch ``spacing`` [m] (``⌈√count⌉`` columns), each
      flying to its mirror image through the centre.
    """

    pattern: str = "antipodal"
    count: int = 4
    radius: float = 4.0
    spacing: float = 1.0
    center: list[float] = field(default_factory=list)


@dataclass
class Scenario:
    name: str = ""
    bounds: Bounds = field(default_factory=Bounds)
    start: list[float] = field(default_factory=list)
    goal: list[float] = field(default_factory=list)
    obstacles: list[Obstacle] = field(default_factory=list)
    duration: Optional[float] = None
    seed: int = 0
    vehicle: VehicleSection = field(default_factory=VehicleSection)
    gains: GainsSection = field(default_factory=GainsSection)
    filter: FilterSection = field(default_factory=FilterSection)
    planner: PlannerSection = field(default_factory=PlannerSection)
    disturbances: DisturbancesSection = field(default_factory=DisturbancesSection)
    models: list[ModelSection] = field(default_factory=list)
    fleet: Optional[FleetSection] = None
    vehicles: list[FleetVehicle] = field(default_factory=list)

    # -- derived quantities ----------------------------------------------------------------
    @property
    def is_fleet(self) -> bool:
        """Whether the scenario flies several vehicles (``fleet:`` or ``vehicles:``)."""
        return self.fleet is not None or len(self.vehicles) > 0

    def fleet_endpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """``(starts, goals)``, each (K, 3) [m]: the listed ``vehicles``, the generated
        ``fleet`` (:class:`FleetSection`), or the one vehicle's ``start`` and ``goal``."""
        if self.vehicles:
            starts = np.array([v.start for v in self.vehicles], dtype=float).reshape(-1, 3)
            goals = np.array([v.goal for v in self.vehicles], dtype=float).reshape(-1, 3)
            return starts, goals
        if self.fleet is None:
            return (np.asarray(self.start, dtype=float).reshape(1, 3),
                    np.asarray(self.goal, dtype=float).reshape(1, 3))  # fmt: skip
        f, K = self.fleet, int(self.fleet.count)
        lo, hi = np.asarray(self.bounds.lower, float), np.asarray(self.bounds.upper, float)
        c = np.asarray(f.center, dtype=float) if len(f.center) else (lo + hi) / 2
        if f.pattern == "antipodal":
            th = 2.0 * np.pi * np.arange(K) / K
            ring = np.column_stack([np.cos(th), np.sin(th), np.zeros(K)]) * f.radius
            return c + ring, c - ring
        n = int(np.ceil(np.sqrt(K)))  # grid_swap
        ij = np.array([(k % n, k // n) for k in range(K)], dtype=float)
        off = (ij - (n - 1) / 2.0) * f.spacing
        grid = np.column_stack([off, np.zeros(K)])
        return c + grid, c - grid

    @property
    def fleet_size(self) -> int:
        """K, the number of vehicles (1 without a fleet)."""
        return len(self.fleet_endpoints()[0]) if self.is_fleet else 1

    def vehicle_scenario(self, k: int) -> "Scenario":
        """The scenario of vehicle ``k`` of the fleet: this one with its ``start`` and ``goal``
        (and the fleet kept, so that its filter knows the others)."""
        starts, goals = self.fleet_endpoints()
        return dataclasses.replace(
            self, name=f"{self.name}_v{k}", start=starts[k].tolist(), goal=goals[k].tolist()
        )

    @property
    def spheres(self) -> list[int]:
        """Indices of the static spheres in ``obstacles`` (what :attr:`centers` and
        :attr:`radii` hold, and every formulation flies)."""
        return [i for i, o in enumerate(self.obstacles) if o.static_sphere]

    @property
    def centers(self) -> np.ndarray:
        """(N, 3) the static spheres' centres [m] (the other shapes: :meth:`shape_set`)."""
        return np.array([o.center for o in self.obstacles if o.static_sphere], dtype=float).reshape(
            -1, 3
        )

    @property
    def radii(self) -> np.ndarray:
        """(N,) the static spheres' radii [m]."""
        return np.array([o.radius for o in self.obstacles if o.static_sphere], dtype=float)

    @property
    def shape_indices(self) -> list[int]:
        """Indices of the obstacles that are not static spheres (:meth:`shape_set`)."""
        return [i for i, o in enumerate(self.obstacles) if not o.static_sphere]

    def shape_set(self, inflation: float = 0.0, static_only: bool = False):
        """The obstacles that are not static spheres as a
        :class:`~tcbf_drake.core.shapes.ShapeSet` inflated by ``inflation`` [m] (with
        ``static_only``, the static ones only: the planner's)."""
        return self._packed(self.shape_indices, inflation, static_only)

    def obstacle_set(self):
        """Every obstacle, static spheres included, in the file's order, at its true size, as
        one :class:`~tcbf_drake.core.shapes.ShapeSet` (what the navigation diagram registers
        in its ``SceneGraph``: :mod:`tcbf_drake.obstacle_geometry`)."""
        return self._packed(range(len(self.obstacles)), 0.0, False)

    def _packed(self, indices, inflation: float, static_only: bool):
        from tcbf_drake.core.shapes import ShapeSet, shape_from_spec

        kinds, centers, rots, dims, vels, paths, labels, hulls = [], [], [], [], [], [], [], []
        for i in indices:
            o = self.obstacles[i]
            moving = any(o.velocity) or o.path is not None
            if static_only and moving:
                continue
            kind, c, Rm, d, hull = shape_from_spec(o, f"obstacles[{i}]")
            kinds.append(kind), centers.append(c), rots.append(Rm), dims.append(d)
            hulls.append(hull)
            vels.append(o.velocity or [0.0, 0.0, 0.0])
            paths.append(None if o.path is None else (o.path.times, o.path.positions))
            labels.append(f"obstacles[{i}]")
        if not kinds:
            return ShapeSet.empty()
        return ShapeSet(kinds, centers, rots, dims, inflation, vels, paths, labels, hulls)

    def vehicle_params(self) -> QuadrotorParams:
        v = self.vehicle
        try:
            base = dataclasses.asdict(load_vehicle(resolve_uri(v.file)))
            for key in ("mass", "arm_length", "k_f", "k_m", "rotor_speed_max", "body_radius"):
                if getattr(v, key) is not None:
                    base[key] = getattr(v, key)
            return params_from_dict(base, f"scenario '{self.name}' vehicle")
        except (VehicleParameterError, OSError, RuntimeError, ValueError, TypeError) as e:
            # a missing file or package:// path, bad YAML or a YAML tag in the vehicle file, a
            # file name too long for the OS: all bad input (exit code 2), never a traceback
            raise ScenarioError(
                f"vehicle: {show(str(e).splitlines()[0] if str(e) else e)}"
            ) from None
        except Exception as e:  # e.g. yaml.YAMLError from the parser
            if type(e).__module__.split(".")[0] != "yaml":
                raise
            raise ScenarioError(
                f"vehicle: malformed YAML: {cut(' '.join(str(e).split()))}"
            ) from None

    def inflated_radii(self, params: QuadrotorParams) -> np.ndarray:
        """ρ_i = obstacle radius + body radius + filter margin (Sec. 4)."""
        return self.radii + params.body_radius + self.filter.margin

    def planner_radii(self, params: QuadrotorParams) -> np.ndarray:
        """Radii used by RRT*: obstacle radius + body radius + planner margin."""
        return self.radii + params.body_radius + self.planner.margin

    def to_yaml(self) -> str:
        """Serialize (round trips through :func:`load_scenario`)."""
        from pydrake.common.yaml import yaml_dump_typed

        return yaml_dump_typed(self)


def set_param(scenario: Scenario, name: str, value: str, flag: str = "--param") -> None:
    """Set a dotted field (``gains.k_b1``, ``filter.margin``, ``disturbances.wind.gust_sigma``,
    ...) from its text; a list field (``disturbances.external_force``) takes numbers separated
    by ``,``, ``:`` or spaces (``:`` in a campaign sweep, whose values are comma-separated).
    ``flag`` names the option in the error message."""
    obj = scenario
    parts = name.split(".")
    name = cut(name, 80)  # the messages quote at most 80 characters of it
    for part in parts[:-1]:
        if not dataclasses.is_dataclass(obj) or not hasattr(obj, part):
            raise ScenarioError(f"{flag} {name}: unknown section {show(part, 60)}")
        obj = getattr(obj, part)
    leaf = parts[-1]
    fields = {f.name: f for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj) else {}
    if leaf not in fields:
        raise ScenarioError(
            f"{flag} {name}: unknown field {show(leaf, 60)}; valid names are {sorted(fields)}"
        )
    current = getattr(obj, leaf)
    if dataclasses.is_dataclass(current):
        inner = sorted(f.name for f in dataclasses.fields(current))
        raise ScenarioError(
            f"{flag} {name}: {leaf!r} is a section, not a number; set one of its fields, "
            f"{name}.<field> with <field> in {inner}"
        )
    try:
        if isinstance(current, list):
            parsed = [float(v) for v in re.split(r"[,:\s]+", value.strip()) if v]
            if len(parsed) != len(current):
                raise ValueError
        elif isinstance(current, bool):
            word = value.strip().lower()
            if word not in ("1", "true", "yes", "0", "false", "no"):
                raise ValueError
            parsed = word in ("1", "true", "yes")
        elif isinstance(current, int):
            parsed = int(value)
        elif isinstance(current, float) or current is None:
            parsed = float(value)
        else:
            parsed = value
    except ValueError:
        raise ScenarioError(
            f"{flag} {cut(name, 80)}: cannot parse {show(value)} as {type(current).__name__}"
        ) from None
    setattr(obj, leaf, parsed)


REQUIRED = ("name", "bounds", "start", "goal", "obstacles")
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


def _type_errors(raw, schema, where: str):
    """Check a raw YAML mapping against the dataclass ``schema``; raise naming the field."""
    import typing

    hints = typing.get_type_hints(schema)
    for key, value in raw.items():
        name = f"{where}{key}"
        if key not in hints:
            valid = sorted(hints)
            raise ScenarioError(f"{name}: unknown key {key!r}; valid keys are {valid}")
        tp = hints[key]
        if typing.get_origin(tp) is typing.Union:  # Optional[X]
            if value is None:
                continue
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        _check_value(value, tp, name)


def _parses_as_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _check_value(value, tp, name):
    import typing

    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"{name}: expected a mapping, got {show(value)}")
        _type_errors(value, tp, f"{name}.")
    elif origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"{name}: expected a list, got {show(value)}")
        (item,) = typing.get_args(tp)
        for i, v in enumerate(value):
            _check_value(v, item, f"{name}[{i}]")
    elif tp is float:
        if isinstance(value, str) and _parses_as_float(value):
            return  # YAML 1.1 reads 1.0e5 (no sign) as a string; Drake converts it
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{name}: expected a number, got {show(value)}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{name}: expected an integer, got {show(value)}")
    elif tp is str and not isinstance(value, str):
        raise ScenarioError(f"{name}: expected a string, got {show(value)}")


#: Largest scenario file accepted [bytes].
MAX_SCENARIO_BYTES = 1_000_000


def _check_yaml_text(p: Path) -> None:
    """Refuse what could blow up before the YAML is built (:mod:`tcbf_drake.yamlcheck`): a
    file over :data:`MAX_SCENARIO_BYTES`, nesting deeper than
    :data:`~tcbf_drake.yamlcheck.MAX_DEPTH`, and YAML aliases; in time linear in the file."""
    try:
        check_yaml_file(p, max_bytes=MAX_SCENARIO_BYTES, what="scenario file")
    except UnsafeYamlError as e:
        raise ScenarioError(str(e)) from None


def load_scenario(path) -> Scenario:
    """Load and validate a scenario YAML file (a path or ``package://tcbf_drake/...``).

    A bare name such as ``forest_demo`` loads a shipped scenario.
    """
    if not str(path).strip():
        raise ScenarioError("scenario: expected a path or a shipped name, got an empty string")
    p = Path(resolve_uri(str(path)))
    for folder in (scenarios_dir(), fleets_dir()):
        if not p.is_file() and (folder / f"{path}.yaml").is_file():
            p = folder / f"{path}.yaml"
    if not p.is_file():
        shipped = sorted(q.stem for q in scenarios_dir().glob("*.yaml"))
        fleets = sorted(q.stem for q in fleets_dir().glob("*.yaml"))
        raise ScenarioError(
            f"scenario file not found: {path}; shipped scenarios are {shipped}, fleets {fleets}"
        )
    _check_yaml_text(p)
    try:
        raw = yaml_load(filename=str(p))
    except Exception as e:
        raise ScenarioError(f"{p}: malformed YAML: {cut(' '.join(str(e).split()))}") from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{p}: expected a mapping at the top level, got {type(raw).__name__}")
    fleet = "fleet" in raw or "vehicles" in raw  # a fleet's start and goal are its vehicles'
    missing = [k for k in REQUIRED if k not in raw and not (fleet and k in ("start", "goal"))]
    if missing:
        raise ScenarioError(f"{p}: missing required field(s) {missing}")
    try:
        _type_errors(raw, Scenario, "")
    except ScenarioError as e:
        raise ScenarioError(f"{p}: {e}") from None
    try:
        scenario = yaml_load_typed(schema=Scenario, filename=str(p))
    except Exception as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ScenarioError(f"{p}: {msg}") from None
    return validate_scenario(scenario)


def shipped_names(spheres_only: bool = False) -> tuple[str, ...]:
    """The shipped scenarios' names, sorted; with ``spheres_only``, those whose obstacles are
    all static spheres (what every formulation flies; the others need ``braking``)."""
    names = sorted(q.stem for q in scenarios_dir().glob("*.yaml"))
    if spheres_only:
        names = [n for n in names if not load_scenario(n).shape_indices]
    return tuple(names)


def default_scenario_path() -> Path:
    """The default scenario, ``models/scenarios/forest_demo.yaml``."""
    return scenarios_dir() / "forest_demo.yaml"
