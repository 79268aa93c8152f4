"""Scenario files: typed YAML read with ``pydrake.common.yaml.yaml_load_typed`` after the
raw mapping's keys and types are checked (an unknown key or a wrong type names the field),
then validated (:func:`~tcbf_drake.scenario.validate.validate_scenario`); the shipped
scenarios by name."""

import dataclasses
from pathlib import Path

from pydrake.common.yaml import yaml_load, yaml_load_typed

from tcbf_drake.messages import cut, show
from tcbf_drake.resources import fleets_dir, resolve_uri, scenarios_dir
from tcbf_drake.scenario.schema import Scenario, ScenarioError
from tcbf_drake.scenario.validate import validate_scenario
from tcbf_drake.yamlcheck import UnsafeYamlError, check_yaml_file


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


#: The top-level keys a scenario file must have (a fleet's ``start`` and ``goal`` are its
#: vehicles').
REQUIRED = ("name", "bounds", "start", "goal", "obstacles")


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
