"""Inputs that try to break the scenario loader and the filter tick, and the checks they must
pass; used by the property-based tests (``tests/test_fuzz.py``, hypothesis) and by the long
profile ``python -m benchmarks.fuzz``.

* :func:`mutated_scenario` writes a valid scenario with a few fields replaced by hostile values
  (NaN, ±inf, 0, negatives, 1e308, wrong types, huge strings); :func:`check_scenario` loads it:
  it must either raise :class:`~tcbf_drake.scenario.ScenarioError` or give a scenario whose
  navigation diagram builds (an *accepted invalid scenario* is one that loads but does not).
* :func:`hostile_tick` draws a state, a nominal input and a nominal acceleration with NaN, inf,
  huge values and a non-orthonormal ``R``; :func:`check_tick` runs the filter on them: it must
  not raise, every output must be finite, the status in {0, 1, 2}, and a fallback tick's
  ``u_safe`` inside the filter's ``input_box`` (the rotor box).
"""

from __future__ import annotations

import math

import numpy as np


def _nested(depth: int):
    """``[[[…[1.0]…]]]``, ``depth`` lists deep."""
    value = 1.0
    for _ in range(depth):
        value = [value]
    return value


#: Hostile values for scenario fields (the last ones: far obstacles, deep nesting, meshes).
HOSTILE_VALUES = (
    float("nan"),
    float("inf"),
    float("-inf"),
    0.0,
    -1.0,
    1e308,
    -1e308,
    1e-308,
    10**30,
    "x" * 300,
    "",
    [],
    [1.0, 2.0],
    {"a": 1},
    None,
    True,
    1e6 + 1.0,  # just past the world's range
    1e155,  # |c|² overflows
    [1e155, 0.0, 0.0],
    [5.0, 5.0, 1e6 + 1.0],
    _nested(70),  # nesting deeper than the loader's limit
    "mesh",
    "package://tcbf_drake/meshes/none.obj",
)

#: Scenario fields a mutation may replace: (section — dotted when nested — or None for the top
#: level, key).
FIELDS = (
    (None, "name"),
    (None, "duration"),
    (None, "seed"),
    (None, "start"),
    (None, "goal"),
    ("bounds", "lower"),
    ("bounds", "upper"),
    ("filter", "rate"),
    ("filter", "margin"),
    ("filter", "slack_penalty"),
    ("filter", "rotor_floor"),
    ("filter", "epsilon"),
    ("filter", "circulation"),
    ("filter", "max_tilt_deg"),
    ("filter", "mu"),
    ("filter", "nu"),
    ("filter", "formulation"),
    ("filter", "solver"),
    ("gains", "k_b1"),
    ("gains", "k_b2"),
    ("gains", "Kp"),
    ("gains", "k_R"),
    ("gains", "k_Omega"),
    ("planner", "time_budget"),
    ("planner", "max_iterations"),
    ("planner", "margin"),
    ("planner", "v_max"),
    ("planner", "a_max"),
    ("vehicle", "mass"),
    ("vehicle", "arm_length"),
    ("vehicle", "rotor_speed_max"),
    ("vehicle", "body_radius"),
    ("disturbances", "seed"),
    ("disturbances", "external_force"),
    ("disturbances", "external_torque"),
    ("disturbances", "delay_ticks"),
    ("disturbances", "bound"),
    ("disturbances", "monitor_floor"),
    ("disturbances", "monitor"),
    ("disturbances.wind", "mean"),
    ("disturbances.wind", "gust_sigma"),
    ("disturbances.wind", "gust_length"),
    ("disturbances.wind", "airspeed"),
    ("disturbances.rotor_efficiency", "rotor"),
    ("disturbances.rotor_efficiency", "factor"),
    ("disturbances.rotor_efficiency", "onset"),
    ("disturbances.sensor_noise", "velocity"),
    ("disturbances.sensor_noise", "attitude_deg"),
    ("obstacles.0", "center"),  # far obstacles: a centre or a size out of every range
    ("obstacles.0", "radius"),
    ("obstacles.0", "shape"),
    ("obstacles.0", "velocity"),
    ("obstacles.0", "file"),
    ("obstacles.1", "size"),
    ("obstacles.1", "rpy_deg"),
)

BASE = {
    "name": "fuzz",
    "bounds": {"lower": [0.0, 0.0, 0.0], "upper": [10.0, 10.0, 4.0]},
    "start": [1.0, 5.0, 2.0],
    "goal": [9.0, 5.0, 2.0],
    "obstacles": [{"center": [5.0, 5.0, 2.0], "radius": 0.8}],
    "duration": 2.0,
    "planner": {"algorithm": "straight"},
}


def mutated_scenario(mutations) -> str:
    """YAML text of :data:`BASE` with ``mutations`` = [(field index, value index), ...]
    applied (indices into :data:`FIELDS` and :data:`HOSTILE_VALUES`, taken modulo)."""
    import copy

    import yaml

    doc = copy.deepcopy(BASE)
    for fi, vi in mutations:
        section, key = FIELDS[fi % len(FIELDS)]
        value = HOSTILE_VALUES[vi % len(HOSTILE_VALUES)]
        target = doc
        for part in [] if section is None else section.split("."):
            if part.isdigit():  # an entry of a list (``obstacles.0``; ``.1``: a box added)
                while len(target) <= int(part):
                    target.append({"shape": "box", "center": [7.0, 3.0, 2.0],
                                   "size": [0.4, 0.4, 1.0]})  # fmt: skip
                target = target[int(part)]
                continue
            if not isinstance(target.get(part), dict | list):
                target[part] = {}
            target = target[part]
        target[key] = value
    return yaml.safe_dump(doc)


#: Kinds of hostile vehicle files (:func:`vehicle_bomb`).
VEHICLE_BOMBS = ("aliases", "nesting", "oversize", "binary", "hostile_value", "tag")


def vehicle_bomb(kind: str, rng) -> bytes:
    """The bytes of a hostile vehicle file of ``kind`` (:data:`VEHICLE_BOMBS`): a billion
    laughs of YAML aliases (10^8 leaves in 1.6 KB), flow sequences nested 5 000 deep, 70 KB of
    comments (over the size cap), random binary, a valid vehicle with one hostile value, a
    Python object tag."""
    from tcbf_drake.resources import default_vehicle_file

    if kind == "aliases":
        lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
        for k in range(1, 9):
            refs = ", ".join([f"*a{k - 1}"] * 10)
            lines.append(f"a{k}: &a{k} [{refs}]")
        return ("\n".join(lines) + "\nmass: *a8\n").encode()
    if kind == "nesting":
        return ("mass: " + "[" * 5000 + "]" * 5000 + "\n").encode()
    if kind == "oversize":
        return (("# padding\n" * 7000) + "mass: 0.5\n").encode()
    if kind == "binary":
        return bytes(rng.integers(0, 256, 4096, dtype=np.uint8))
    if kind == "tag":
        return b"mass: !!python/object/apply:os.system ['true']\n"
    text = default_vehicle_file().read_text()
    value = HOSTILE_VALUES[int(rng.integers(len(HOSTILE_VALUES)))]
    key = str(rng.choice(["mass", "arm_length", "rotor_speed_max", "body_radius"]))
    import yaml

    doc = yaml.safe_load(text)
    doc[key] = value
    return yaml.safe_dump(doc).encode()


def mesh_bomb(kind: str) -> str:
    """The text of a hostile ``.obj`` mesh: ``garbage``, ``flat`` (no volume), ``huge`` (a
    vertex at 1e300 m), ``nan`` (a NaN vertex), ``many_faces`` (a hull of 600 faces)."""
    if kind == "garbage":
        return "this is not a mesh\n\x00\x01\n"
    if kind == "flat":
        return "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n"
    if kind in ("huge", "nan"):
        far = "1e300" if kind == "huge" else "nan"
        return f"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 {far}\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    a = np.linspace(0.0, 2.0 * np.pi, 300, endpoint=False)
    ring = [f"v {math.cos(t):.9f} {math.sin(t):.9f} {z}" for z in (-1, 1) for t in a]
    return "\n".join(ring) + "\nf 1 2 3\n"


MESH_BOMBS = ("garbage", "flat", "huge", "nan", "many_faces")


def check_scenario(path) -> str:
    """``"rejected"`` (ScenarioError) or ``"accepted"`` (loads and its diagram builds); raises
    ``AssertionError`` for an accepted invalid scenario and lets any other exception escape."""
    from tcbf_drake.builder import MakeNavigationDiagram
    from tcbf_drake.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(path)
    except ScenarioError:
        return "rejected"
    try:
        MakeNavigationDiagram(scenario)
    except Exception as e:  # noqa: BLE001 - the point: any failure here is a validation gap
        raise AssertionError(f"accepted an invalid scenario: {type(e).__name__}: {e}") from e
    return "accepted"


_SPECIAL = np.array([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e20, -1e20, 0.0])


def hostile_tick(rng, p_special: float = 0.05):
    """``(x2, u_nom, a_nom, u_prev)``: plausible values with a fraction ``p_special`` of entries
    replaced by NaN, ±inf or huge numbers, and ``R`` perturbed off SO(3)."""
    x = np.zeros(18)
    x[0:3] = rng.uniform(-2.0, 12.0, 3)
    x[3:6] = rng.normal(scale=3.0, size=3)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    x[6:15] = (R + rng.normal(scale=rng.choice([0.0, 0.01, 1.0]), size=(3, 3))).reshape(9)
    x[15:18] = rng.normal(scale=2.0, size=3)
    u = np.array([rng.uniform(0.0, 12.0), *rng.normal(scale=0.2, size=3)])
    a = rng.normal(scale=5.0, size=3)
    u_prev = np.array([rng.uniform(-1.0, 12.0), *rng.normal(scale=0.2, size=3)])
    for arr in (x, u, a, u_prev):
        mask = rng.random(arr.shape) < p_special
        arr[mask] = rng.choice(_SPECIAL, size=int(mask.sum()))
    return x, u, a, u_prev


def outside_input_box(box, u) -> bool:
    """``u`` is outside the ``input_box`` ``(T, lo, hi)`` of a filter (``lo ≤ T u ≤ hi``, to
    1e-9 of the box's size)."""
    T, lo, hi = box
    with np.errstate(all="ignore"):
        w = T @ np.asarray(u, dtype=float)
    tol = 1e-9 * (1.0 + float(np.max(np.abs(hi))))
    return not (np.all(w >= lo - tol) and np.all(w <= hi + tol))


def check_tick(filt, x2, u_nom, a_nom, u_prev) -> float:
    """Run one tick; assert it is well-behaved (:func:`check_output`); return the status."""
    return check_output(filt, filt.filter(x2, u_nom, a_nom, u_prev))


def check_output(filt, out) -> float:
    """Assert that the outputs ``out`` of one tick of ``filt`` are well-behaved (finite
    outputs, a valid status, the output inside the input box whatever the status); return the
    status."""
    for name, value in out.items():
        v = np.atleast_1d(np.asarray(value, dtype=float))
        if not np.all(np.isfinite(v)):
            raise AssertionError(f"non-finite output {name!r}: {value}")
    status = float(out["status"])
    if status not in (0.0, 1.0, 2.0):
        raise AssertionError(f"status {status} not in {{0, 1, 2}}")
    if not math.isfinite(out["intervention"]):
        raise AssertionError("non-finite intervention")
    box = getattr(filt, "input_box", None)
    if box is not None and outside_input_box(box, out["u_safe"]):
        # every tick, one that could not filter too, returns an input the vehicle can apply
        raise AssertionError(
            f"output outside the input box (status {status:g}): u = {out['u_safe']}"
        )
    return status


def filters_for_each_formulation(scenario: str = "forest_demo") -> dict:
    """A :class:`~tcbf_drake.safety.filter.TcbfFilter` per formulation on ``scenario``'s
    obstacles (``{"paper": ..., "acceleration": ..., "backstep": ...}``)."""
    from tcbf_drake.builder import rotor_box
    from tcbf_drake.factories import make_formulation, make_transfer
    from tcbf_drake.safety.filter import TcbfFilter
    from tcbf_drake.safety.formulations import FORMULATIONS
    from tcbf_drake.scenario import load_scenario

    out = {}
    for name in FORMULATIONS:
        sc = load_scenario(scenario)
        sc.filter.formulation = name
        params = sc.vehicle_params()
        form = make_formulation(sc, params, make_transfer(sc, params))
        out[name] = TcbfFilter(form, input_box=rotor_box(params))
    return out
