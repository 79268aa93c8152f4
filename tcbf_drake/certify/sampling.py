"""Quadrotor states on the zero level set of ``b1`` of the scenario's spheres (eq. (8) with
``V̄ = 0``, ``φ(0) = 0``) and near pairs of them, over a box of speeds, attitudes and body rates;
and the falsifier's move that keeps a state on that level set (:class:`LevelSetPerturbation`)."""

from __future__ import annotations

import math

import numpy as np

from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams
from tcbf_drake.scenario import Scenario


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
