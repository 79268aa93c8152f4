"""The braking-distance barrier of Σ1 (the 3D double integrator) under *bounded* acceleration,
for spheres, half-spaces and the convex shapes of :mod:`tcbf_drake.core.shapes` (boxes,
cylinders, capsules, ellipsoids, half-spaces; static or moving), and its rows on the abstract
input: the Σ1 half of the ``braking`` formulation (:mod:`tcbf_drake.safety.braking`).

**Barrier.** For an obstacle ``i`` with signed distance ``s_i(p)`` to its inflated surface and
outward unit normal ``n_i = ∇s_i`` (a sphere: ``s = ‖p − c‖ − ρ``, ``n = (p − c)/‖p − c‖``; a
half-space ``{nᵀp ≤ o}`` kept outside: ``s = nᵀp − o``, ``n`` constant; any other convex shape:
its signed distance, :mod:`tcbf_drake.core.shapes`), the approach speed ``u_i = −n_i·v`` (for a
moving shape, of the relative velocity ``v − v_o``) and its smooth positive part
``Q_i = ½(u_i + √(u_i² + σ²)) ≥ max(0, u_i)`` (``σ`` [m/s] a small smoothing speed),

    b1_i(p, v) = s_i(p) − D(u_i),    D(u) = τ_r Q + Q² / (2 a_b),                       (B1)

the distance left minus the stopping distance: the distance ``τ_r Q`` covered during the
reaction time ``τ_r`` [s] and the braking distance at the budget ``a_b`` [m/s²]. For
``σ = τ_r = 0`` it is the form of Wang, Ames and Egerstedt (2017) without their square root.
``b1`` is smooth, and more conservative than its ``σ = 0`` form by ``τ_r σ/2 + σ²/(8 a_b)`` at
rest and by less than ``τ_r σ/2 + σ²/(4 a_b)`` anywhere (``Q − max(0, u) ≤ σ/2`` and
``Q² − max(0, u)² < σ²/2``): 13.3 mm with the defaults, 3.3 mm with ``τ_r = 0``.

*Why the reaction time.* Σ1's input ``a`` is realised by Σ2's thrust vector, whose direction
follows the command only through the attitude loop. Without ``τ_r`` the row lets a vehicle at
rest on ``b1 ≈ 0`` accelerate toward the obstacle (its coefficient ``G`` is ``σ/4`` there);
when the row then tightens, the thrust must turn around, and during that turn the realised
acceleration still points at the obstacle (measured, ``τ_r = 0``: a vehicle held between two
boxes by a nominal that kept pushing had ``‖e_a‖ ≈ 5 m/s²`` for 0.1 s and entered the inflated
set by 3.4 cm). With ``τ_r`` the row's coefficient at rest is ``(σ/2 + a_b τ_r)/2``, so the
acceleration toward the obstacle it allows at ``b1`` is ``~2 k b1/τ_r``, and the barrier reserves
the distance covered while the thrust turns (the same flight: +0.046 m with ``τ_r = 0.1 s``).
The smoothing is
not cosmetic: with ``max(0, u)`` the gradient of ``b1`` in ``v`` vanishes at rest, so a row has
no authority over ``a`` exactly where the vehicle sits on the boundary, and a 500 Hz filter
chatters there between "no constraint" and "brake at ``a_b``" (measured: a vehicle stopped in a
wedge of three spheres was pushed 0.9 m into one). With
``G_i = a_b D'(u_i) = (Q_i + a_b τ_r) Q'_i``, ``Q' = dQ/du = Q/√(u² + σ²)``, and the
curvature term ``κ_i = (‖v‖² − (n_i·v)²)/‖p − c‖ ≥ 0`` of a sphere (``v·ṅ``; 0 for a
half-space; for the other shapes ``(v − v_o)ᵀ H (v − v_o)``, (S1) of
:mod:`tcbf_drake.core.shapes`), along ``v̇ = a``

    ḃ1_i = −u_i + (G_i / a_b)(n_i·a + κ_i).                                         (B2)

**Validity under the input bound (Definition 1 on a bounded set).** ``G_i ≥ Q_i Q'_i ≥ u_i``
for every ``u_i`` (``Q² − u r = ¼(r − u)² ≥ 0`` with ``r = √(u² + σ²)``). So if the input set
contains the ball ``‖a‖ ≤ a_b``, then ``a = a_b n_i`` gives ``ḃ1_i ≥ −u_i + G_i ≥ 0 ≥ −α(b1_i)``
on ``{b1_i ≥ 0}``: each ``b1_i`` is a valid CBF for Σ1 with the *bounded* input. The exponential
sphere CBF of Sec. 4.2, ``2 d·v + k(‖d‖² − ρ²)``, is valid only for ``a ∈ R³``: at speed its
condition asks for more braking than any bounded input has, which is what the paper's
Assumption 1 takes for granted and the rotor limits do not give. *Not guaranteed*: that the
rows of several obstacles hold together (two obstacles faced at once can each ask for braking
toward the other); the filter's slack stage reports such ticks, and README counts them.

**Rows.** The CBF condition ``ḃ1_i ≥ −k b1_i`` (linear ``α``, the standard sign: *deviation from
the paper's text*, whose proof of Lemma 1 drops the minus) multiplied by ``a_b``, tightened by
``ε`` [m/s²] for an input realised with an error ``‖e_a‖ ≤ ε`` (``∇_a ḃ1_i · e_a ≥ −G_i ε/a_b``):

    A_i = G_i n_iᵀ,     b_i = −a_b (k b1_i − u_i) − G_i κ_i + G_i ε.                   (B3)

Each row is feasible on its own over an input set that contains the ball of radius ``a_b + ε``
(``a = (a_b + ε) n_i``); the builder checks that the thrust-vector set does
(:class:`~tcbf_drake.safety.braking.BrakingFormulation`).

**Where this sits in the paper.** ``Π(x2) = (p, v)``, ``V̄ = 0``, ``φ(0) = 0``, so
``b2 = b1 ∘ Π`` (eq. 8), and the dynamics mismatch of Definition 4 is ``δ = (0, e_a)``, the
realised minus the commanded acceleration. *Deviation from the paper*: H2 of Assumption 1
(``|∇b1ᵀδ| ≤ γ(V̄)``) is replaced by ``‖e_a‖ ≤ ε`` on the ticks where a row is active, and Σ1's
input is bounded (Definition 1 on the ball, not on R³). The formulation's own realisation
keeps the command trackable by its attitude loop; the error is measured in flight
(``realisation_error``), not proven.
"""

from __future__ import annotations

import numpy as np

from tcbf_drake.core.broad_phase import ObstacleGrid, reach
from tcbf_drake.core.shapes import ShapeSet


class BrakingBarrier:
    """The braking-distance barriers (B1) of spheres and half-spaces and their rows (B3).

    Args:
        centers: (N, 3) sphere centres [m].  radii: (N,) inflated radii ``ρ_i`` [m] (> 0).
        normals: (P, 3) outward unit normals of the kept half-spaces ``nᵀp ≥ o`` (or ``None``).
        offsets: (P,) their offsets ``o`` [m] (the inflation already included).
        shapes: a :class:`~tcbf_drake.core.shapes.ShapeSet` (its inflation included) of the
            other obstacles, static or moving (or ``None``).
        reach_accel: ``a_r`` [m/s²] > 0 turns the broad phase of
            :mod:`tcbf_drake.core.broad_phase` on: the rows of obstacles farther than the reach
            ``S`` report ``b1`` as its lower bound ``B*`` (:meth:`candidates`); 0: off.
        a_brake: the braking budget ``a_b`` [m/s²] (> 0).
        k: the class-K gain of ``α(s) = k s`` [1/s] (> 0).
        epsilon: ``ε`` [m/s²] ≥ 0, the realisation bound compensated in the rows.
        sigma: ``σ`` [m/s] > 0, the smoothing speed of ``Q``.
        reaction: ``τ_r`` [s] ≥ 0, the reaction time of (B1): the distance ``τ_r Q`` travelled
            while the realisation turns the thrust toward the braking direction.

    The rows are ordered spheres first, then half-spaces, then shapes. ``t`` [s] (the
    methods' last argument) is the time the moving shapes are at.
    """

    def __init__(
        self, centers, radii, normals=None, offsets=None, *, a_brake, k, epsilon=0.0, sigma=0.2,
        shapes=None, reach_accel=0.0, reaction=0.0,
    ):  # fmt: skip
        c = np.asarray(centers, dtype=float).reshape(-1, 3)
        r = np.asarray(radii, dtype=float).reshape(-1)
        if len(r) != len(c):
            raise ValueError(f"BrakingBarrier: {len(c)} centres but {len(r)} radii")
        if len(r) and not (np.all(np.isfinite(c)) and np.all(np.isfinite(r)) and np.all(r > 0)):
            raise ValueError("BrakingBarrier: centres must be finite and radii finite and > 0")
        n = np.zeros((0, 3)) if normals is None else np.asarray(normals, dtype=float)
        n = n.reshape(-1, 3)
        o = np.zeros(0) if offsets is None else np.asarray(offsets, dtype=float).reshape(-1)
        if len(n) != len(o):
            raise ValueError(f"BrakingBarrier: {len(n)} normals but {len(o)} offsets")
        if len(n) and not (
            np.all(np.isfinite(n))
            and np.all(np.isfinite(o))
            and np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
        ):
            raise ValueError("BrakingBarrier: half-space normals must be finite unit vectors")
        for name, value in (("a_brake", a_brake), ("k", k), ("sigma", sigma)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"BrakingBarrier: {name} must be finite and > 0, got {value}")
        if not (np.isfinite(epsilon) and epsilon >= 0):
            raise ValueError(f"BrakingBarrier: epsilon must be finite and >= 0, got {epsilon}")
        if not (np.isfinite(reaction) and reaction >= 0):
            raise ValueError(f"BrakingBarrier: reaction must be finite and >= 0, got {reaction}")
        self.reaction = float(reaction)
        self.centers, self.radii = c, r
        self.normals, self.offsets = n, o
        self.a_brake, self.k, self.epsilon = float(a_brake), float(k), float(epsilon)
        self.sigma = float(sigma)
        if shapes is None:
            shapes = ShapeSet.empty()
        self.shapes = shapes
        if not (np.isfinite(reach_accel) and reach_accel >= 0):
            raise ValueError(
                f"BrakingBarrier: reach_accel must be finite and >= 0, got {reach_accel}"
            )
        self.reach_accel = float(reach_accel)
        self.grid = self._grid() if self.reach_accel > 0 else None
        self.obstacle_speed = shapes.max_speed()

    def _grid(self):
        """The broad phase's :class:`~tcbf_drake.core.broad_phase.ObstacleGrid`: the spheres
        and the static bounded shapes in the grid, the half-spaces always, the moving shapes
        one by one."""
        N, P, sh = len(self.radii), len(self.offsets), self.shapes
        bound = sh.bound_radii()
        moving = sh.moving_mask()
        static = np.flatnonzero(~moving & np.isfinite(bound))
        planes = np.flatnonzero(~np.isfinite(bound))
        mov = np.flatnonzero(moving & np.isfinite(bound))
        return ObstacleGrid(
            np.vstack([self.centers, sh.centers[static]]),
            np.concatenate([self.radii, bound[static]]),
            np.concatenate([np.arange(N), N + P + static]),
            always=np.concatenate([N + np.arange(P), N + P + planes]),
            moving=N + P + mov,
            moving_radii=bound[mov],
        )

    def candidates(self, p, v, t=0.0):
        """``(rows, B*)``: the sorted rows that may matter at ``(p, v, t)`` under the broad
        phase, and the lower bound ``B*`` of every other row's ``b1``
        (:mod:`tcbf_drake.core.broad_phase`); every row and ``inf`` with it off."""
        if self.grid is None:
            return np.arange(self.num_rows), np.inf
        speed = float(np.linalg.norm(v)) + self.obstacle_speed
        S, bstar = reach(
            speed, self.a_brake, self.k, self.epsilon, self.sigma, self.reaction, self.reach_accel
        )
        N, P = len(self.radii), len(self.offsets)
        mc = self.shapes.center_at(t, self.grid.moving - N - P)
        return self.grid.query(p, S, mc), bstar

    @property
    def num_spheres(self) -> int:
        return len(self.radii)

    @property
    def num_rows(self) -> int:
        return len(self.radii) + len(self.offsets) + len(self.shapes)

    @property
    def time_varying(self) -> bool:
        """Whether the rows depend on time (a shape moves)."""
        return self.shapes.moving

    def geometry(self, p, v, t=0.0):
        """``(s, n, u, κ)`` per row at ``(p, v)``: signed distance [m], unit normal (rows, 3),
        approach speed ``u = −n·v`` [m/s], curvature term ``κ`` [m/s²] (B2)."""
        p, v = np.asarray(p, dtype=float), np.asarray(v, dtype=float)
        d = p - self.centers
        nd = np.sqrt(np.einsum("ij,ij->i", d, d))
        safe = np.where(nd > 0.0, nd, 1.0)  # at a centre: any normal (the state is inside)
        ns = d / safe[:, None]
        ns[nd == 0.0] = (0.0, 0.0, 1.0)
        vn_s = ns @ v
        kappa_s = np.maximum(0.0, v @ v - vn_s * vn_s) / safe
        s = np.concatenate([nd - self.radii, self.normals @ p - self.offsets])
        n = np.vstack([ns, self.normals])
        u = -np.concatenate([vn_s, self.normals @ v])
        kappa = np.concatenate([kappa_s, np.zeros(len(self.offsets))])
        if len(self.shapes):
            s2, n2, u2, k2 = self.shapes.geometry(p, v, t)
            s, n = np.concatenate([s, s2]), np.vstack([n, n2])
            u, kappa = np.concatenate([u, u2]), np.concatenate([kappa, k2])
        return s, n, u, kappa

    def _smooth(self, u):
        """``(D, G)`` of the approach speed ``u`` (module docstring): the stopping distance
        ``D = τ_r Q + Q²/(2 a_b)`` [m] and ``G = a_b D'(u)`` [m/s]."""
        r = np.sqrt(u * u + self.sigma**2)
        Q = 0.5 * (u + r)
        return self.reaction * Q + Q * Q / (2.0 * self.a_brake), (
            Q + self.a_brake * self.reaction
        ) * Q / r

    def braking_distance(self, u):
        """``D(u) = τ_r Q + Q(u)²/(2 a_b)`` [m]: the signed distance at which a state
        approaching at ``u`` [m/s] lies on ``b1 = 0`` (what ``certify`` samples on)."""
        D, _ = self._smooth(np.asarray(u, dtype=float))
        return D

    def value(self, p, v, t=0.0):
        """``b1_i`` (B1) [m] per row."""
        s, _, u, _ = self.geometry(p, v, t)
        D, _ = self._smooth(u)
        return s - D

    def rows(self, p, v, epsilon=None, t=0.0):
        """``(A, b, b1)`` of (B3) on the acceleration ``a`` [m/s²]: ``A`` (rows, 3), ``b``,
        ``b1`` (rows,); ``epsilon`` overrides the barrier's ``ε``."""
        eps = self.epsilon if epsilon is None else float(epsilon)
        s, n, u, kappa = self.geometry(p, v, t)
        D, G = self._smooth(u)
        b1 = s - D
        A = G[:, None] * n
        b = -self.a_brake * (self.k * b1 - u) - G * kappa
        if eps:
            b = b + G * eps
        if self.grid is not None:  # the broad phase: far rows report their lower bound
            rows, bstar = self.candidates(p, v, t)
            far = np.ones(len(b1), dtype=bool)
            far[rows] = False
            b1 = np.where(far, bstar, b1)
        return A, b, b1

    def time_derivative(self, p, v, a, t=0.0):
        """``ḃ1_i`` (B2) along ``v̇ = a`` [m/s] (the reference the rows are tested against)."""
        _, n, u, kappa = self.geometry(p, v, t)
        _, G = self._smooth(u)
        return -u + (G / self.a_brake) * (n @ np.asarray(a, dtype=float) + kappa)


def bounds_half_spaces(lower, upper, inflation: float, keep_inside: bool = False):
    """``(normals, offsets)`` of the floor ``z ≥ lower_z + inflation`` and, with
    ``keep_inside``, the five other faces of the bounds box moved inward by ``inflation`` [m]."""
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    normals, offsets = [np.array([0.0, 0.0, 1.0])], [lo[2] + inflation]
    if keep_inside:
        for axis in range(3):
            e = np.zeros(3)
            e[axis] = 1.0
            if axis != 2:
                normals.append(e.copy())
                offsets.append(lo[axis] + inflation)
            normals.append(-e)
            offsets.append(-(hi[axis] - inflation))
    return np.array(normals), np.array(offsets)


class ReciprocalPairs:
    """The braking barrier (B1) between one vehicle and each of ``count`` others, each pair's
    condition shared half and half between its two vehicles (reciprocal, as Wang, Ames and
    Egerstedt 2017 split theirs): the Σ1 half of a fleet's inter-vehicle safety.

    **Barrier.** For vehicles ``i`` (this one, at ``(p, v)``) and ``j`` (at ``(p_j, v_j)``), with
    ``d = p − p_j``, ``n = d/‖d‖``, ``s = ‖d‖ − ρ`` (``ρ`` [m] the separation kept between the
    centres: both bodies and the margin), the relative approach speed ``u = −n·(v − v_j)`` and
    ``Q, D`` of (B1) at the *pair's* budget ``a_p = 2 a_b`` (both vehicles brake, each at
    ``a_b``): ``b_ij = s − τ_r Q − Q²/(2 a_p)``, symmetric in ``i, j``. Along ``v̇ = a``,
    ``v̇_j = a_j`` (B2 with the relative acceleration, ``κ = (‖v_r‖² − (n·v_r)²)/‖d‖``):

        ḃ_ij = −u + (G/a_p)(n·(a − a_j) + κ),    G = a_p D'(u) = (Q + a_p τ_r) Q'.       (R1)

    **The split.** ``ḃ_ij ≥ −k b_ij`` is ``G n·(a − a_j) ≥ −a_p (k b_ij − u) − G κ``. Vehicle ``i``
    takes half of the right-hand side on its own acceleration, and ``j`` the other half on its
    own (its normal is ``−n``, its row the same):

        A = G nᵀ,    b = ½ (−a_p (k b_ij − u) − G κ) + G ε.                               (R2)

    If both rows hold, their sum is the pair's CBF condition (tightened by ``ε`` on each side),
    whatever the two vehicles do otherwise; each vehicle solves its own QP. Each row is met by
    the vehicle's own braking ``a = (a_b + ε) n`` on ``{b_ij ≥ 0}``: there the right-hand side
    is at most ``a_b u + G ε ≤ (a_b + ε) G`` (``G ≥ u``, as in (B3)), so a pair row asks no more
    of the input set than an obstacle row does. *Not guaranteed*: that the other vehicle meets
    its half (a vehicle without this filter is a moving obstacle, not a partner), nor that a
    vehicle's rows hold together (its slack stage reports such ticks).

    Args:
        count: the number of other vehicles (rows).
        separation: ``ρ`` [m] > 0.
        a_brake, k, epsilon, sigma, reaction: as :class:`BrakingBarrier` (``a_brake`` is one
            vehicle's budget; the pair's is twice it).
    """

    def __init__(self, count, separation, *, a_brake, k, epsilon=0.0, sigma=0.2, reaction=0.0):
        if not (isinstance(count, int | np.integer) and count >= 0):
            raise ValueError(f"ReciprocalPairs: count must be an integer >= 0, got {count!r}")
        for name, value in (
            ("separation", separation), ("a_brake", a_brake), ("k", k), ("sigma", sigma)
        ):  # fmt: skip
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"ReciprocalPairs: {name} must be finite and > 0, got {value}")
        for name, value in (("epsilon", epsilon), ("reaction", reaction)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"ReciprocalPairs: {name} must be finite and >= 0, got {value}")
        self.count = int(count)
        self.separation = float(separation)
        self.a_brake, self.k, self.epsilon = float(a_brake), float(k), float(epsilon)
        self.sigma, self.reaction = float(sigma), float(reaction)
        self.a_pair = 2.0 * self.a_brake

    def geometry(self, p, v, P, V):
        """``(s, n, u, κ)`` per other vehicle (positions ``P``, velocities ``V``: (count, 3)):
        the signed distance to the separation [m], the unit normal from the other toward this
        one, the relative approach speed [m/s] and the curvature term [m/s²] of (R1)."""
        d = np.asarray(p, dtype=float) - np.asarray(P, dtype=float).reshape(-1, 3)
        vr = np.asarray(v, dtype=float) - np.asarray(V, dtype=float).reshape(-1, 3)
        nd = np.sqrt(np.einsum("ij,ij->i", d, d))
        safe = np.where(nd > 0.0, nd, 1.0)  # coincident: any normal (the pair has collided)
        n = d / safe[:, None]
        n[nd == 0.0] = (1.0, 0.0, 0.0)
        vn = np.einsum("ij,ij->i", n, vr)
        kappa = np.maximum(0.0, np.einsum("ij,ij->i", vr, vr) - vn * vn) / safe
        return nd - self.separation, n, -vn, kappa

    def _smooth(self, u):
        """``(D, G)`` of (R1) at the pair's budget ``a_p``."""
        r = np.sqrt(u * u + self.sigma**2)
        Q = 0.5 * (u + r)
        a = self.a_pair
        return self.reaction * Q + Q * Q / (2.0 * a), (Q + a * self.reaction) * Q / r

    def value(self, p, v, P, V):
        """``b_ij`` [m] per other vehicle."""
        s, _, u, _ = self.geometry(p, v, P, V)
        return s - self._smooth(u)[0]

    def rows(self, p, v, P, V):
        """``(A, b, b_ij)`` of (R2): this vehicle's half of each pair's condition, on its
        acceleration ``a`` [m/s²] (``A a ≥ b``)."""
        s, n, u, kappa = self.geometry(p, v, P, V)
        D, G = self._smooth(u)
        b1 = s - D
        A = G[:, None] * n
        b = 0.5 * (-self.a_pair * (self.k * b1 - u) - G * kappa) + G * self.epsilon
        return A, b, b1

    def time_derivative(self, p, v, a, P, V, A_other):
        """``ḃ_ij`` (R1) along ``v̇ = a``, ``v̇_j = A_other[j]`` [m/s] (the reference the rows
        are tested against)."""
        _, n, u, kappa = self.geometry(p, v, P, V)
        _, G = self._smooth(u)
        rel = np.asarray(a, dtype=float) - np.asarray(A_other, dtype=float).reshape(-1, 3)
        return -u + (G / self.a_pair) * (np.einsum("ij,ij->i", n, rel) + kappa)


def speed_limit_rows(v, limit, *, a_brake, k, epsilon=0.0):
    """``(A (1, 3), b (1,), b1 (1,))``: the speed limit ``‖v‖ ≤ limit`` [m/s] as a CBF row of
    Σ1 on ``a`` (a fleet's vehicles keep one: :class:`ReciprocalPairs`).

    ``b_v = (limit² − ‖v‖²)/(2 a_b)`` [m] (the distance braking at ``a_b`` takes from
    ``limit`` down to ``‖v‖``, so that it reads in the units of the other rows),
    ``ḃ_v = −v·a/a_b``; the condition ``ḃ_v ≥ −k b_v`` times ``a_b``, tightened by ``ε``:
    ``−vᵀ a ≥ −a_b k b_v + ε ‖v‖``. Met by braking along the velocity,
    ``a = −(a_b + ε) v/‖v‖``, on ``{b_v ≥ 0}``: a valid CBF under the same ball as (B3)."""
    v = np.asarray(v, dtype=float)
    b1 = (limit * limit - float(v @ v)) / (2.0 * a_brake)
    A = -v.reshape(1, 3)
    b = np.array([-a_brake * k * b1 + epsilon * float(np.sqrt(v @ v))])
    return A, b, np.array([b1])
