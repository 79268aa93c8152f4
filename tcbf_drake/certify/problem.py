"""What a formulation gives :func:`~tcbf_drake.certify.run.certify`: a :class:`CertifyProblem`
(or ``(rows, G, h)``), the input sets, and the problems of the ``paper`` and ``acceleration``
formulations (their rows on the spheres' level sets)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from tcbf_drake.quadrotor.params import QuadrotorParams
from tcbf_drake.scenario import Scenario

#: Input-set names of ``--input-set``.
INPUT_SETS = ("rotor", "unbounded")


def _check_input_set(input_set):
    if input_set not in INPUT_SETS:
        raise ValueError(f"unknown input set {input_set!r}; valid names are {list(INPUT_SETS)}")


def _spheres_sampled_only(scenario: Scenario, name: str) -> None:
    """Raise ``ValueError`` for a scenario with shapes: the ``name`` formulation's shape rows
    fly, but its sampler draws the spheres' level sets only (never certify half a world)."""
    if scenario.shape_indices:
        i = scenario.shape_indices[0]
        raise ValueError(
            f"certify samples the {name} formulation on the spheres' level sets only; "
            f"obstacles[{i}] is a {scenario.obstacles[i].shape}: certify --formulation braking "
            "samples every shape's"
        )


def paper_rows(scenario: Scenario, params: QuadrotorParams, input_set: str, *, rotor_floor=None):
    """``(rows, G, h)`` of the paper's tCBF-QP on ``u2 = (f, M)`` (eq. (19)); ``rotor`` is the
    rotor box with ``floor_fraction = rotor_floor`` (default 0.0, the plain ``[0, ω²_max]``)."""
    from tcbf_drake.factories import make_transfer
    from tcbf_drake.quadrotor.plant import rotor_polytope

    _check_input_set(input_set)
    _spheres_sampled_only(scenario, "paper")
    transfer = make_transfer(scenario, params)

    def rows(x2):
        A, b, _ = transfer.fast_qp_rows(x2)
        return A, b

    if input_set == "unbounded":
        return rows, None, None
    G, h, _ = rotor_polytope(params, 0.0 if rotor_floor is None else float(rotor_floor))
    return rows, G, h


def acceleration_rows(
    scenario: Scenario, params: QuadrotorParams, input_set: str, *, rotor_floor=None
):
    """``(rows, G, h)`` of the acceleration formulation on ``a`` [m/s²] as the filter builds it
    (``make_formulation`` with ``filter.formulation = "acceleration"``, the scenario's ``ε`` and
    tilt limit); ``rotor`` is its thrust-vector polytope (floor ``rotor_floor`` if given, else
    the scenario's ``filter.rotor_floor``)."""
    from tcbf_drake.factories import make_formulation, make_transfer

    _check_input_set(input_set)
    _spheres_sampled_only(scenario, "acceleration")
    changes = {"formulation": "acceleration"}
    if rotor_floor is not None:
        changes["rotor_floor"] = float(rotor_floor)
    sc = dataclasses.replace(scenario, filter=dataclasses.replace(scenario.filter, **changes))
    formulation = make_formulation(sc, params, make_transfer(sc, params))

    def rows(x2):
        A, b, _ = formulation.rows(x2)
        return A, b

    if input_set == "unbounded":
        return rows, None, None
    return rows, formulation.G, formulation.h


@dataclasses.dataclass
class CertifyProblem:
    """What a formulation factory may return instead of ``(rows, G, h)``: the rows and input set,
    and the formulation's own sampler and falsifier move when its state or its level set is not
    the quadrotor's ``b1 = 0`` of :func:`~tcbf_drake.certify.sampling.sample_states`.

    Attributes:
        rows: ``rows(x) -> (A, b[, …])``.  G, h: the input set (``None``: ``R^m``).
        sample: ``sample(n, rng, box) -> (X, angles, obstacle_index)`` (``box``: the keyword
            arguments of :func:`~tcbf_drake.certify.sampling.sample_states`), or ``None`` for
            that function itself.
        perturb: the falsifier's ``perturb(x0, z)`` (with ``.dim``), or ``None`` for
            :class:`~tcbf_drake.certify.sampling.LevelSetPerturbation`.
        describe: ``describe(x, row) -> dict`` of extra numbers for the report, or ``None``.
        notes: extra entries for the JSON document.
    """

    rows: Callable
    G: np.ndarray | None = None
    h: np.ndarray | None = None
    sample: Callable | None = None
    perturb: Callable | None = None
    describe: Callable | None = None
    notes: dict = dataclasses.field(default_factory=dict)
