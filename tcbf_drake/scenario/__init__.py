"""Scenarios: typed YAML read with ``pydrake.common.yaml.yaml_load_typed``, validated, and
the shipped ones by name.

The package, one module per role (their public names are handed on here):
:mod:`~tcbf_drake.scenario.schema` (the dataclasses, the schema in its docstring, their derived
quantities and :func:`set_param`), :mod:`~tcbf_drake.scenario.validate` (every range and rule,
:func:`validate_scenario`) and :mod:`~tcbf_drake.scenario.load` (the file: its keys and types,
:func:`load_scenario`, :func:`shipped_names`). Every error is a :class:`ScenarioError` (a
``ValueError``) naming the field and the value.
"""

from tcbf_drake.scenario.load import (
    MAX_SCENARIO_BYTES,
    REQUIRED,
    default_scenario_path,
    load_scenario,
    shipped_names,
)
from tcbf_drake.scenario.schema import (
    FLEET_PATTERNS,
    MAX_FLEET,
    Bounds,
    DisturbancesSection,
    FilterSection,
    FleetSection,
    FleetVehicle,
    GainsSection,
    ModelSection,
    Obstacle,
    PathSection,
    PlannerSection,
    RotorFaultSection,
    Scenario,
    ScenarioError,
    SensorNoiseSection,
    VehicleSection,
    WindSection,
    set_param,
)
from tcbf_drake.scenario.validate import (
    MAX_COORDINATE_M,
    MAX_DURATION_S,
    MAX_ITERATIONS,
    MAX_MODELS,
    MAX_PATH_POINTS,
    MAX_RATE_HZ,
    NAME_PATTERN,
    PLANNERS,
    SHAPE_FIELDS,
    validate_scenario,
)

__all__ = [
    "FLEET_PATTERNS",
    "MAX_COORDINATE_M",
    "MAX_DURATION_S",
    "MAX_FLEET",
    "MAX_ITERATIONS",
    "MAX_MODELS",
    "MAX_PATH_POINTS",
    "MAX_RATE_HZ",
    "MAX_SCENARIO_BYTES",
    "NAME_PATTERN",
    "PLANNERS",
    "REQUIRED",
    "SHAPE_FIELDS",
    "Bounds",
    "DisturbancesSection",
    "FilterSection",
    "FleetSection",
    "FleetVehicle",
    "GainsSection",
    "ModelSection",
    "Obstacle",
    "PathSection",
    "PlannerSection",
    "RotorFaultSection",
    "Scenario",
    "ScenarioError",
    "SensorNoiseSection",
    "VehicleSection",
    "WindSection",
    "default_scenario_path",
    "load_scenario",
    "set_param",
    "shipped_names",
    "validate_scenario",
]
