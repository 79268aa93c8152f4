"""The scenario's schema: the dataclasses ``yaml_load_typed`` fills, their derived
quantities, and :func:`set_param` (a dotted field set from its text).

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

Every error is a :class:`ScenarioError` (a ``ValueError``) naming the field and the value;
the ranges are checked by :mod:`tcbf_drake.scenario.validate`, the file read by
:mod:`tcbf_drake.scenario.load`.
"""

import dataclasses
import math
import re
import typing
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from tcbf_drake.core.backstep import BackstepGains
from tcbf_drake.core.instances import TransferGains
from tcbf_drake.messages import cut, show
from tcbf_drake.nominal.minsnap import MinimumSnapConfig
from tcbf_drake.nominal.planner import PlannerConfig
from tcbf_drake.nominal.se3 import SE3Gains
from tcbf_drake.quadrotor.params import (
    QuadrotorParams,
    VehicleParameterError,
    load_vehicle,
    params_from_dict,
)
from tcbf_drake.resources import resolve_uri
from tcbf_drake.safety.braking import BrakingGains
from tcbf_drake.safety.filter import ROTOR_FLOOR_FRACTION, FilterConfig
from tcbf_drake.safety.formulations import (
    DEFAULT_CIRCULATION,
    DEFAULT_EPSILON,
    DEFAULT_FORMULATION,
    ThrustVectorSet,
)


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
        """Serialize (round trips through :func:`~tcbf_drake.scenario.load.load_scenario`)."""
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
