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
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable

import numpy as np

from tcbf_drake.core.validity import JSON_INF, ValidityReport, check_cbf_validity, json_safe
from tcbf_drake.messages import MESSAGE_LIMIT, cut
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams
from tcbf_drake.scenario import Scenario, ScenarioError, default_scenario_path, load_scenario

#: Input-set names of ``--input-set``.
INPUT_SETS = ("rotor", "unbounded")


# ---------------------------------------------------------------------------------------------
# sampling on the zero level set of b1 (eq. (8) with V̄ = 0)
# ---------------------------------------------------------------------------------------------
def _unit_vectors(rng, n):
    u = rng.standard_normal((n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _level_radius(nv, rho, k, beta):
    """Positive root ``r`` of ``k r² + 2 (n·v) r − k ρ² − β = 0`` (``b1 = β`` at
    ``p = c + r n``); the product of the roots is ``−(kρ² + β)/k < 0``, so it is unique."""
    return (-nv + np.sqrt(nv * nv + k * (k * rho * rho + beta))) / k


def _tilt_rotation(b3):
    """Rotation vectors (S, 3) of the minimal rotations taking ``e3`` to the unit ``b3``."""
    axis = np.stack([-b3[:, 1], b3[:, 0], np.zeros(len(b3))], axis=1)  # e3 × b3
    s = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(s, b3[:, 2])
    unit = np.divide(axis, s[:, None], out=np.zeros_like(axis), where=s[:, None] > 0)
    unit[(s == 0) & (b3[:, 2] < 0)] = (1.0, 0.0, 0.0)  # b3 = −e3: any horizontal axis
    return unit * angle[:, None]


def body_z_angle_deg(d, b3):
    """∠(d, b3) [deg] row-wise (``d`` (S, 3) or (3,), ``b3`` the body z axis ``R e3``)."""
    d, b3 = np.atleast_2d(d), np.atleast_2d(b3)
    cross = np.linalg.norm(np.cross(d, b3), axis=1)
    return np.degrees(np.arctan2(cross, np.einsum("ij,ij->i", d, b3)))


def tilt_deg(x):
    """Tilt [deg] of the body z axis from ``e3`` for states ``x`` (S, 18) or (18,)."""
    b3 = np.atleast_2d(x)[:, qs.BODY_Z]
    return np.degrees(np.arctan2(np.linalg.norm(b3[:, :2], axis=1), b3[:, 2]))


def nearby_pairs(centers, rho, gap: float):
    """Obstacle pairs ``(i, j)``, ``i < j``, whose inflated spheres intersect or are within
    ``gap`` [m] of each other, and neither contains the other."""
    pairs = []
    for i in range(len(centers)):
        for j in range(i + 1, len(centers)):
            D = float(np.linalg.norm(centers[j] - centers[i]))
            if abs(rho[i] - rho[j]) < D <= rho[i] + rho[j] + gap:
                pairs.append((i, j))
    return pairs


def _pair_directions(rng, centers, rho, pairs, gap, count):
    """``count`` (direction from c_i, i) for points on the circle where the spheres of a pair
    (radii expanded by ``max(0, D − ρ_i − ρ_j)/2 + gap/2`` when they do not intersect) meet;
    which of the two is ``i`` is drawn at random."""
    P = np.asarray(pairs, dtype=int)[rng.integers(len(pairs), size=count)]
    flip = rng.random(count) < 0.5
    theta = rng.uniform(0.0, 2 * np.pi, size=count)
    i = np.where(flip, P[:, 1], P[:, 0])
    j = np.where(flip, P[:, 0], P[:, 1])
    axis = centers[j] - centers[i]
    D = np.linalg.norm(axis, axis=1)
    axis = axis / D[:, None]
    g = D - rho[i] - rho[j]
    grow = np.where(g < 0, 0.0, g / 2 + gap / 2)
    a, b = rho[i] + grow, rho[j] + grow
    xa = (D * D + a * a - b * b) / (2 * D)
    ra = np.sqrt(np.clip(a * a - xa * xa, 0.0, None))
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u1 = np.cross(axis, helper)
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 = np.cross(axis, u1)
    q = xa[:, None] * axis + ra[:, None] * (
        np.cos(theta)[:, None] * u1 + np.sin(theta)[:, None] * u2
    )
    return q / np.linalg.norm(q, axis=1, keepdims=True), i


def sample_states(
    scenario: Scenario,
    params: QuadrotorParams,
    n: int,
    rng,
    *,
    speed_max: float = 3.0,
    tilt_max_deg: float = 60.0,
    rate_max: float = 2.0,
    near: float = 0.0,
    pair_fraction: float = 0.2,
    pair_gap: float = 0.3,
    safe_only: bool = True,
):
    """Seeded quadrotor states on the level set ``b1_i(p, v) = β`` of a drawn obstacle ``i``.

    ``b1_i = 2 d·v + k_b1 (‖d‖² − ρ_i²)`` with ``d = p − c_i`` (``b2 = b1`` for the paper's pair,
    eq. (8) with ``V̄ = 0``), ``ρ_i`` the inflated radius, ``k_b1 = scenario.gains.k_b1``.

    Per sample: an obstacle ``i`` (uniform) and a unit direction ``n`` (uniform on the sphere);
    a velocity ``v`` uniform in the ball ``‖v‖ ≤ speed_max``; ``β = 0`` (or uniform in
    ``[−near, near]``); then ``p = c_i + r n`` with ``r > 0`` the unique positive root of
    ``k_b1 r² + 2 (n·v) r − k_b1 ρ_i² − β = 0``, so that ``b1_i = β`` exactly (``r < ρ_i`` when
    the vehicle moves outward). Attitude ``R = R_tilt(b3) R_z(ψ)``: yaw ``ψ`` uniform, body z axis
    ``b3 = R e3`` uniform (by area) on the cap of half-angle ``tilt_max_deg`` around ``e3``,
    ``R_tilt`` the minimal rotation ``e3 → b3``. Body rates uniform in
    ``[−rate_max, rate_max]³`` [rad/s].

    Pair samples (a fraction ``pair_fraction``, if the scenario has pairs from
    :func:`nearby_pairs` with ``pair_gap``): the direction ``n`` points from ``c_i`` to a point on
    the circle where the two (slightly expanded, see :func:`_pair_directions`) inflated spheres
    meet; ``r`` is solved as above, so the sample is on ``b1_i = β`` exactly and near the other
    shell, whose ``b1_j`` is not constrained by the construction.

    With ``safe_only`` (default) a sample is kept only if it lies in the safe set of every other
    obstacle (``b1_j ≥ −1e-9`` for ``j ≠ i``), and batches are drawn until ``n`` are kept: the
    samples are then on the boundary of ``S = ∩_j {b1_j ≥ 0}`` (within the box), the set whose
    forward invariance the filter is for. Without it, many samples (fast approaches start far
    from the drawn sphere) lie deep inside another obstacle's unsafe set, where that obstacle's
    row asks for ``ḃ1_j ≥ −k_b2 b1_j ≫ 0`` and fails for reasons unrelated to the boundary.

    Args:
        scenario: the scenario (obstacles, gains, filter margin).  params: the vehicle.
        n: number of samples (≥ 1).  rng: a ``numpy.random.Generator`` or a seed.
        speed_max [m/s], tilt_max_deg [deg] in [0, 180), rate_max [rad/s]: the sampled box.
        near: half-width of the band of ``β`` [m²/s]; ``0 ≤ near < k_b1 min ρ²``.
        pair_fraction: in [0, 1].  pair_gap: [m] ≥ 0.  safe_only: see above.

    Returns:
        ``(X, angles, obstacle_index)``: states (n, 18) in the layout of
        :mod:`tcbf_drake.quadrotor.state`, ``∠(p − c_i, R e3)`` [deg] (n,), and ``i`` (n,).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"sample_states: n must be an integer >= 1, got {n!r}")
    for name, value in (("speed_max", speed_max), ("rate_max", rate_max), ("pair_gap", pair_gap)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"sample_states: {name} must be finite and >= 0, got {value!r}")
    if not 0.0 <= tilt_max_deg < 180.0:
        raise ValueError(f"sample_states: tilt_max_deg must be in [0, 180), got {tilt_max_deg!r}")
    if not 0.0 <= pair_fraction <= 1.0:
        raise ValueError(f"sample_states: pair_fraction must be in [0, 1], got {pair_fraction!r}")
    C = np.asarray(scenario.centers, dtype=float)
    if len(C) == 0:
        raise ValueError(f"sample_states: scenario {scenario.name!r} has no obstacles to certify")
    rho = np.asarray(scenario.inflated_radii(params), dtype=float)
    k = float(scenario.gains.k_b1)
    if not k > 0:
        raise ValueError(f"sample_states: gains.k_b1 must be > 0, got {k}")
    if not (math.isfinite(near) and 0.0 <= near < k * float(rho.min()) ** 2):
        raise ValueError(
            f"sample_states: near must be in [0, k_b1 min ρ² = {k * rho.min() ** 2:.4g}) m²/s, "
            f"got {near!r}"
        )
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    pairs = nearby_pairs(C, rho, pair_gap)
    box = (speed_max, tilt_max_deg, rate_max, near, pair_fraction if pairs else 0.0, pair_gap)
    parts, have, drawn = [], 0, 0
    for _ in range(_MAX_ROUNDS):
        acceptance = max(have / drawn, 0.02) if drawn else 1.0
        batch = max(int(1.1 * (n - have) / acceptance), 16) if drawn else n
        X, obst = _draw(rng, C, rho, k, pairs, batch, *box)
        drawn += batch
        if safe_only:
            keep = _in_safe_set(X, obst, C, rho, k)
            X, obst = X[keep], obst[keep]
        parts.append((X, obst))
        have += len(X)
        if have >= n:
            break
    else:
        raise ValueError(
            f"sample_states: fewer than {n} samples in the safe set after {_MAX_ROUNDS} rounds "
            f"(got {have}); the level sets lie inside other obstacles' unsafe sets"
        )
    X = np.concatenate([q[0] for q in parts])[:n]
    obst = np.concatenate([q[1] for q in parts])[:n]
    angles = body_z_angle_deg(X[:, qs.P] - C[obst], X[:, qs.BODY_Z])
    return X, angles, obst


_MAX_ROUNDS = 200


def barrier_values(X, C, rho, k):
    """``b1_j(p, v) = 2 d_j·v + k (‖d_j‖² − ρ_j²)`` [m²/s] for states (S, 18) → (S, N)."""
    X = np.atleast_2d(X)
    D = X[:, None, qs.P] - C[None]
    return 2 * np.einsum("snk,sk->sn", D, X[:, qs.V]) + k * (
        np.einsum("snk,snk->sn", D, D) - rho[None] ** 2
    )


def _in_safe_set(X, obst, C, rho, k, tol=1e-9):
    """Whether ``b1_j ≥ −tol`` for every obstacle ``j`` other than the drawn one."""
    b1 = barrier_values(X, C, rho, k)
    b1[np.arange(len(X)), obst] = 0.0
    return (b1 >= -tol).all(axis=1)


def _draw(rng, C, rho, k, pairs, n, speed_max, tilt_max_deg, rate_max, near, pair_fraction, gap):
    """One batch of :func:`sample_states` before the safe-set rejection."""
    from scipy.spatial.transform import Rotation

    obst = rng.integers(len(C), size=n)
    dirs = _unit_vectors(rng, n)
    n_pair = int(round(pair_fraction * n))
    if n_pair:
        idx = rng.choice(n, size=n_pair, replace=False)
        dirs[idx], obst[idx] = _pair_directions(rng, C, rho, pairs, gap, n_pair)
    v = _unit_vectors(rng, n) * (speed_max * rng.random(n) ** (1.0 / 3.0))[:, None]
    beta = rng.uniform(-near, near, size=n) if near > 0 else np.zeros(n)
    r = _level_radius(np.einsum("ij,ij->i", dirs, v), rho[obst], k, beta)
    p = C[obst] + r[:, None] * dirs

    cos_t = rng.uniform(math.cos(math.radians(tilt_max_deg)), 1.0, size=n)
    sin_t = np.sqrt(np.clip(1.0 - cos_t * cos_t, 0.0, None))
    az = rng.uniform(0.0, 2 * np.pi, size=n)
    b3 = np.stack([sin_t * np.cos(az), sin_t * np.sin(az), cos_t], axis=1)
    yaw = rng.uniform(0.0, 2 * np.pi, size=n)
    rot = Rotation.from_rotvec(_tilt_rotation(b3)) * Rotation.from_euler("z", yaw[:, None])
    R = rot.as_matrix()
    if tilt_max_deg == 0.0:  # exactly level: R = R_z(ψ) with its third column e3 bit for bit
        R[:, :2, 2] = R[:, 2, :2] = 0.0
        R[:, 2, 2] = 1.0
    omega = rng.uniform(-rate_max, rate_max, size=(n, 3))
    return np.concatenate([p, v, R.reshape(n, 9), omega], axis=1), obst


def _perturbed_attitude(R0, dtheta, tilt_max):
    """``exp(δθ∧) R0`` with the tilt of ``R e3`` clipped to ``tilt_max`` [rad] (rotating it back
    toward ``e3`` in its tilt plane)."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(dtheta).as_matrix() @ R0
    b3 = R[:, 2]
    tilt = math.atan2(math.hypot(b3[0], b3[1]), b3[2])
    if tilt > tilt_max:
        axis = np.array([-b3[1], b3[0], 0.0])  # e3 × b3
        s = np.linalg.norm(axis)
        axis = axis / s if s > 0 else np.array([1.0, 0.0, 0.0])
        R = Rotation.from_rotvec(-(tilt - tilt_max) * axis).as_matrix() @ R
        if tilt_max == 0.0:
            R[:2, 2] = R[2, :2] = 0.0
            R[2, 2] = 1.0
    return R


class LevelSetPerturbation:
    """``perturb(x0, z) -> x`` for the falsifier: a 12-parameter move that stays on the sampled
    set (the level set of ``b1`` and the box of :func:`sample_states`).

    ``z = (δn, δv, δθ, δΩ)`` (3 each): obstacle ``i = argmin_j |b1_j(x0)|`` and its level
    ``β = b1_i(x0)`` are kept; ``n = unit(n0 + δn)``; ``v = v0 + δv`` scaled back into
    ``‖v‖ ≤ speed_max``; ``R = exp(δθ∧) R0`` with the tilt clipped to ``tilt_max_deg`` (rotating
    ``b3`` back toward ``e3`` in its tilt plane); ``Ω = clip(Ω0 + δΩ, ±rate_max)``; then
    ``p = c_i + r n`` with ``b1_i = β`` (see :func:`sample_states`). ``z = 0`` gives ``x0``
    (to rounding). With ``safe_only`` a move that leaves another obstacle's safe set
    (``b1_j < −1e-9``, ``j ≠ i``) returns ``None`` (outside the certified set).
    """

    dim = 12

    def __init__(
        self,
        scenario: Scenario,
        params: QuadrotorParams,
        *,
        speed_max: float = 3.0,
        tilt_max_deg: float = 60.0,
        rate_max: float = 2.0,
        safe_only: bool = True,
    ):
        self.safe_only = bool(safe_only)
        self.C = np.asarray(scenario.centers, dtype=float)
        self.rho = np.asarray(scenario.inflated_radii(params), dtype=float)
        self.k = float(scenario.gains.k_b1)
        self.speed_max, self.rate_max = float(speed_max), float(rate_max)
        self.tilt_max = math.radians(tilt_max_deg)

    def __call__(self, x0, z):
        x0, z = np.asarray(x0, dtype=float), np.asarray(z, dtype=float)
        if z.shape != (self.dim,):
            raise ValueError(f"LevelSetPerturbation: z must have length 12, got shape {z.shape}")
        p0, v0 = x0[qs.P], x0[qs.V]
        D = p0 - self.C
        b1 = 2 * D @ v0 + self.k * (np.einsum("ij,ij->i", D, D) - self.rho**2)
        i = int(np.argmin(np.abs(b1)))
        n0 = D[i] / np.linalg.norm(D[i])
        n = n0 + z[0:3]
        nn = np.linalg.norm(n)
        n = n / nn if nn > 1e-12 else n0
        v = v0 + z[3:6]
        speed = np.linalg.norm(v)
        if speed > self.speed_max:
            v = v * (self.speed_max / speed)
        R = _perturbed_attitude(x0[qs.R].reshape(3, 3), z[6:9], self.tilt_max)
        w = np.clip(x0[qs.W] + z[9:12], -self.rate_max, self.rate_max)
        r = _level_radius(n @ v, self.rho[i], self.k, b1[i])
        x = np.concatenate([self.C[i] + r * n, v, R.reshape(9), w])
        if self.safe_only and not _in_safe_set(x[None], np.array([i]), self.C, self.rho, self.k)[0]:
            return None
        return x


# ---------------------------------------------------------------------------------------------
# formulations: name -> factory(scenario, params, input_set, *, rotor_floor) -> (rows, G, h)
# ---------------------------------------------------------------------------------------------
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
    from tcbf_drake.builder import make_transfer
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
    from tcbf_drake.builder import make_formulation, make_transfer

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
    the quadrotor's ``b1 = 0`` of :func:`sample_states`.

    Attributes:
        rows: ``rows(x) -> (A, b[, …])``.  G, h: the input set (``None``: ``R^m``).
        sample: ``sample(n, rng, box) -> (X, angles, obstacle_index)`` (``box``: the keyword
            arguments of :func:`sample_states`), or ``None`` for :func:`sample_states`.
        perturb: the falsifier's ``perturb(x0, z)`` (with ``.dim``), or ``None`` for
            :class:`LevelSetPerturbation`.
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


#: Thrust box of the backstep samples, as fractions of the hover thrust ``m g``.
BACKSTEP_THRUST_BOX = (0.5, 1.5)


def _backstep_level_radius(bar, i, n, rest, r_lo):
    """Radii ``r ≥ r_lo`` (per sample) with ``b3_i(c_i + r n, rest) = 0`` by bisection, where
    ``b3_i(r_lo) ≤ 0``; ``nan`` where ``b3_i`` stays ≤ 0 out to ``r_lo + 64`` m. ``rest`` (S, 16)
    holds ``(v, R, Ω, f)``."""
    c = bar.centers[i]

    def b3_at(r):
        x = np.concatenate([c + r[:, None] * n, rest], axis=1)
        return bar.b3(x)[np.arange(len(r)), i]

    lo = np.asarray(r_lo, dtype=float).copy()
    hi = lo + 1.0
    for _ in range(6):  # grow the bracket to r_lo + 64 m
        bad = b3_at(hi) <= 0.0
        if not bad.any():
            break
        hi[bad] = lo[bad] + 2.0 * (hi[bad] - lo[bad])
    ok = b3_at(hi) > 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        pos = b3_at(mid) > 0.0
        hi = np.where(pos, mid, hi)
        lo = np.where(pos, lo, mid)
    return np.where(ok, hi, np.nan)


def backstep_rows(scenario: Scenario, params: QuadrotorParams, input_set: str, *, rotor_floor=None):
    """:class:`CertifyProblem` of the backstep formulation
    (:class:`~tcbf_drake.safety.formulations.BackstepFormulation` as the filter builds it).

    States are extended, ``x = (x2, f)`` (19). The rows are the filter's, on ``u2 = (f, M)``
    with ``ḟ = (f − f_prev)/Δt`` from ``f_prev = x[18]`` (``Δt`` the filter's tick), i.e.
    Definition 1 for the dynamically extended system with ``(ḟ, M)`` ranging over what one tick
    can reach inside the input set: ``rotor`` = the rotor box with the scenario's
    ``filter.rotor_floor`` (or ``rotor_floor``), ``unbounded`` = ``R^4`` (unbounded ``(ḟ, M)``).

    Samples: :func:`sample_states` draws ``(n, v, R, Ω)``; ``f`` is uniform in
    :data:`BACKSTEP_THRUST_BOX` ``· m g``; then ``p = c_i + r n`` is moved along the ray to the
    level set ``b3_i = 0`` (bisection; ``b3_i ≤ b1_i = 0`` where the sampler put it). With
    ``safe_only`` a sample must have ``b3_j ≥ −1e-9`` for the other obstacles.
    """
    from tcbf_drake.builder import make_formulation, make_transfer
    from tcbf_drake.quadrotor.plant import rotor_polytope

    _check_input_set(input_set)
    sec = scenario.filter
    sc = dataclasses.replace(scenario, filter=dataclasses.replace(sec, formulation="backstep"))
    form = make_formulation(sc, params, make_transfer(sc, params))
    bar, dt = form.barrier, form.period
    floor = sec.rotor_floor if rotor_floor is None else float(rotor_floor)
    mg = params.mass * params.gravity
    lo_f, hi_f = (BACKSTEP_THRUST_BOX[0] * mg, BACKSTEP_THRUST_BOX[1] * mg)

    def rows(x):
        x = np.asarray(x, dtype=float)
        if x.shape != (19,):
            raise ValueError(f"expected an extended state (x2, f) of length 19, got {x.shape}")
        A, b, _ = bar.filter_rows(x[:18], x[18], dt)
        return A, b

    def sample(n, rng, box):
        safe_only = box.get("safe_only", True)
        parts, have = [], 0
        for _ in range(_MAX_ROUNDS):
            batch = max(2 * (n - have), 16)
            X2, _, obst = sample_states(scenario, params, batch, rng, **box)
            f = rng.uniform(lo_f, hi_f, size=batch)
            d = X2[:, qs.P] - bar.centers[obst]
            r0 = np.linalg.norm(d, axis=1)
            dirs = d / r0[:, None]
            rest = np.concatenate([X2[:, 3:18], f[:, None]], axis=1)
            r = np.full(batch, np.nan)
            for i in np.unique(obst):
                sel = obst == i
                r[sel] = _backstep_level_radius(bar, i, dirs[sel], rest[sel], r0[sel])
            X = np.concatenate([bar.centers[obst] + r[:, None] * dirs, rest], axis=1)
            keep = np.isfinite(r)
            if safe_only:
                b3 = bar.b3(np.where(keep[:, None], X, np.concatenate([X2, rest[:, -1:]], 1)))
                b3[np.arange(batch), obst] = 0.0
                keep &= (b3 >= -1e-9).all(axis=1)
            parts.append((X[keep], obst[keep]))
            have += int(keep.sum())
            if have >= n:
                break
        else:
            raise ValueError(
                f"backstep sampling: fewer than {n} samples on b3 = 0 in the safe set after "
                f"{_MAX_ROUNDS} rounds (got {have})"
            )
        X = np.concatenate([q[0] for q in parts])[:n]
        obst = np.concatenate([q[1] for q in parts])[:n]
        angles = body_z_angle_deg(X[:, qs.P] - bar.centers[obst], X[:, qs.BODY_Z])
        return X, angles, obst

    class Perturb:
        """13-parameter falsifier move on ``b3_i = 0``: ``z = (δn, δv, δθ, δΩ, δf/(m g))``."""

        dim = 13

        def __init__(self, box):
            self.speed_max = float(box["speed_max"])
            self.rate_max = float(box["rate_max"])
            self.tilt_max = math.radians(box["tilt_max_deg"])
            self.safe_only = box.get("safe_only", True)

        def __call__(self, x0, z):
            x0, z = np.asarray(x0, dtype=float), np.asarray(z, dtype=float)
            i = int(np.argmin(np.abs(bar.b3(x0))))
            n0 = x0[qs.P] - bar.centers[i]
            n0 = n0 / np.linalg.norm(n0)
            n = n0 + z[0:3]
            nn = np.linalg.norm(n)
            n = n / nn if nn > 1e-12 else n0
            v = x0[qs.V] + z[3:6]
            speed = np.linalg.norm(v)
            if speed > self.speed_max:
                v = v * (self.speed_max / speed)
            R = _perturbed_attitude(x0[qs.R].reshape(3, 3), z[6:9], self.tilt_max)
            w = np.clip(x0[qs.W] + z[9:12], -self.rate_max, self.rate_max)
            f = float(np.clip(x0[18] + z[12] * mg, lo_f, hi_f))
            rest = np.concatenate([v, R.reshape(9), w, [f]])[None]
            # bracket from where b1_i = 0 along n (b3 ≤ b1 = 0 there); Brent's method
            from scipy.optimize import brentq

            def b3_at(r):
                return float(bar.b3(np.concatenate([bar.centers[i] + r * n, rest[0]]))[i])

            lo = float(_level_radius(n @ v, bar.radii[i], bar.k1, 0.0))
            hi = lo + 1.0
            while b3_at(hi) <= 0.0:
                if hi - lo > 64.0:
                    return None
                hi = lo + 2.0 * (hi - lo)
            if b3_at(lo) > 0.0:
                return None
            r = brentq(b3_at, lo, hi, xtol=1e-13, rtol=1e-14)
            x = np.concatenate([bar.centers[i] + r * n, rest[0]])
            if self.safe_only:
                b3 = bar.b3(x)
                b3[i] = 0.0
                if (b3 < -1e-9).any():
                    return None
            return x

    def describe(x, row):
        lay = bar.layers(np.asarray(x, dtype=float))
        return {
            "f": float(x[18]),
            "b3": float(lay["b3"][row]),
            "b2": float(lay["b2"][row]),
            "accel_error": float(lay["accel_error"][row]),
            "rate_error": float(lay["rate_error"][row]),
        }

    notes = {"thrust_box_N": [lo_f, hi_f], "tick_s": dt, "mu": sec.mu, "nu": sec.nu}
    G = h = None
    if input_set == "rotor":
        G, h, _ = rotor_polytope(params, floor)
    return CertifyProblem(
        rows, G, h, sample=sample, perturb=Perturb, describe=describe, notes=notes
    )


def _braking_form(scenario: Scenario, params: QuadrotorParams, rotor_floor=None):
    """``(form, rows)``: the braking formulation of ``scenario`` as the filter builds it (its
    thrust floor ``rotor_floor`` if given) and ``rows(x) -> (A, b)``."""
    from tcbf_drake.builder import make_braking

    sc = dataclasses.replace(scenario, filter=dataclasses.replace(scenario.filter))
    if rotor_floor is not None:
        sc.filter.braking = dataclasses.replace(sc.filter.braking, thrust_floor=float(rotor_floor))
    form = make_braking(sc, params)

    def rows(x):
        A, b, _ = form.rows(np.asarray(x, dtype=float))
        return A, b

    return form, rows


def braking_rows(scenario: Scenario, params: QuadrotorParams, input_set: str, *, rotor_floor=None):
    """:class:`CertifyProblem` of the braking formulation
    (:class:`~tcbf_drake.safety.braking.BrakingFormulation` as the filter builds it): its rows
    (B3) on ``a`` [m/s²] over its thrust-vector set (``rotor``), sampled on the zero level set
    ``b1_i = s_i − D(u_i) = 0`` of a drawn row ``i`` — an inflated sphere or the floor (and the
    box's faces with ``bounds.keep_inside``) — in closed form: for a direction ``n`` and a
    velocity ``v``, ``s_i = D(−n·v)``, the stopping distance
    (:meth:`~tcbf_drake.core.braking.BrakingBarrier.braking_distance`) puts the state on it.
    Attitude and rates are sampled as for the other formulations (the rows do not read them:
    what they assume of the attitude loop is ``‖e_a‖ ≤ ε``, measured in flight, README).
    ``rotor_floor`` overrides the set's floor (as a fraction of ``g``)."""
    _check_input_set(input_set)
    form, rows = _braking_form(scenario, params, rotor_floor)
    bar = form.barrier
    N, P, K = bar.num_spheres, len(bar.offsets), len(bar.shapes)
    shapes = bar.shapes
    lo = np.asarray(scenario.bounds.lower, dtype=float)
    hi = np.asarray(scenario.bounds.upper, dtype=float)

    def place(i, n, v):
        """Positions on ``b1_i = 0`` of sphere ``i`` along the directions ``n`` (S, 3)."""
        s = bar.braking_distance(-(n * v).sum(axis=1))
        return bar.centers[i] + (bar.radii[i] + s)[:, None] * n

    def on_shape(j, p, v):
        """``p`` (3,) moved onto ``b1 = 0`` of shape ``j`` along its normal (``None`` inside
        the un-inflated shape, where the normal ray does not reach the surface)."""
        sd, n, _, _ = shapes.geometry(p, v)
        if sd[j] <= -shapes.inflation[j]:
            return None
        u = -float(n[j] @ (v - shapes.velocities[j]))
        return p + (float(bar.braking_distance(u)) - sd[j]) * n[j]

    def sample(count, rng, box):
        safe_only = box.get("safe_only", True)
        parts, have = [], 0
        for _ in range(_MAX_ROUNDS):
            batch = max(2 * (count - have), 16)
            spd, tlt, rte = box["speed_max"], box["tilt_max_deg"], box["rate_max"]
            X, _ = _draw(rng, np.zeros((1, 3)), np.ones(1), 1.0, [], batch, spd, tlt, rte,
                         0.0, 0.0, 0.0)  # fmt: skip
            obst = rng.integers(N + P + K, size=batch)
            dirs = _unit_vectors(rng, batch)
            v = X[:, qs.V]
            keep_shape = np.ones(batch, dtype=bool)
            for i in np.unique(obst):
                sel = obst == i
                if i >= N + P:
                    for k in np.flatnonzero(sel):
                        p = on_shape(i - N - P, rng.uniform(lo, hi), v[k])
                        keep_shape[k] = p is not None
                        if p is not None:
                            X[k, 0:3] = p
                elif i < N:
                    X[sel, 0:3] = place(i, dirs[sel], v[sel])
                else:  # a kept half-space n·p ≥ o: a point of the box at n·p = o + s
                    nrm = bar.normals[i - N]
                    p = rng.uniform(lo, hi, size=(int(sel.sum()), 3))
                    s = bar.braking_distance(-(v[sel] @ nrm))
                    p += (bar.offsets[i - N] + s - p @ nrm)[:, None] * nrm
                    X[sel, 0:3] = p
            keep = keep_shape.copy()  # a shape's point that could not be placed is dropped
            if safe_only:
                b1 = np.array([bar.value(x[0:3], x[3:6]) for x in X])
                b1[np.arange(batch), obst] = 0.0
                keep &= (b1 >= -1e-9).all(axis=1)
            parts.append((X[keep], obst[keep]))
            have += int(keep.sum())
            if have >= count:
                break
        else:
            raise ValueError(f"braking sampling: fewer than {count} samples in the safe set")
        X = np.concatenate([q[0] for q in parts])[:count]
        obst = np.concatenate([q[1] for q in parts])[:count]
        normals = np.array(
            [bar.geometry(x[0:3], x[3:6])[1][i] for x, i in zip(X, obst, strict=True)]
        )
        return X, body_z_angle_deg(normals, X[:, qs.BODY_Z]), obst

    class Perturb:
        """6-parameter falsifier move on ``b1_i = 0``: ``z = (δn or δp, δv)``."""

        dim = 6

        def __init__(self, box):
            self.speed_max = float(box["speed_max"])
            self.safe_only = box.get("safe_only", True)

        def __call__(self, x0, z):
            x0, z = np.asarray(x0, dtype=float), np.asarray(z, dtype=float)
            i = int(np.argmin(np.abs(bar.value(x0[0:3], x0[3:6]))))
            v = x0[3:6] + z[3:6]
            sp = np.linalg.norm(v)
            if sp > self.speed_max:
                v = v * (self.speed_max / sp)
            x = x0.copy()
            x[3:6] = v
            if i >= N + P:
                p = on_shape(i - N - P, np.clip(x0[0:3] + z[0:3], lo, hi), v)
                if p is None:
                    return None
                x[0:3] = p
            elif i < N:
                n = x0[0:3] - bar.centers[i]
                n = n / np.linalg.norm(n) + z[0:3]
                n = n / np.linalg.norm(n)
                x[0:3] = place(i, n[None], v[None])[0]
            else:
                nrm = bar.normals[i - N]
                p = np.clip(x0[0:3] + z[0:3], lo, hi)
                s = float(bar.braking_distance(-float(v @ nrm)))
                x[0:3] = p + (bar.offsets[i - N] + s - p @ nrm) * nrm
            if self.safe_only:
                b1 = bar.value(x[0:3], x[3:6])
                b1[i] = 0.0
                if (b1 < -1e-9).any():
                    return None
            return x

    def describe(x, row):
        s, n, u, kappa = bar.geometry(x[0:3], x[3:6])
        return {"signed_distance": float(s[row]), "approach_speed": float(u[row]),
                "b1_braking": float(bar.value(x[0:3], x[3:6])[row])}  # fmt: skip

    notes = {
        "a_brake": bar.a_brake,
        "epsilon_braking": bar.epsilon,
        "k_brake": bar.k,
        "inscribed_radius": form.inscribed_radius,
        "rows": {"spheres": N, "half_spaces": P, "shapes": K}
        if K
        else {"spheres": N, "half_spaces": P},
    }
    G = h = None
    if input_set == "rotor":
        G, h = form.G, form.h
    return CertifyProblem(rows, G, h, sample=sample, perturb=Perturb, describe=describe,
                          notes=notes)  # fmt: skip


#: The share of a fleet certification's samples drawn on the pair's level set (the rest on
#: the world's, :func:`braking_rows`).
PAIR_SHARE = 0.5


def two_vehicle_scenario(scenario: Scenario) -> Scenario:
    """Vehicle 0 of ``scenario``'s fleet with one partner (vehicle 1): the pair
    :func:`braking_fleet_rows` certifies (every pair of a fleet has the same rows)."""
    from tcbf_drake.scenario import FleetVehicle

    starts, goals = scenario.fleet_endpoints()
    pair = [FleetVehicle(start=starts[k].tolist(), goal=goals[k].tolist()) for k in (0, 1)]
    return dataclasses.replace(scenario, fleet=None, vehicles=pair).vehicle_scenario(0)


def braking_fleet_rows(
    scenario: Scenario, params: QuadrotorParams, input_set: str, *, rotor_floor=None
):
    """:class:`CertifyProblem` of one vehicle of a fleet (the braking formulation, the only one
    a fleet flies): every row its filter has, the world's (B3), one pair row (R2 of
    :class:`~tcbf_drake.core.braking.ReciprocalPairs`) against a partner and the fleet's speed
    limit, on its acceleration over its thrust-vector set.

    The state is the filter's: the vehicle's 18 states, then both vehicles' ``(p, v)`` (30).
    :data:`PAIR_SHARE` of the samples lie on the pair's zero level set ``b_ij = 0``: the
    partner at a uniform point of the box with a velocity in the speed box, a direction ``n``,
    and the vehicle at ``p_j + (ρ + D_p(u)) n`` with the pair's stopping distance ``D_p`` of
    the relative approach speed ``u = −n·(v − v_j)``; the rest on the world's level sets as in
    :func:`braking_rows`, with the partner drawn in the pair's safe set. With ``safe_only``
    both vehicles are outside the world's inflated obstacles and below the speed limit. Both
    vehicles' rows hold together when each one's do (R2: the two halves add up to the pair's
    condition), and the sampling is symmetric in the two, so one vehicle's rows certify the
    pair. What is *not* certified: that the partner flies this filter."""
    alone = dataclasses.replace(scenario, fleet=None, vehicles=[])  # the world's rows only
    single = braking_rows(alone, params, input_set, rotor_floor=rotor_floor)
    form, rows = _braking_form(two_vehicle_scenario(scenario), params, rotor_floor)
    bar, pairs = form.barrier, form.pairs
    pair_row = bar.num_rows
    lo = np.asarray(scenario.bounds.lower, dtype=float)
    hi = np.asarray(scenario.bounds.upper, dtype=float)

    def extended(X, Pj, Vj):
        return np.concatenate([X, X[:, 0:6], Pj, Vj], axis=1)

    def draw_partner(rng, count, speed_max):
        Pj = rng.uniform(lo, hi, size=(count, 3))
        Vj = _unit_vectors(rng, count) * (speed_max * rng.random(count) ** (1.0 / 3.0))[:, None]
        return Pj, Vj

    def place_on_pair(X, Pj, Vj, n):
        u = -np.einsum("ij,ij->i", n, X[:, 3:6] - Vj)
        D = pairs._smooth(u)[0]
        X = X.copy()
        X[:, 0:3] = Pj + (pairs.separation + D)[:, None] * n
        return X

    def safe(x, row):
        """The partner outside the world's obstacles, and every row of the vehicle but
        ``row`` in its safe set."""
        b1 = form.rows(x)[2].copy()
        b1[row] = 0.0
        return bool((b1 >= -1e-9).all() and (bar.value(x[24:27], x[27:30]) >= -1e-9).all())

    def sample(count, rng, box):
        safe_only = box.get("safe_only", True)
        spd = box["speed_max"]
        n_pair = int(round(PAIR_SHARE * count))
        parts, have = [], 0
        for _ in range(_MAX_ROUNDS):  # the world's level sets, the partner in the safe set
            want = count - n_pair - have
            if want <= 0:
                break
            X, ang, obst = single.sample(max(want, 8), rng, box)
            Pj, Vj = draw_partner(rng, len(X), spd)
            Y = extended(X, Pj, Vj)
            keep = [not safe_only or safe(y, o) for y, o in zip(Y, obst, strict=True)]
            parts.append((Y[keep], ang[keep], obst[keep]))
            have += int(np.sum(keep))
        have = 0
        for _ in range(_MAX_ROUNDS):  # the pair's level set
            if have >= n_pair:
                break
            batch = max(2 * (n_pair - have), 16)
            X, _ = _draw(rng, np.zeros((1, 3)), np.ones(1), 1.0, [], batch, spd,
                         box["tilt_max_deg"], box["rate_max"], 0.0, 0.0, 0.0)  # fmt: skip
            Pj, Vj = draw_partner(rng, batch, spd)
            n = _unit_vectors(rng, batch)
            Y = extended(place_on_pair(X, Pj, Vj, n), Pj, Vj)
            inside = np.all((Y[:, 0:3] >= lo) & (Y[:, 0:3] <= hi), axis=1)
            keep = inside & np.array([not safe_only or safe(y, pair_row) for y in Y])
            ang = body_z_angle_deg(n[keep], Y[keep][:, qs.BODY_Z])
            parts.append((Y[keep], ang, np.full(int(keep.sum()), pair_row)))
            have += int(keep.sum())
        X = np.concatenate([q[0] for q in parts])
        if len(X) < count:
            raise ValueError(f"fleet sampling: fewer than {count} samples in the safe set")
        ang = np.concatenate([q[1] for q in parts])
        obst = np.concatenate([q[2] for q in parts])
        order = rng.permutation(len(X))[:count]
        return X[order], ang[order], obst[order]

    class Perturb:
        """9-parameter falsifier move: ``z = (δn or δp, δv, δv_j)``; a pair state stays on
        ``b_ij = 0`` (the vehicle re-placed about the partner), a world state on its level
        set (:func:`braking_rows`' move, the partner kept)."""

        dim = 9

        def __init__(self, box):
            self.speed_max = float(box["speed_max"])
            self.safe_only = box.get("safe_only", True)
            self.single = single.perturb(box)

        def _clip(self, v):
            sp = np.linalg.norm(v)
            return v * (self.speed_max / sp) if sp > self.speed_max else v

        def __call__(self, x0, z):
            x0, z = np.asarray(x0, dtype=float), np.asarray(z, dtype=float)
            b1 = form.rows(x0)[2]
            row = int(np.argmin(np.abs(b1)))
            x = x0.copy()
            x[27:30] = self._clip(x0[27:30] + z[6:9])
            if row == pair_row:
                n = x0[0:3] - x0[24:27]
                n = n / np.linalg.norm(n) + z[0:3]
                n = (n / np.linalg.norm(n))[None]
                x[3:6] = self._clip(x0[3:6] + z[3:6])
                x[0:3] = place_on_pair(x[None, :18], x[None, 24:27], x[None, 27:30], n)[0, 0:3]
                if not np.all((x[0:3] >= lo) & (x[0:3] <= hi)):
                    return None
            else:
                own = self.single(x0[:18], z[:6])
                if own is None:
                    return None
                x[:18] = own
            x[18:24] = x[0:6]
            if self.safe_only and not safe(x, row):
                return None
            return x

    def describe(x, row):
        x = np.asarray(x, dtype=float)
        if row != pair_row:
            return single.describe(x, row)
        s, n, u, kappa = pairs.geometry(x[0:3], x[3:6], x[24:27], x[27:30])
        return {"pair_signed_distance": float(s[0]), "pair_approach_speed": float(u[0]),
                "b1_pair": float(pairs.value(x[0:3], x[3:6], x[24:27], x[27:30])[0]),
                "partner_p": x[24:27].tolist(), "partner_v": x[27:30].tolist()}  # fmt: skip

    notes = dict(single.notes)
    notes["pair"] = {"row": pair_row, "separation": pairs.separation, "a_pair": pairs.a_pair,
                     "share": PAIR_SHARE, "speed_limit": form.speed_limit}  # fmt: skip
    G = h = None
    if input_set == "rotor":
        G, h = form.G, form.h
    return CertifyProblem(rows, G, h, sample=sample, perturb=Perturb, describe=describe,
                          notes=notes)  # fmt: skip


#: The most sampled states of one ``certify`` run (10⁷ states take ~1 GB and minutes).
MAX_SAMPLES = 10_000_000

#: Registered formulations: name -> ``factory(scenario, params, input_set, *, rotor_floor=None)``
#: returning ``(rows(x2) -> (A, b), G, h)`` (``G, h`` None for ``U = R^m``) or a
#: :class:`CertifyProblem`.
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


def _fmt_margin(value):
    """A margin for the human report: ``±JSON_INF`` (the JSON stand-in for ±∞) as ``±inf``."""
    if value >= JSON_INF:
        return "+inf"
    if value <= -JSON_INF:
        return "-inf"
    return f"{value:.6g}"


def _fmt_vec(v):
    return "[" + ", ".join(f"{float(x):+.3f}" for x in np.asarray(v).reshape(-1)) + "]"


def format_report(doc: dict) -> str:
    """The human-readable report of a :func:`certify` document."""
    pct = 100.0
    lines = [
        f"certify {doc['scenario']}: formulation {doc['formulation']}, input set "
        f"{doc['input_set']} ({doc['input_set_kind']}, rotor floor {doc['rotor_floor']}), "
        f"{doc['samples']} samples (seed {doc['seed']}), {doc['rows']} rows, "
        f"{doc['seconds']:.2f} s",
        f"  sampled: |v| <= {doc['speed_max']} m/s, tilt <= {doc['tilt_max_deg']} deg, "
        f"|Omega_i| <= {doc['rate_max']} rad/s, b1 band ±{doc['near']}, pairs "
        f"{doc['pair_fraction']:.0%}, "
        + ("in the safe set of the other obstacles" if doc["safe_only"] else "unsafe kept"),
        f"  Definition 1 fails at {doc['fraction'] * pct:.2f}% of states "
        f"({doc['violating_states']} states, {doc['violations']} (state, row) pairs); "
        f"the drawn obstacle's row at {doc['level_set_row_fraction'] * pct:.2f}%",
        f"  rows jointly infeasible at {doc['joint_fraction'] * pct:.2f}% of states "
        f"({doc['joint_violations']})",
    ]
    if "pair" in doc:  # a fleet: one vehicle with a partner (braking_fleet_rows)
        q = doc["pair"]
        lines.insert(2, (
            f"  fleet: one vehicle with a partner, pair row {q['row']} (separation "
            f"{q['separation']:g} m, pair budget {q['a_pair']:g} m/s², speed limit "
            f"{q['speed_limit']:g} m/s); {q['share']:.0%} of the samples on the pair's b = 0"
        ))  # fmt: skip
    w = doc["worst"]
    if w is not None:
        lines += [
            f"  worst sample: margin {_fmt_margin(w['margin'])} on row {w['row']} "
            f"(sample {w['index']}), angle {w['angle_deg']:.2f} deg, tilt {w['tilt_deg']:.2f} deg, "
            f"|v| {w['speed']:.3f} m/s"
            + (f", b1 {w['b1']:.2e}" if "b1" in w else ", a half-space or shape row"),
            f"    p {_fmt_vec(w['p'])}  v {_fmt_vec(w['v'])}  Omega {_fmt_vec(w['Omega'])}",
            f"    R e3 {_fmt_vec(np.asarray(w['R'])[:, 2])}"
            + (
                f"  |p - c| {w['distance_to_center']:.4f} m (rho {w['inflated_radius']:.4f} m)"
                if "distance_to_center" in w
                else f"  signed distance {w.get('signed_distance', float('nan')):.4f} m"
            ),
        ]
    hist = doc["histogram"]
    if hist is not None:
        lines.append("  violation fraction by angle(p - c, R e3) [deg]:")
        edges = hist["edges_deg"]
        for k, (n, nv, f) in enumerate(
            zip(hist["counts"], hist["violations"], hist["fraction"], strict=True)
        ):
            if n:
                lines.append(
                    f"    [{edges[k]:5.0f}, {edges[k + 1]:5.0f})  {n:7d} samples  {nv:6d} fail"
                    f"  {f * pct:6.2f}%"
                )
    fz = doc["falsified"]
    if fz is None:
        lines.append("  falsifier: not run (turned off, or every sampled margin is +inf)")
    else:
        word = "lower than" if fz["improved"] else "not below"
        lines.append(
            f"  falsifier: {fz['starts']} descents, {fz['evaluations']} evaluations: margin "
            f"{_fmt_margin(fz['margin'])} on row {fz['row']} ({word} the sampled worst), angle "
            f"{fz['angle_deg']:.2f} deg, tilt {fz['tilt_deg']:.2f} deg"
            + (f", b1 {fz['b1']:.2e}" if "b1" in fz else ", a half-space or shape row")
        )
    lines.append("  result: " + ("VIOLATED" if doc["violated"] else "no violation found"))
    return "\n".join(lines)


def _count(text: str) -> int:
    """A count written as an integer or in exponent form (``100000``, ``1e5``); the range is
    checked where it is used (a count that is not whole is refused here)."""
    try:
        return int(text)
    except ValueError:
        value = float(text)  # ValueError: argparse says "invalid _count value"
        if not (math.isfinite(value) and value == int(value)):
            raise ValueError(text) from None
        return int(value)


_count.__name__ = "count"  # argparse names the type in its message


def add_certify_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``tcbf-drake certify`` options to the argparse parser ``p``."""
    p.add_argument(
        "--scenario", default=None, help="scenario YAML (path or shipped name); default forest_demo"
    )
    p.add_argument(
        "--formulation",
        required=True,
        help=f"rows to certify: one of {sorted(CERTIFY_FORMULATIONS)}",
    )
    p.add_argument(
        "--samples",
        type=_count,
        default=20000,
        help=f"sampled states, at most {MAX_SAMPLES} (default 20000)",
    )
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument(
        "--input-set",
        default="rotor",
        help="rotor (the formulation's actuator polytope; default) or unbounded (R^m)",
    )
    p.add_argument(
        "--tilt-max", type=float, default=60.0, help="max sampled tilt [deg] (default 60)"
    )
    p.add_argument(
        "--speed-max", type=float, default=3.0, help="max sampled speed [m/s] (default 3)"
    )
    p.add_argument(
        "--rate-max", type=float, default=2.0, help="max sampled body rate [rad/s] (default 2)"
    )
    p.add_argument(
        "--near",
        type=float,
        default=0.0,
        help="sample b1 uniformly in [-near, near] m^2/s instead of on b1 = 0 (default 0)",
    )
    p.add_argument(
        "--pair-fraction",
        type=float,
        default=0.2,
        help="fraction of samples near two obstacles' shells (default 0.2)",
    )
    p.add_argument(
        "--rotor-floor",
        type=float,
        default=None,
        help="rotor floor fraction of hover (paper default 0: the plain rotor box; "
        "acceleration default: the scenario's filter.rotor_floor)",
    )
    p.add_argument(
        "--include-unsafe",
        action="store_true",
        help="keep samples inside another obstacle's unsafe set (default: reject them)",
    )
    p.add_argument(
        "--falsify-starts", type=int, default=5, help="falsifier descents (0: off; default 5)"
    )
    p.add_argument(
        "--falsify-evals", type=int, default=400, help="evaluations per descent (default 400)"
    )
    p.add_argument(
        "--require-joint",
        action="store_true",
        help="also exit 1 when the rows are jointly infeasible somewhere",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead")


def run_certify_command(args) -> int:
    """Entry point of ``tcbf-drake certify``: 0 no violation, 1 violation, 2 bad input."""
    try:
        scenario = load_scenario(
            default_scenario_path() if args.scenario is None else args.scenario
        )
        if not 1 <= args.samples <= MAX_SAMPLES:
            raise ValueError(
                f"--samples: samples must be an integer >= 1 and at most {MAX_SAMPLES}, got "
                f"{args.samples}"
            )
        if args.falsify_starts < 0 or args.falsify_evals < 1:
            raise ValueError(
                "--falsify-starts must be >= 0 and --falsify-evals >= 1, got "
                f"{args.falsify_starts} and {args.falsify_evals}"
            )
        report, doc = certify(
            scenario,
            args.formulation,
            input_set=args.input_set,
            samples=args.samples,
            seed=args.seed,
            tilt_max_deg=args.tilt_max,
            speed_max=args.speed_max,
            rate_max=args.rate_max,
            near=args.near,
            pair_fraction=args.pair_fraction,
            rotor_floor=args.rotor_floor,
            safe_only=not args.include_unsafe,
            falsify_starts=args.falsify_starts,
            falsify_evals=args.falsify_evals,
        )
    except (ScenarioError, ValueError, TypeError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"tcbf-drake certify: error: {cut(str(msg), MESSAGE_LIMIT)}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(doc, allow_nan=False))
    else:
        print(format_report(doc))
    failed = report.violated or (args.require_joint and report.joint_violations > 0)
    return 1 if failed else 0
