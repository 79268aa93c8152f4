"""The ``backstep`` formulation's certify problem: the backstepped barrier ``b3``
(:mod:`tcbf_drake.core.backstep`) on the extended state ``(x2, f)``, sampled on ``b3_i = 0``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tcbf_drake.certify.problem import CertifyProblem, _check_input_set
from tcbf_drake.certify.sampling import (
    _MAX_ROUNDS,
    _level_radius,
    _perturbed_attitude,
    body_z_angle_deg,
    sample_states,
)
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams
from tcbf_drake.scenario import Scenario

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
    """:class:`~tcbf_drake.certify.problem.CertifyProblem` of the backstep formulation
    (:class:`~tcbf_drake.safety.formulations.BackstepFormulation` as the filter builds it).

    States are extended, ``x = (x2, f)`` (19). The rows are the filter's, on ``u2 = (f, M)``
    with ``ḟ = (f − f_prev)/Δt`` from ``f_prev = x[18]`` (``Δt`` the filter's tick), i.e.
    Definition 1 for the dynamically extended system with ``(ḟ, M)`` ranging over what one tick
    can reach inside the input set: ``rotor`` = the rotor box with the scenario's
    ``filter.rotor_floor`` (or ``rotor_floor``), ``unbounded`` = ``R^4`` (unbounded ``(ḟ, M)``).

    Samples: :func:`~tcbf_drake.certify.sampling.sample_states` draws ``(n, v, R, Ω)``; ``f`` is
    uniform in :data:`BACKSTEP_THRUST_BOX` ``· m g``; then ``p = c_i + r n`` is moved along the ray
    to the level set ``b3_i = 0`` (bisection; ``b3_i ≤ b1_i = 0`` where the sampler put it). With
    ``safe_only`` a sample must have ``b3_j ≥ −1e-9`` for the other obstacles.
    """
    from tcbf_drake.factories import make_formulation, make_transfer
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
