"""``tcbf-drake certify``: sampled check of Definition 1 for the quadrotor's CBF-QP rows.

``tcbf-drake certify --scenario NAME --formulation F [--samples N] [--seed S]
[--input-set rotor|unbounded] [--tilt-max DEG] [--json]`` samples quadrotor states on the zero
level set of ``b2 = b1(p, v)`` (eq. (8) with ``V̄ = 0``, ``φ(0) = 0``) of the scenario's
obstacles, evaluates the formulation's rows ``A_i u ≥ b_i`` (eq. (19)) and reports where
``sup_{u ∈ U} A_i u − b_i < 0`` (Definition 1 fails), where the rows cannot hold together,
the angle histogram of the failures and the result of a local falsifier
(:func:`tcbf_drake.core.validity.check_cbf_validity`).

Formulations (:data:`CERTIFY_FORMULATIONS`, extend with :func:`register_certify_formulation`):

* ``paper``: the paper's rows on ``u2 = (f, M)`` [N, N m]
  (:meth:`~tcbf_drake.core.instances.PaperTransferredBarrier.fast_qp_rows`),
  ``A_i = (2 d_i·R e3 / m, 0, 0, 0)``; input set ``rotor`` = the rotor box
  ``ω²_min ≤ mixer⁻¹(f, M) ≤ ω²_max`` (:func:`~tcbf_drake.safety.filter.rotor_polytope`,
  ``ω²_min = rotor_floor · ω²_hover``, default floor 0: the plain box ``[0, ω²_max]``).
* ``acceleration``: the reduced-order rows on ``a`` [m/s²] of the scenario's acceleration
  formulation (:class:`~tcbf_drake.safety.formulations.AccelerationFormulation`, including its
  ``ε`` tightening), ``A_i = 2 d_iᵀ``; input set ``rotor`` = its thrust-vector polytope
  ``G a ≤ h`` (floor = the scenario's ``filter.rotor_floor`` unless ``--rotor-floor``).

* ``backstep``: the backstepped barrier ``b3`` (:mod:`tcbf_drake.core.backstep`) on the
  extended state ``(x2, f)``, sampled on ``b3_i = 0`` (:func:`backstep_rows`); rows on
  ``u2 = (f, M)`` with ``ḟ = (f − f_prev)/Δt``; input set ``rotor`` = the rotor box with the
  scenario's floor.

Input set ``unbounded`` is ``U = R^m`` for each. A formulation registers a factory that returns
``(rows, G, h)`` or a :class:`CertifyProblem` (with its own sampler and falsifier move).

Exit code 0 when no single-row violation is found (sampled or by the falsifier), 1 when one is
(also for a joint infeasibility with ``--require-joint``), 2 for bad input.

The package, one module per role (their public names are handed on here):
:mod:`~tcbf_drake.certify.sampling` (states on the spheres' level sets, the falsifier's move),
:mod:`~tcbf_drake.certify.problem` (:class:`CertifyProblem`, the input sets, the ``paper`` and
``acceleration`` problems), :mod:`~tcbf_drake.certify.backstep` and
:mod:`~tcbf_drake.certify.braking` (those formulations' problems),
:mod:`~tcbf_drake.certify.run` (the registry and :func:`certify`),
:mod:`~tcbf_drake.certify.report` (the human report) and :mod:`~tcbf_drake.certify.cli` (the
command-line face; nothing in the library imports it).
"""

from tcbf_drake.certify.backstep import BACKSTEP_THRUST_BOX, backstep_rows
from tcbf_drake.certify.braking import (
    PAIR_SHARE,
    braking_fleet_rows,
    braking_rows,
    two_vehicle_scenario,
)
from tcbf_drake.certify.problem import (
    INPUT_SETS,
    CertifyProblem,
    acceleration_rows,
    paper_rows,
)
from tcbf_drake.certify.report import format_report
from tcbf_drake.certify.run import (
    CERTIFY_FORMULATIONS,
    MAX_SAMPLES,
    certify,
    register_certify_formulation,
)
from tcbf_drake.certify.sampling import (
    LevelSetPerturbation,
    barrier_values,
    body_z_angle_deg,
    nearby_pairs,
    sample_states,
    tilt_deg,
)
from tcbf_drake.core.validity import json_safe

__all__ = [
    "BACKSTEP_THRUST_BOX",
    "CERTIFY_FORMULATIONS",
    "INPUT_SETS",
    "MAX_SAMPLES",
    "PAIR_SHARE",
    "CertifyProblem",
    "LevelSetPerturbation",
    "acceleration_rows",
    "backstep_rows",
    "barrier_values",
    "body_z_angle_deg",
    "braking_fleet_rows",
    "braking_rows",
    "certify",
    "format_report",
    "json_safe",
    "nearby_pairs",
    "paper_rows",
    "register_certify_formulation",
    "sample_states",
    "tilt_deg",
    "two_vehicle_scenario",
]
