"""The certification run: the registry of formulations (:data:`CERTIFY_FORMULATIONS`,
:func:`register_certify_formulation`) and :func:`certify` (sample, check every row and their
joint feasibility, falsify: :func:`tcbf_drake.core.validity.check_cbf_validity`)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from tcbf_drake.certify.backstep import backstep_rows
from tcbf_drake.certify.braking import braking_fleet_rows, braking_rows
from tcbf_drake.certify.problem import (
    CertifyProblem,
    _check_input_set,
    acceleration_rows,
    paper_rows,
)
from tcbf_drake.certify.sampling import (
    LevelSetPerturbation,
    body_z_angle_deg,
    sample_states,
    tilt_deg,
)
from tcbf_drake.core.validity import ValidityReport, check_cbf_validity, json_safe
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.scenario import Scenario

MAX_SAMPLES = 10_000_000

#: Registered formulations: name -> ``factory(scenario, params, input_set, *, rotor_floor=None)``
#: returning ``(rows(x2) -> (A, b), G, h)`` (``G, h`` None for ``U = R^m``) or a
#: :class:`~tcbf_drake.certify.problem.CertifyProblem`.
CERTIFY_FORMULATIONS: dict[str, Callable] = {
    "paper": paper_rows,
    "acceleration": acceleration_rows,
    "backstep": backstep_rows,
    "braking": braking_rows,
}


def register_certify_formulation(name: str, factory: Callable) -> None:
    """Register ``factory(scenario, params, input_set, *, rotor_floor=None) -> (rows, G, h)``
    under ``name`` for :func:`certify` and ``tcbf-drake certify --formulation name``."""
    if not isinstance(name, str) or not name:
        raise TypeError(f"register_certify_formulation: name must be a non-empty str, got {name!r}")
    if not callable(factory):
        raise TypeError(
            f"register_certify_formulation: factory must be callable, got {type(factory).__name__}"
        )
    CERTIFY_FORMULATIONS[name] = factory


# ---------------------------------------------------------------------------------------------
# the certification run
# ---------------------------------------------------------------------------------------------
def _describe_state(x, scenario, params, row, k_b1):
    """Readable numbers of a state for the report (obstacle ``row``'s d, b1, angle)."""
    x = np.asarray(x, dtype=float)
    p, v = x[qs.P], x[qs.V]
    if row >= len(scenario.centers):  # a half-space (the floor) or shape row: its own numbers
        R = x[qs.R].reshape(3, 3)
        return {
            "obstacle": int(row),
            "p": p.tolist(),
            "v": v.tolist(),
            "Omega": x[qs.W].tolist(),
            "R": R.tolist(),
            "speed": float(np.linalg.norm(v)),
            "tilt_deg": float(tilt_deg(x)[0]),
            "angle_deg": float(body_z_angle_deg(np.array([0.0, 0.0, 1.0]), R[:, 2])[0]),
            "half_space": True,  # no centre: its signed distance is in the formulation's part
        }
    c = scenario.centers[row]
    rho = float(scenario.inflated_radii(params)[row])
    d = p - c
    return {
        "obstacle": int(row),
        "p": p,
        "v": v,
        "R": x[qs.R].reshape(3, 3),
        "Omega": x[qs.W],
        "speed": float(np.linalg.norm(v)),
        "tilt_deg": float(tilt_deg(x)[0]),
        "angle_deg": float(body_z_angle_deg(d, x[qs.BODY_Z])[0]),
        "distance_to_center": float(np.linalg.norm(d)),
        "inflated_radius": rho,
        "b1": float(2 * d @ v + k_b1 * (d @ d - rho * rho)),
    }


def certify(
    scenario: Scenario,
    formulation: str = "paper",
    *,
    input_set: str = "rotor",
    samples: int = 20000,
    seed: int = 0,
    tilt_max_deg: float = 60.0,
    speed_max: float = 3.0,
    rate_max: float = 2.0,
    near: float = 0.0,
    pair_fraction: float = 0.2,
    rotor_floor: float | None = None,
    safe_only: bool = True,
    falsify_starts: int = 5,
    falsify_evals: int = 400,
) -> tuple[ValidityReport, dict]:
    """Sample, check and summarize (see module docstring).

    Returns:
        ``(report, document)``: the :class:`~tcbf_drake.core.validity.ValidityReport` and the
        JSON-safe document printed by ``--json`` (its keys: ``formulation``, ``input_set``,
        ``scenario``, ``samples``, ``seed``, the sampling box, ``violations``, ``fraction``,
        ``joint_fraction``, ``worst`` and ``falsified`` with the state's numbers, ``histogram``,
        ``seconds`` [s] of wall time, ``violated``).

    Raises:
        ValueError: unknown formulation or input set, bad sampling box.
    """
    if formulation not in CERTIFY_FORMULATIONS:
        raise ValueError(
            f"unknown formulation {formulation!r}; valid names are {sorted(CERTIFY_FORMULATIONS)}"
        )
    _check_input_set(input_set)
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples must be an integer >= 1, got {samples!r}")
    t0 = time.perf_counter()
    params = scenario.vehicle_params()
    factory = CERTIFY_FORMULATIONS[formulation]
    if scenario.is_fleet:  # a fleet flies the braking formulation, with a pair row per partner
        if formulation != "braking":
            raise ValueError(
                f"scenario {scenario.name!r} is a fleet of {scenario.fleet_size} vehicles: "
                f"its filters fly the braking formulation, not {formulation!r} "
                "(certify --formulation braking certifies a vehicle with a partner)"
            )
        factory = braking_fleet_rows
    problem = factory(scenario, params, input_set, rotor_floor=rotor_floor)
    if not isinstance(problem, CertifyProblem):
        problem = CertifyProblem(*problem)
    rows, G, h = problem.rows, problem.G, problem.h
    rng = np.random.default_rng(seed)
    box = {"speed_max": speed_max, "tilt_max_deg": tilt_max_deg, "rate_max": rate_max}
    sample_box = dict(near=near, pair_fraction=pair_fraction, safe_only=safe_only, **box)
    if problem.sample is None:
        X, angles, obst = sample_states(scenario, params, samples, rng, **sample_box)
    else:
        X, angles, obst = problem.sample(samples, rng, sample_box)
    n_rows = len(np.asarray(rows(X[0])[1]))  # the spheres, and any other row (the floor)
    per_row = np.full((samples, n_rows), np.nan)
    per_row[np.arange(samples), obst] = angles  # histogram: the drawn obstacle's row only
    if problem.perturb is None:
        perturb = LevelSetPerturbation(scenario, params, safe_only=safe_only, **box)
    else:
        perturb = problem.perturb(dict(safe_only=safe_only, **box))
    report = check_cbf_validity(
        rows,
        X,
        G,
        h,
        angles=per_row,
        falsify=falsify_starts > 0,
        falsify_starts=falsify_starts,
        falsify_evals=falsify_evals,
        perturb=perturb,
        seed=seed,
    )
    seconds = time.perf_counter() - t0
    k_b1 = float(scenario.gains.k_b1)
    doc = report.to_dict()
    doc["input_set_kind"] = doc.pop("input_set")
    drawn_bad = report.margins[np.arange(samples), obst] < -report.tol
    doc["level_set_row_fraction"] = float(drawn_bad.mean())
    doc = {
        "scenario": scenario.name,
        "formulation": formulation,
        "input_set": input_set,
        "rotor_floor": (
            0.0
            if formulation == "paper"
            else max(scenario.filter.rotor_floor, scenario.filter.braking.thrust_floor)
            if formulation == "braking"
            else scenario.filter.rotor_floor
        )
        if rotor_floor is None
        else float(rotor_floor),
        "epsilon": scenario.filter.epsilon
        if formulation == "acceleration"
        else scenario.filter.braking.epsilon
        if formulation == "braking"
        else None,
        "near": near,
        "pair_fraction": pair_fraction,
        "safe_only": bool(safe_only),
        **box,
        **doc,
        **problem.notes,
        "histogram_note": "violations of the drawn obstacle's row vs. ∠(p − c, R e3) [deg]",
        "seconds": seconds,
        "violated": report.violated,
    }
    for key, case in (("worst", report.worst), ("falsified", report.falsified)):
        if case is None:
            continue
        doc[key].update(_describe_state(case.state, scenario, params, case.row, k_b1))
        if problem.describe is not None:
            doc[key].update(problem.describe(case.state, case.row))
    return report, json_safe(doc)
