"""The braking-distance barrier of Σ1 (the 3D double integrator) under *bounded* acceleration,
for spheres and half-spaces, and its rows on the abstract input: the Σ1 half of the ``braking``
formulation (:mod:`tcbf_drake.safety.braking`).

**Barrier.** For an obstacle ``i`` with signed distance ``s_i(p)`` to its inflated surface and
outward unit normal ``n_i = ∇s_i`` (a sphere: ``s = ‖p − c‖ − ρ``, ``n = (p − c)/‖p − c‖``; a
half-space ``{nᵀp ≤ o}`` kept outside: ``s = nᵀp − o``, ``n`` constant), the normal speed
``v_n = n_i·v`` and the approach speed ``q = max(0, −v_n)``,

    b1_i(p, v) = s_i(p) − q² / (2 a_b),                                          (B1)

the distance left minus the braking distance at the budget ``a_b`` [m/s²]: the form of Wang,
Ames and Egerstedt (2017) without their square root (so ``b1`` is C¹ everywhere outside the
obstacle's centre; ``q²`` is C¹ in ``v``). With ``κ_i = (‖v‖² − v_n²)/‖p − c‖ ≥ 0`` for a
sphere (``v·ṅ``, the curvature term) and ``κ_i = 0`` for a half-space, along ``v̇ = a``

    ḃ1_i = v_n + (q / a_b)(n_i·a + κ_i).                                           (B2)

**Validity under the input bound (Definition 1 on a bounded set).** If the input set contains
the ball ``‖a‖ ≤ a_b``, then ``a = a_b n_i`` gives ``ḃ1_i = v_n + q + q κ_i/a_b ≥ 0`` (for
``v_n < 0`` the first two cancel, else ``q = 0``), so ``sup_a ḃ1_i ≥ 0 ≥ −α(b1_i)`` on
``{b1_i ≥ 0}``: each ``b1_i`` is a valid CBF for Σ1 with the *bounded* input, not only with
``a ∈ R³`` as the exponential sphere CBF of Sec. 4.2. (This is what the paper's Assumption 1
takes for granted of ``b1``; the exponential CBF ``2 d·v + k(‖d‖² − ρ²)`` is not valid under a
bound: at speed its set cannot be kept with finite braking.)

**Rows.** The CBF condition ``ḃ1_i ≥ −k b1_i`` (linear ``α``, standard sign) multiplied by
``a_b``, tightened by ``ε`` [m/s²] for an input that is realised with an error ``‖e_a‖ ≤ ε``
(``∇_a ḃ1_i · e_a ≥ −(q/a_b) ε``):

    A_i = q n_iᵀ,     b_i = −a_b (k b1_i + v_n) − q κ_i + q ε.                      (B3)

Where ``q = 0`` the row is ``0 ≥ −a_b (k b1_i + v_n)``, which holds on ``{b1 ≥ 0}`` (the vehicle
is not approaching). Every single row is feasible over an input set that contains the ball of
radius ``a_b + ε`` (``a = (a_b + ε) n_i``); the builder checks that the thrust-vector set does.

**Where this sits in the paper.** ``Π(x2) = (p, v)``, ``V̄ = 0``, ``φ(0) = 0``, so
``b2 = b1 ∘ Π`` (eq. 8), and the dynamics mismatch of Definition 4 is ``δ = (0, e_a)``, the
realised minus the commanded acceleration. *Deviation from the paper*: H2 of Assumption 1
(``|∇b1ᵀδ| ≤ γ(V̄)``) is replaced by ``‖e_a‖ ≤ ε`` on the ticks where a row is active, which the
formulation's own realisation (:mod:`tcbf_drake.safety.braking`) makes hold at the tick along
the normals it can, and which is measured in flight (``realisation_error``).
"""

from __future__ import annotations

import numpy as np


class BrakingBarrier:
    """The braking-distance barriers (B1) of spheres and half-spaces and their rows (B3).

    Args:
        centers: (N, 3) sphere centres [m].  radii: (N,) inflated radii ``ρ_i`` [m] (> 0).
        normals: (P, 3) outward unit normals of the kept half-spaces ``nᵀp ≥ o`` (or ``None``).
        offsets: (P,) their offsets ``o`` [m] (the inflation already included).
        a_brake: the braking budget ``a_b`` [m/s²] (> 0).
        k: the class-K gain of ``α(s) = k s`` [1/s] (> 0).
        epsilon: ``ε`` [m/s²] ≥ 0, the realisation bound compensated in the rows.

    The rows are ordered spheres first, then half-spaces.
    """

    def __init__(self, centers, radii, normals=None, offsets=None, *, a_brake, k, epsilon=0.0):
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
        for name, value in (("a_brake", a_brake), ("k", k)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"BrakingBarrier: {name} must be finite and > 0, got {value}")
        if not (np.isfinite(epsilon) and epsilon >= 0):
            raise ValueError(f"BrakingBarrier: epsilon must be finite and >= 0, got {epsilon}")
        self.centers, self.radii = c, r
        self.normals, self.offsets = n, o
        self.a_brake, self.k, self.epsilon = float(a_brake), float(k), float(epsilon)

    @property
    def num_spheres(self) -> int:
        return len(self.radii)

    @property
    def num_rows(self) -> int:
        return len(self.radii) + len(self.offsets)

    def geometry(self, p, v):
        """``(s, n, v_n, κ)`` per row at ``(p, v)``: signed distance [m], unit normal (rows, 3),
        normal speed [m/s], curvature term ``κ`` [m/s²] (B2)."""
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
        vn = np.concatenate([vn_s, self.normals @ v])
        kappa = np.concatenate([kappa_s, np.zeros(len(self.offsets))])
        return s, n, vn, kappa

    def value(self, p, v):
        """``b1_i`` (B1) [m] per row."""
        s, _, vn, _ = self.geometry(p, v)
        q = np.maximum(0.0, -vn)
        return s - q * q / (2.0 * self.a_brake)

    def rows(self, p, v, epsilon=None):
        """``(A, b, b1)`` of (B3) on the acceleration ``a`` [m/s²]: ``A`` (rows, 3), ``b``,
        ``b1`` (rows,); ``epsilon`` overrides the barrier's ``ε``."""
        eps = self.epsilon if epsilon is None else float(epsilon)
        s, n, vn, kappa = self.geometry(p, v)
        q = np.maximum(0.0, -vn)
        b1 = s - q * q / (2.0 * self.a_brake)
        A = q[:, None] * n
        b = -self.a_brake * (self.k * b1 + vn) - q * kappa + q * eps
        return A, b, b1

    def time_derivative(self, p, v, a):
        """``ḃ1_i`` (B2) along ``v̇ = a`` [m/s] (the reference the rows are tested against)."""
        s, n, vn, kappa = self.geometry(p, v)
        q = np.maximum(0.0, -vn)
        return vn + (q / self.a_brake) * (n @ np.asarray(a, dtype=float) + kappa)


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
