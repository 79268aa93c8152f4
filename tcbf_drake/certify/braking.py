"""The ``braking`` formulation's certify problems: its rows (B3) sampled on their own level
sets in closed form (every shape, the floor and the box's faces), and a fleet's pair of
vehicles (:func:`braking_fleet_rows`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from tcbf_drake.certify.problem import CertifyProblem, _check_input_set
from tcbf_drake.certify.sampling import _MAX_ROUNDS, _draw, _unit_vectors, body_z_angle_deg
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.params import QuadrotorParams
from tcbf_drake.scenario import Scenario


def _braking_form(scenario: Scenario, params: QuadrotorParams, rotor_floor=None):
    """``(form, rows)``: the braking formulation of ``scenario`` as the filter builds it (its
    thrust floor ``rotor_floor`` if given) and ``rows(x) -> (A, b)``."""
    from tcbf_drake.factories import make_braking

    sc = dataclasses.replace(scenario, filter=dataclasses.replace(scenario.filter))
    if rotor_floor is not None:
        sc.filter.braking = dataclasses.replace(sc.filter.braking, thrust_floor=float(rotor_floor))
    form = make_braking(sc, params)

    def rows(x):
        A, b, _ = form.rows(np.asarray(x, dtype=float))
        return A, b

    return form, rows


def braking_rows(scenario: Scenario, params: QuadrotorParams, input_set: str, *, rotor_floor=None):
    """:class:`~tcbf_drake.certify.problem.CertifyProblem` of the braking formulation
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
    """:class:`~tcbf_drake.certify.problem.CertifyProblem` of one vehicle of a fleet (the braking
    formulation, the only one a fleet flies): every row its filter has, the world's (B3), one pair
    row (R2 of :class:`~tcbf_drake.core.braking.ReciprocalPairs`) against a partner and the fleet's
    speed limit, on its acceleration over its thrust-vector set.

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
