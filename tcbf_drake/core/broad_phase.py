"""A broad phase for the braking rows: which obstacles can matter at a tick, found in a uniform
grid, so that a tick's cost grows with the obstacles near the vehicle, not with all of them.

**Which rows can matter.** A braking row (B3) of :mod:`tcbf_drake.core.braking`,
``G n·a ≥ −a_b(k b1 − u) − Gκ + Gε``, is met by *every* acceleration with ``‖a‖ ≤ a_r`` when
``b1 ≥ B* = (w + G(w)(ε + a_r)/a_b)/k``, where ``w = ‖v‖ + v_o,max`` bounds the approach speed
``u`` (``v_o,max``: the fastest obstacle) and ``G`` increases with ``u`` (``κ ≥ 0``). Since
``b1 ≥ s − D(w)`` (``D`` the stopping distance, increasing), a row is met by every such ``a``
once its signed distance ``s ≥ S = D(w) + B*``. A bounded obstacle with bounding sphere
``(c, r)`` has ``s ≥ ‖p − c‖ − r``: it is a *candidate* when ``‖p − c‖ − r < S``
(half-spaces and moving obstacles are checked one by one, the static bounded ones through the
grid). The other rows
cannot change the QP's solution, its feasibility test or the owned thrust (whose rows need
``a_r > g + ‖d̂‖``) as long as every acceleration the tick compares has ``‖a‖ ≤ a_r``; the tick
checks that and takes every row when it does not hold. Their ``b1`` is reported as the lower
bound ``B*`` (exact for the candidates): a pure function of the state, so the compiled and the
Python tick agree.

**The grid.** The static bounded obstacles' centres are bucketed into cubic cells of side
``cell`` [m] (compressed rows: ``start[c]..start[c+1]`` index ``items``); a query visits the
cells of the cube of half side ``S + r_max`` around ``p`` and tests each obstacle there. Its
result equals the brute-force test of every obstacle (tested).
"""

from __future__ import annotations

import math

import numpy as np

from tcbf_drake.kernels import _jit


@_jit
def stopping(u, sigma, a_b, tr):
    """``(D, G)`` of the approach speed ``u`` [m/s] (:mod:`tcbf_drake.core.braking`): the
    stopping distance ``D = τ_r Q + Q²/(2 a_b)`` [m] of the smooth speed
    ``Q = ½(u + √(u² + σ²))`` and ``G = a_b dD/du`` [m/s], both increasing in ``u``."""
    r = math.sqrt(u * u + sigma * sigma)
    Q = 0.5 * (u + r)
    return tr * Q + Q * Q / (2.0 * a_b), (Q + a_b * tr) * Q / r


@_jit
def reach(speed, a_b, k, eps, sigma, tr, a_r):
    """``(S, B*)`` [m] of the module docstring for the speed bound ``w = speed`` [m/s]."""
    D, G = stopping(speed, sigma, a_b, tr)
    bstar = (speed + G * (eps + a_r) / a_b) / k
    return D + bstar, bstar


@_jit
def candidates(p, S, gf, gi, mc, out):
    """Fill ``out`` with the sorted rows that may matter at ``p`` (module docstring) and return
    their number: the grid's items within ``S``, every row of the always-checked ones
    (half-spaces), and the moving obstacles whose bounding spheres (centres ``mc`` (M, 3) now,
    from the caller) come within ``S``. ``gf, gi``: :meth:`ObstacleGrid.kernel_data`."""
    nx, ny, nz = gi[0], gi[1], gi[2]
    n_cells, n_items, n_always, n_moving = gi[3], gi[4], gi[5], gi[6]
    o_start = 7
    o_items = o_start + n_cells + 1
    o_always = o_items + n_items
    o_moving = o_always + n_always
    cell, r_max = gf[3], gf[4]
    o_ic = 5
    o_ir = o_ic + 3 * n_items
    o_mr = o_ir + n_items
    n = 0
    reachm = S + r_max
    lo0 = max(0, int(math.floor((p[0] - reachm - gf[0]) / cell)))
    lo1 = max(0, int(math.floor((p[1] - reachm - gf[1]) / cell)))
    lo2 = max(0, int(math.floor((p[2] - reachm - gf[2]) / cell)))
    hi0 = min(nx - 1, int(math.floor((p[0] + reachm - gf[0]) / cell)))
    hi1 = min(ny - 1, int(math.floor((p[1] + reachm - gf[1]) / cell)))
    hi2 = min(nz - 1, int(math.floor((p[2] + reachm - gf[2]) / cell)))
    for i0 in range(lo0, hi0 + 1):
        for i1 in range(lo1, hi1 + 1):
            base = (i0 * ny + i1) * nz
            for c in range(base + lo2, base + hi2 + 1):
                for j in range(gi[o_start + c], gi[o_start + c + 1]):
                    k = o_ic + 3 * j
                    d0, d1, d2 = p[0] - gf[k], p[1] - gf[k + 1], p[2] - gf[k + 2]
                    lim = S + gf[o_ir + j]
                    if lim > 0.0 and d0 * d0 + d1 * d1 + d2 * d2 < lim * lim:
                        out[n] = gi[o_items + j]
                        n += 1
    for j in range(n_always):
        out[n] = gi[o_always + j]
        n += 1
    for j in range(n_moving):
        d0, d1, d2 = p[0] - mc[j, 0], p[1] - mc[j, 1], p[2] - mc[j, 2]
        lim = S + gf[o_mr + j]
        if lim > 0.0 and d0 * d0 + d1 * d1 + d2 * d2 < lim * lim:
            out[n] = gi[o_moving + j]
            n += 1
    out[:n].sort()
    return n


@_jit
def moving_rows(gi):
    """The rows of the moving obstacles in :meth:`ObstacleGrid.kernel_data`'s integers."""
    start = 7 + gi[3] + 1 + gi[4] + gi[5]
    return gi[start : start + gi[6]]


class ObstacleGrid:
    """The broad phase's grid over static bounded obstacles (module docstring).

    Args:
        centers: (M, 3) bounding-sphere centres [m].  radii: (M,) their radii [m] (the
            inflation included).  rows: (M,) the rows they stand for.
        always: the rows checked at every tick (half-spaces).
        moving: the rows of moving obstacles (their bounding spheres move; radii
            ``moving_radii``).
        cell: the grid's cell side [m] (default: from the obstacles' spread, at least 1 m).
    """

    def __init__(self, centers, radii, rows, always=(), moving=(), moving_radii=(), cell=None):
        ic = np.asarray(centers, dtype=float).reshape(-1, 3)
        ir = np.asarray(radii, dtype=float).reshape(-1)
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        self.always = np.asarray(always, dtype=np.int64).reshape(-1)
        self.moving = np.asarray(moving, dtype=np.int64).reshape(-1)
        self.moving_radii = np.asarray(moving_radii, dtype=float).reshape(-1)
        if len(ic):
            lo, hi = ic.min(axis=0), ic.max(axis=0)
        else:
            lo = hi = np.zeros(3)
        if cell is None:
            cell = max(1.0, float(np.max(hi - lo)) / 64.0)
        self.cell = float(cell)
        self.origin = lo - 1e-9
        self.dims = np.maximum(1, np.floor((hi - self.origin) / self.cell).astype(np.int64) + 1)
        idx = np.floor((ic - self.origin) / self.cell).astype(np.int64)
        flat = (idx[:, 0] * self.dims[1] + idx[:, 1]) * self.dims[2] + idx[:, 2]
        order = np.argsort(flat, kind="stable")
        self.items, self.item_centers, self.item_radii = rows[order], ic[order], ir[order]
        counts = np.bincount(flat, minlength=int(np.prod(self.dims)))
        self.start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.r_max = float(ir.max()) if len(ir) else 0.0
        self.size = len(rows) + len(self.always) + len(self.moving)
        self._packed = None  # kernel_data(), built once

    def kernel_data(self) -> tuple:
        """``(gf, gi)``, the two arrays :func:`candidates` takes: the floats ``[origin (3),
        cell, r_max, item centres (3 M), item radii (M), moving radii]`` and the integers
        ``[nx, ny, nz, cells, M, always, moving, start (cells + 1), items (M), always rows,
        moving rows]`` (two arrays: each argument of a compiled call costs its unboxing)."""
        if self._packed is not None:
            return self._packed
        gf = np.concatenate(
            [
                self.origin,
                [self.cell, self.r_max],
                self.item_centers.reshape(-1),
                self.item_radii,
                self.moving_radii,
            ]
        )
        gi = np.concatenate([self.dims, [len(self.start) - 1, len(self.items), len(self.always),
                             len(self.moving)], self.start, self.items, self.always,
                             self.moving]).astype(np.int64)  # fmt: skip
        self._packed = (np.ascontiguousarray(gf, dtype=float), np.ascontiguousarray(gi))
        return self._packed

    def query(self, p, S, moving_centers=None) -> np.ndarray:
        """The candidate rows at ``p`` for the reach ``S`` (``moving_centers``: (M, 3) the moving
        obstacles' centres now)."""
        out = np.empty(self.size, dtype=np.int64)
        mc = np.zeros((len(self.moving), 3)) if moving_centers is None else moving_centers
        n = candidates(np.asarray(p, dtype=float), float(S), *self.kernel_data(),
                       np.ascontiguousarray(mc, dtype=float), out)  # fmt: skip
        return out[:n].copy()
