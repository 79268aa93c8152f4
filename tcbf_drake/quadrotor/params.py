"""Vehicle parameters of the quadrotor, loaded from ``models/vehicles/*.yaml``.

Defaults live in one place, ``package://tcbf_drake/vehicles/hummingbird.yaml``, which gives
units and the source of every number.
"""

import dataclasses
import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load, yaml_load_typed

from tcbf_drake.resources import default_vehicle_file
from tcbf_drake.yamlcheck import UnsafeYamlError, check_yaml_file


class VehicleParameterError(ValueError):
    """A vehicle parameter file is missing a field or has an invalid value."""


@dataclass
class QuadrotorParams:
    """Physical parameters (SI units).

    Attributes:
        mass: m [kg] > 0.
        inertia: J [kg m²], 3×3 symmetric positive definite, body frame.
        arm_length: l [m] > 0, rotor centre to body centre ("+" layout).
        k_f: thrust coefficient [N/(rad/s)²], ``f_i = k_f ω_i²``.
        k_m: drag-torque coefficient [N m/(rad/s)²].
        rotor_speed_max: ω_max [rad/s]; rotor commands are ``ω² ∈ [0, ω_max²]``.
        body_radius: radius of the sphere enclosing the vehicle [m].
        gravity: g [m/s²].
        drag_coefficient: c_d [N s²/m²] ≥ 0 of the quadratic airspeed drag
            ``c_d ‖w − v‖ (w − v)``; used only when a scenario has a ``disturbances.wind``
            section (:mod:`tcbf_drake.disturbances`). Optional in a vehicle file (default 0).
    """

    mass: float = 0.0
    inertia: list[list[float]] = field(default_factory=list)
    arm_length: float = 0.0
    k_f: float = 0.0
    k_m: float = 0.0
    rotor_speed_max: float = 0.0
    body_radius: float = 0.0
    gravity: float = 9.81
    drag_coefficient: float = 0.0

    def __post_init__(self):
        if self.mass == 0.0 and not self.inertia:  # yaml_load_typed's default-constructed schema
            return
        self.validate()

    @property
    def J(self) -> np.ndarray:
        return np.asarray(self.inertia, dtype=float)

    @property
    def omega2_max(self) -> float:
        """ω²_max [(rad/s)²]."""
        return self.rotor_speed_max**2

    @property
    def hover_omega2(self) -> float:
        """ω² of each rotor at hover: m g / (4 k_f)."""
        return self.mass * self.gravity / (4.0 * self.k_f)

    @property
    def max_thrust(self) -> float:
        """4 k_f ω²_max [N]."""
        return 4.0 * self.k_f * self.omega2_max

    #: Physical ranges ``[lo, hi]`` accepted by :meth:`validate`: far wider than any multirotor,
    #: narrow enough that products such as ``k_f ω_max²`` and ``m g`` stay finite and nonzero
    #: (the bounds found by ``python -m benchmarks.fuzz``: a mass of 1e-308 kg made NaNs).
    RANGES = {
        "mass": (1e-3, 1e3),  # kg
        "arm_length": (1e-3, 10.0),  # m
        "k_f": (1e-12, 1.0),  # N s²
        "k_m": (1e-14, 1.0),  # N m s²
        "rotor_speed_max": (1.0, 1e5),  # rad/s
        "body_radius": (1e-4, 10.0),  # m
        "gravity": (0.1, 100.0),  # m/s²
        "drag_coefficient": (0.0, 10.0),  # N s²/m²
    }

    def validate(self) -> None:
        """Raise :class:`VehicleParameterError` naming the first invalid field."""
        for name, (lower, upper) in self.RANGES.items():
            value = getattr(self, name)
            if not (np.isfinite(value) and lower <= value <= upper):
                raise VehicleParameterError(
                    f"vehicle parameter '{name}' must be a finite number in [{lower:g}, "
                    f"{upper:g}], got {value!r}"
                )
        J = np.asarray(self.inertia, dtype=float)
        if J.shape != (3, 3):
            raise VehicleParameterError(
                f"vehicle parameter 'inertia' must be a 3x3 matrix, got shape {J.shape}"
            )
        if not np.allclose(J, J.T, rtol=0, atol=1e-12):
            raise VehicleParameterError("vehicle parameter 'inertia' must be symmetric")
        if not np.all(np.isfinite(J)) or np.abs(J).max() > 1e3:
            raise VehicleParameterError(
                "vehicle parameter 'inertia' must have finite entries of at most 1e3 kg m²"
            )
        eig = np.linalg.eigvalsh(J)
        if eig.min() <= 0:
            raise VehicleParameterError(
                f"vehicle parameter 'inertia' must be positive definite, got eigenvalues {eig}"
            )
        if self.max_thrust <= self.mass * self.gravity:
            raise VehicleParameterError(
                f"vehicle cannot hover: max thrust 4 k_f ω_max² = {self.max_thrust:.3f} N "
                f"<= m g = {self.mass * self.gravity:.3f} N"
            )


REQUIRED_FIELDS = tuple(
    f.name
    for f in dataclasses.fields(QuadrotorParams)
    if f.name not in ("gravity", "drag_coefficient")
)


def params_from_dict(data: dict, source: str = "<dict>") -> QuadrotorParams:
    """Build validated parameters from a mapping (e.g. a scenario's ``vehicle:`` section)."""
    if not isinstance(data, dict):
        raise VehicleParameterError(
            f"{source}: expected a mapping of vehicle parameters, got {type(data).__name__}"
        )
    missing = [k for k in REQUIRED_FIELDS if k not in data]
    if missing:
        raise VehicleParameterError(f"{source}: missing vehicle parameter(s) {missing}")
    known = {f.name for f in dataclasses.fields(QuadrotorParams)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise VehicleParameterError(
            f"{source}: unknown vehicle parameter(s) {unknown}; valid names are {sorted(known)}"
        )
    values = {}
    for k, v in data.items():
        try:
            if k == "inertia":
                J = np.asarray(v, dtype=float)
                if J.shape != (3, 3):
                    raise ValueError
                values[k] = J.tolist()
            else:
                values[k] = float(v)
        except (TypeError, ValueError):
            what = "a 3x3 matrix of numbers" if k == "inertia" else "a number"
            raise VehicleParameterError(
                f"{source}: vehicle parameter '{k}' must be {what}, got {v!r}"
            ) from None
    params = QuadrotorParams(**values)
    params.validate()
    return params


#: Largest vehicle file accepted [bytes] (the shipped one is 1.3 KB).
MAX_VEHICLE_BYTES = 65_536


def load_vehicle(path: "str | Path | None" = None) -> QuadrotorParams:
    """Load and validate a vehicle file (default: the shipped Hummingbird).

    The file passes :func:`tcbf_drake.yamlcheck.check_yaml_file` first (at most
    :data:`MAX_VEHICLE_BYTES`, no aliases, bounded nesting); a file is parsed once per
    content (cached on its path, size and modification time), so a scenario's
    ``vehicle_params()`` does not re-read it on every call.

    Raises:
        FileNotFoundError: no such file.  VehicleParameterError: a refused file or bad values.
    """
    path = Path(path) if path is not None else default_vehicle_file()
    if not path.is_file():
        raise FileNotFoundError(f"vehicle parameter file not found: {path}")
    st = path.stat()
    params = _load_vehicle(str(path.resolve()), st.st_size, st.st_mtime_ns)
    return dataclasses.replace(params, inertia=[list(row) for row in params.inertia])


@functools.lru_cache(maxsize=32)
def _load_vehicle(path: str, size: int, mtime_ns: int) -> QuadrotorParams:
    try:
        check_yaml_file(path, max_bytes=MAX_VEHICLE_BYTES, what="vehicle file")
    except UnsafeYamlError as e:
        raise VehicleParameterError(str(e)) from None
    raw = yaml_load(filename=path)
    params = params_from_dict(raw, path)
    typed = yaml_load_typed(schema=QuadrotorParams, filename=path)  # typed check of kinds
    typed.validate()
    return params


def mixer_matrix(params: QuadrotorParams) -> np.ndarray:
    """The 4×4 matrix of Sec. 4.3 mapping ``ω² ↦ (f, M)`` ("+" layout, rotor 1 on +x).

    ``f = k_f Σ ω_i²``, ``M_x = k_f l (ω2² − ω4²)``, ``M_y = k_f l (ω3² − ω1²)``,
    ``M_z = k_m (−ω1² + ω2² − ω3² + ω4²)``.
    """
    kf, km, l = params.k_f, params.k_m, params.arm_length
    return np.array(
        [
            [kf, kf, kf, kf],
            [0.0, kf * l, 0.0, -kf * l],
            [-kf * l, 0.0, kf * l, 0.0],
            [-km, km, -km, km],
        ]
    )
