"""The ``braking`` formulation's whole filter tick, compiled (Numba), beside its owner.

Reference form: :meth:`tcbf_drake.safety.filter.TcbfFilter._tick` with
:class:`tcbf_drake.safety.braking.BrakingFormulation` (its ``rows``, ``nominal``,
``adjust_nominal``, ``finish``, ``own_input``, ``fit_rotor_box``, ``envelope_rows``) and
:class:`tcbf_drake.core.braking.BrakingBarrier` (``rows``): the same operations in the same
order, so the results agree to rounding (tests/test_braking.py compares them tick by tick).
The kernel covers the common cases — the nominal passes, the one-half-space projection or the
exact hard stage solves the QP — and hands every other one (non-finite data, an absurd nominal,
the slack stage) to the general path by returning :data:`~tcbf_drake.kernels.TICK_GENERAL`.
"""

from __future__ import annotations

import math

import numpy as np

from tcbf_drake import kernels
from tcbf_drake.core.broad_phase import ObstacleGrid, candidates, moving_rows, reach, stopping
from tcbf_drake.core.shapes import ShapeSet, _center_at, shape_geometry_one
from tcbf_drake.kernels import (
    TICK_DONE,
    TICK_GENERAL,
    _e_R,
    _jit,
    acceleration_push,
    acceleration_telemetry,
    finite_with_rows,
    hard_stage,
    ldp_project,
    one_row,
)
from tcbf_drake.safety.backup import backup_input, backup_rollout


@_jit
def _mv(M, a0, a1, a2):
    """``M (a0, a1, a2)`` for a 3×3 ``M``, as a tuple."""
    return (
        M[0, 0] * a0 + M[0, 1] * a1 + M[0, 2] * a2,
        M[1, 0] * a0 + M[1, 1] * a1 + M[1, 2] * a2,
        M[2, 0] * a0 + M[2, 1] * a1 + M[2, 2] * a2,
    )


@_jit
def braking_rows_at(rows, n, x2, t, c, rho, pn, po, sf, si, pt, pp, pf, a_b, k, eps, sigma, tr, A,
                    b, b1):  # fmt: skip
    """Rows (B3) of :class:`~tcbf_drake.core.braking.BrakingBarrier` into ``A[:n], b[:n],
    b1[:n]``: row ``rows[j]`` in slot ``j`` (``rows = None``: row ``j``). Rows: spheres
    ``(c, rho)``, half-spaces ``(pn, po)``, then the shapes ``sf, si, pt, pp, pf``
    (:meth:`~tcbf_drake.core.shapes.ShapeSet.kernel_data`) at time ``t``. One loop with the row
    inline (a call per row cost 0.3 µs a row)."""
    vx, vy, vz = x2[3], x2[4], x2[5]
    vv = vx * vx + vy * vy + vz * vz
    N = c.shape[0]
    P = N + pn.shape[0]
    for slot in range(n):
        i = slot if rows is None else rows[slot]
        if i >= P:
            s, n0, n1, n2, u, kap = shape_geometry_one(
                i - P, x2[0:3], x2[3:6], t, sf, si, pt, pp, pf
            )
            vn = -u
        elif i < N:
            d0, d1, d2 = x2[0] - c[i, 0], x2[1] - c[i, 1], x2[2] - c[i, 2]
            nd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if nd > 0.0:
                n0, n1, n2 = d0 / nd, d1 / nd, d2 / nd
                safe = nd
            else:
                n0, n1, n2, safe = 0.0, 0.0, 1.0, 1.0
            vn = n0 * vx + n1 * vy + n2 * vz
            kap = max(0.0, vv - vn * vn) / safe
            s = nd - rho[i]
        else:
            j = i - N
            n0, n1, n2 = pn[j, 0], pn[j, 1], pn[j, 2]
            vn = n0 * vx + n1 * vy + n2 * vz
            kap = 0.0
            s = n0 * x2[0] + n1 * x2[1] + n2 * x2[2] - po[j]
        u = -vn
        D, G = stopping(u, sigma, a_b, tr)
        b1[slot] = s - D
        A[slot, 0], A[slot, 1], A[slot, 2] = G * n0, G * n1, G * n2
        bi = -a_b * (k * b1[slot] - u) - G * kap
        if eps != 0.0:
            bi = bi + G * eps
        b[slot] = bi


@_jit
def braking_rows(x2, t, c, rho, pn, po, sf, si, pt, pp, pf, a_b, k, eps, sigma, tr, A, b, b1):
    """Every row (B3) of :class:`~tcbf_drake.core.braking.BrakingBarrier`
    (:func:`braking_rows_at`)."""
    braking_rows_at(None, c.shape[0] + pn.shape[0] + si.shape[0], x2, t, c, rho, pn, po, sf, si,
                    pt, pp, pf, a_b, k, eps, sigma, tr, A, b, b1)  # fmt: skip


@_jit
def braking_candidates(x2, t, gf, gi, sf, si, pt, pp, N, P, a_b, k, eps, sigma, tr, a_r,
                       vo_max,
                       out):  # fmt: skip
    """:meth:`BrakingBarrier.candidates`: ``(count, B*)`` with the sorted candidate rows in
    ``out`` (:mod:`tcbf_drake.core.broad_phase`)."""
    v0, v1, v2 = x2[3], x2[4], x2[5]
    speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) + vo_max
    S, bstar = reach(speed, a_b, k, eps, sigma, tr, a_r)
    moving = moving_rows(gi)
    mc = np.empty((moving.shape[0], 3))
    for j in range(moving.shape[0]):
        c0, c1, c2, _, _, _ = _center_at(moving[j] - N - P, t, sf, si, pt, pp)
        mc[j, 0], mc[j, 1], mc[j, 2] = c0, c1, c2
    n = candidates(x2[0:3], S, gf, gi, mc, out)
    return n, bstar


@_jit
def _intent(x2, u_nom, m, g, J, Jinv, tau, cos_tilt, out):
    """:meth:`BrakingFormulation.intent`."""
    w0, w1, w2 = x2[15], x2[16], x2[17]
    jw0, jw1, jw2 = _mv(J, w0, w1, w2)
    r0 = u_nom[1] - (w1 * jw2 - w2 * jw1)
    r1 = u_nom[2] - (w2 * jw0 - w0 * jw2)
    r2 = u_nom[3] - (w0 * jw1 - w1 * jw0)
    h = 0.5 * tau * tau
    d0, d1, _ = _mv(Jinv, r0, r1, r2)
    th0 = tau * w0 + h * d0
    th1 = tau * w1 + h * d1
    e0, e1, e2 = th1, -th0, 1.0
    b0 = x2[6] * e0 + x2[7] * e1 + x2[8] * e2
    b1 = x2[9] * e0 + x2[10] * e1 + x2[11] * e2
    b2 = x2[12] * e0 + x2[13] * e1 + x2[14] * e2
    nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    b0, b1, b2 = b0 / nb, b1 / nb, b2 / nb
    if b2 < cos_tilt:
        hz = math.sqrt(b0 * b0 + b1 * b1)
        if hz > 0.0:
            st = math.sqrt(1.0 - cos_tilt * cos_tilt)
            b0, b1, b2 = b0 / hz * st, b1 / hz * st, cos_tilt
    fm = u_nom[0] / m
    out[0], out[1], out[2] = fm * b0, fm * b1, fm * b2 - g


@_jit
def _own_input(
    x2, a, A, b, a_prev, has_prev, dc, m, g, J, kR, kW, cap, ff, dt, f_lo, f_hi, row_cos, out
):
    """:meth:`BrakingFormulation.own_input` (``f_hi``: its :meth:`thrust_limit`; ``ff``: the
    feed-forward command's low-pass weight; ``row_cos``: :data:`~tcbf_drake.safety.braking.
    THRUST_ROW_COSINE`, an argument, not a global, so that Numba's cache never holds a stale
    value)."""
    w0, w1, w2 = a[0] - dc[0], a[1] - dc[1], (a[2] - dc[2]) + g
    b30, b31, b32 = x2[8], x2[11], x2[14]
    f = m * (w0 * b30 + w1 * b31 + w2 * b32)
    lo = f_lo
    for i in range(A.shape[0]):
        ci = A[i, 0] * b30 + A[i, 1] * b31 + A[i, 2] * b32
        na = math.sqrt(A[i, 0] * A[i, 0] + A[i, 1] * A[i, 1] + A[i, 2] * A[i, 2])
        if ci >= row_cos * na + 1e-12:
            ad = A[i, 0] * dc[0] + A[i, 1] * dc[1] + A[i, 2] * dc[2]
            lo = max(lo, m * ((b[i] + g * A[i, 2]) - ad) / ci)
    f = min(max(f, lo), f_hi)
    psi = math.atan2(x2[9], x2[6])
    eR = _e_R(x2[6], x2[7], x2[8], x2[9], x2[10], x2[11], x2[12], x2[13], x2[14],
              w0, w1, w2, math.cos(psi), math.sin(psi))  # fmt: skip
    om0, om1, om2 = x2[15], x2[16], x2[17]
    ew0, ew1, ew2 = om0, om1, om2
    if has_prev and cap > 0.0:
        p0, p1, p2 = a_prev[0] - dc[0], a_prev[1] - dc[1], (a_prev[2] - dc[2]) + g
        w0 = (a_prev[0] + ff * (a[0] - a_prev[0])) - dc[0]  # smoothed_command() - d̂ (+ g)
        w1 = (a_prev[1] + ff * (a[1] - a_prev[1])) - dc[1]
        w2 = ((a_prev[2] + ff * (a[2] - a_prev[2])) - dc[2]) + g
        nw = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        npv = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        if nw > 0.0 and npv > 0.0:
            z0, z1, z2 = p0 / npv, p1 / npv, p2 / npv
            y0, y1, y2 = w0 / nw, w1 / nw, w2 / nw
            o0 = (z1 * y2 - z2 * y1) / dt
            o1 = (z2 * y0 - z0 * y2) / dt
            o2 = (z0 * y1 - z1 * y0) / dt
            no = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
            if no > cap:
                o0, o1, o2 = o0 * (cap / no), o1 * (cap / no), o2 * (cap / no)
            ew0 = om0 - (x2[6] * o0 + x2[9] * o1 + x2[12] * o2)
            ew1 = om1 - (x2[7] * o0 + x2[10] * o1 + x2[13] * o2)
            ew2 = om2 - (x2[8] * o0 + x2[11] * o1 + x2[14] * o2)
    t0 = -kR * eR[0] - kW * ew0
    t1 = -kR * eR[1] - kW * ew1
    t2 = -kR * eR[2] - kW * ew2
    jw0, jw1, jw2 = _mv(J, om0, om1, om2)
    m0, m1, m2 = _mv(J, t0, t1, t2)
    out[0] = f
    out[1] = m0 + (om1 * jw2 - om2 * jw1)
    out[2] = m1 + (om2 * jw0 - om0 * jw2)
    out[3] = m2 + (om0 * jw1 - om1 * jw0)


@_jit
def _fit_scale(base, d, lo, hi):
    """:func:`tcbf_drake.safety.braking._fit_scale`."""
    s = 1.0
    for i in range(4):
        if d[i] > 0.0 and base[i] + d[i] > hi:
            s = min(s, max(0.0, (hi - base[i]) / d[i]))
        elif d[i] < 0.0 and base[i] + d[i] < lo:
            s = min(s, max(0.0, (lo - base[i]) / d[i]))
    return s


@_jit
def _fit_rotor_box(u, Minv, w2_lo, w2_hi, f_lo, f_hi):
    """:meth:`BrakingFormulation.fit_rotor_box`, in place."""
    f = min(max(u[0], f_lo), f_hi)
    dxy = np.empty(4)
    dz = np.empty(4)
    for i in range(4):
        dxy[i] = Minv[i, 1] * u[1] + Minv[i, 2] * u[2]
        dz[i] = Minv[i, 3] * u[3]
    base = np.empty(4)
    for i in range(4):
        base[i] = Minv[i, 0] * f
    s_xy = _fit_scale(base, dxy, w2_lo, w2_hi)
    if s_xy < 1.0:
        u[0], u[1], u[2], u[3] = f, s_xy * u[1], s_xy * u[2], 0.0
        return
    for i in range(4):
        base[i] += dxy[i]
    s_z = _fit_scale(base, dz, w2_lo, w2_hi)
    u[0], u[3] = f, s_z * u[3]


@_jit
def _envelope(x2, J, Jinv, cos_env, rate_env, k, C, d):
    """:meth:`BrakingFormulation.envelope_rows` into ``C`` (2×3), ``d`` (2)."""
    om0, om1, om2 = x2[15], x2[16], x2[17]
    jw0, jw1, jw2 = _mv(J, om0, om1, om2)
    g0, g1, g2 = om1 * jw2 - om2 * jw1, om2 * jw0 - om0 * jw2, om0 * jw1 - om1 * jw0
    c0, c1 = -x2[13], x2[12]
    h = x2[14] - cos_env
    hd = c0 * om0 + c1 * om1
    oo = om0 * om0 + om1 * om1 + om2 * om2
    drift = x2[12] * (om0 * om2) + x2[13] * (om1 * om2) + x2[14] * (om2 * om2 - oo)
    for j in range(3):
        C[0, j] = c0 * Jinv[0, j] + c1 * Jinv[1, j]
        C[1, j] = -2.0 * (om0 * Jinv[0, j] + om1 * Jinv[1, j] + om2 * Jinv[2, j])
    d[0] = -(drift - (C[0, 0] * g0 + C[0, 1] * g1 + C[0, 2] * g2) + 2.0 * k * hd + k * k * h)
    d[1] = -k * (rate_env * rate_env - oo) - (C[1, 0] * g0 + C[1, 1] * g1 + C[1, 2] * g2)


@_jit
def pair_rows(x2, fidx, sep, a_p, k, eps, sigma, tr, limit, a_b, k_b, eps_b, start, A, b, b1):
    """Rows (R2) of :class:`~tcbf_drake.core.braking.ReciprocalPairs` against every other
    vehicle of the fleet block ``x2[18:]`` (``(p, v)`` of each vehicle, this one at
    ``fidx``) into ``A[start:], b[start:], b1[start:]``, then, with ``limit`` > 0, the row of
    :func:`~tcbf_drake.core.braking.speed_limit_rows` (``a_b, k_b, eps_b``: the barrier's);
    returns the number of pair rows written."""
    K = (x2.shape[0] - 18) // 6
    vx, vy, vz = x2[3], x2[4], x2[5]
    slot = start
    for j in range(K):
        if j == fidx:
            continue
        o = 18 + 6 * j
        d0, d1, d2 = x2[0] - x2[o], x2[1] - x2[o + 1], x2[2] - x2[o + 2]
        r0, r1, r2 = vx - x2[o + 3], vy - x2[o + 4], vz - x2[o + 5]
        nd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if nd > 0.0:
            safe = nd
            n0, n1, n2 = d0 / nd, d1 / nd, d2 / nd
        else:  # coincident: any normal (the pair has collided)
            safe = 1.0
            n0, n1, n2 = 1.0, 0.0, 0.0
        vn = n0 * r0 + n1 * r1 + n2 * r2
        kap = max(0.0, (r0 * r0 + r1 * r1 + r2 * r2) - vn * vn) / safe
        u = -vn
        r = math.sqrt(u * u + sigma * sigma)
        Q = 0.5 * (u + r)
        D = tr * Q + Q * Q / (2.0 * a_p)
        G = (Q + a_p * tr) * Q / r
        c1 = (nd - sep) - D
        A[slot, 0], A[slot, 1], A[slot, 2] = G * n0, G * n1, G * n2
        b[slot] = 0.5 * (-a_p * (k * c1 - u) - G * kap) + G * eps
        b1[slot] = c1
        slot += 1
    written = slot - start
    if limit > 0.0:
        vv = vx * vx + vy * vy + vz * vz
        bv = (limit * limit - vv) / (2.0 * a_b)
        A[slot, 0], A[slot, 1], A[slot, 2] = -vx, -vy, -vz
        b[slot] = -a_b * k_b * bv + eps_b * math.sqrt(vv)
        b1[slot] = bv
    return written


@_jit
def pair_push(a_nom, v, A, b, k_b1, kappa, slide, release, turn, out):
    """``out = a_nom +`` :func:`~tcbf_drake.safety.formulations.circulation_push` with
    ``slide``, ``release`` and ``turn`` (the roundabout on a fleet's pair rows, and the
    escalation's on the obstacles') over the rows ``a_nom``
    violates (:func:`~tcbf_drake.safety.formulations.push_on_violated_rows`)."""
    out[0], out[1], out[2] = a_nom[0], a_nom[1], a_nom[2]
    if kappa == 0.0:
        return out
    dr0, dr1 = a_nom[0] + k_b1 * v[0], a_nom[1] + k_b1 * v[1]
    dr2 = a_nom[2] + k_b1 * v[2]
    m0 = m1 = m2 = 0.0
    t0 = t1 = 0.0
    bad = False
    for i in range(A.shape[0]):
        s = A[i, 0] * a_nom[0] + A[i, 1] * a_nom[1] + A[i, 2] * a_nom[2]
        if not s < b[i]:
            continue
        nrm = math.sqrt(A[i, 0] * A[i, 0] + A[i, 1] * A[i, 1] + A[i, 2] * A[i, 2])
        if not nrm > 0.0:
            continue
        bad = True
        n0, n1, n2 = A[i, 0] / nrm, A[i, 1] / nrm, A[i, 2] / nrm
        c = (b[i] - s) / nrm
        cn = math.hypot(n0, n1)
        m0, m1, m2 = m0 + c * n0, m1 + c * n1, m2 + c * n2
        if cn > 0.0:
            t0, t1 = t0 - c * n1 / cn, t1 + c * n0 / cn
    if not bad:
        return out
    p0 = p1 = p2 = 0.0
    nn = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    if nn > 0.0:  # the drive into the neighbours, taken out of the target
        m0, m1, m2 = m0 / nn, m1 / nn, m2 / nn
        into = min(0.0, m0 * dr0 + m1 * dr1 + m2 * dr2)
        p0, p1, p2 = p0 - into * m0, p1 - into * m1, p2 - into * m2
        nh = math.hypot(m0, m1)
        if release > 0.0 and nh > 0.0:  # widen the ring: away from them, up to release
            h0, h1 = m0 / nh, m1 / nh
            kk = release - (v[0] * h0 + v[1] * h1)
            if kk > 0.0:
                p0 += k_b1 * kk * h0
                p1 += k_b1 * kk * h1
    tn = math.hypot(t0, t1)
    if tn > 0.0:
        t0, t1 = turn * t0 / tn, turn * t1 / tn
        kk = k_b1 * slide - (dr0 * t0 + dr1 * t1)
        if kk > 0.0:
            p0 += kk * t0
            p1 += kk * t1
    out[0], out[1], out[2] = a_nom[0] + p0, a_nom[1] + p1, a_nom[2] + p2
    return out


@_jit
def escalation_sense(a_nom, v, A, b, kappa, slide, a_b):
    """The escalated roundabout's sense (:meth:`tcbf_drake.safety.braking.BrakingFormulation.
    escalation`): +1 (counter-clockwise) or −1, the one whose target (the roundabout on
    ``a_nom`` cut to ``a_b``) violates the rows ``A a ≥ b`` the less (summed distances); +1 on
    a tie (to a relative 1e-9)."""
    wp = a_nom.copy()
    na = math.sqrt(a_nom[0] * a_nom[0] + a_nom[1] * a_nom[1] + a_nom[2] * a_nom[2])
    if na > a_b:
        for j in range(3):
            wp[j] = a_nom[j] * (a_b / na)
    out = np.empty(3)
    worse = np.zeros(2)
    for k in range(2):
        pair_push(wp, v, A, b, 1.0, kappa, slide, 0.0, 1.0 - 2.0 * k, out)
        for i in range(A.shape[0]):
            r = b[i] - (A[i, 0] * out[0] + A[i, 1] * out[1] + A[i, 2] * out[2])
            nrm = math.sqrt(A[i, 0] * A[i, 0] + A[i, 1] * A[i, 1] + A[i, 2] * A[i, 2])
            if r > 0.0 and nrm > 0.0:
                worse[k] += r / nrm
    return -1.0 if worse[1] < worse[0] - 1e-9 * (1.0 + worse[0]) else 1.0


@_jit
def braking_tick(
    x2, u_nom, a_in, has_a, mem, t, c, rho, pn, po, sf, si, pt, pp, pf, gf, gi, a_r, vo_max, a_b,
    k,
    eps, sigma, tr, fidx, sep, a_p, p_k, p_eps, p_sigma, p_tr, v_lim, slide, release, G, h,
    center, reach, kappa,
    beta, max_step, e_step, e_speed, e_slide, m, g, J, Jinv, kR, kW, cap, ff, dt, f_lo, f_hi,
    rise, fall, tau, cos_tilt,
    cos_env, rate_env, k_env, Minv, w2_lo, w2_hi, obs, d_cap, f_max, kf, row_cos, bk_h, bk_brake,
    bk_gain, mix, tol, V, prune, full,
    A, b, b1, cand, tel_work, u_out, tel,
):  # fmt: skip
    """One tick of the braking formulation's filter for the common cases (module docstring).
    Writes ``u_out`` (4) and the telemetry ``tel`` (status, slack, min_b2, active_rows,
    intervention, u_nom (4), b2 (N), qp_solution (3), realisation_error, memory (19)) and
    returns :data:`TICK_DONE`, or returns :data:`TICK_GENERAL`."""
    N_all = A.shape[0]
    # a fleet's vehicle (fidx >= 0): the world's rows, then one per other vehicle (R2), then
    # the speed limit (v_lim > 0); the broad phase is off for it (kernel_tick_data)
    n_pair = 0 if fidx < 0 else (x2.shape[0] - 18) // 6 - 1
    n_obs = N_all - n_pair - (1 if fidx >= 0 and v_lim > 0.0 else 0)
    u_sum = u_nom[0] + u_nom[1] + u_nom[2] + u_nom[3]
    if not math.isfinite(u_sum):
        return TICK_GENERAL
    wn = np.empty(3)
    if has_a and math.isfinite(a_in[0] + a_in[1] + a_in[2]):
        wn[0], wn[1], wn[2] = a_in[0], a_in[1], a_in[2]
    else:
        _intent(x2, u_nom, m, g, J, Jinv, tau, cos_tilt, wn)
    # observe(): the disturbance estimate after this tick's measurement, and compensation()
    dh = np.empty(3)
    dh[0], dh[1], dh[2] = mem[14], mem[15], mem[16]
    if obs != 0.0 and mem[13] > 0.0:
        fp = mem[13] / m
        r = np.empty(3)
        for j in range(3):
            r[j] = (x2[3 + j] - mem[7 + j]) / dt - fp * (0.5 * (mem[10 + j] + x2[8 + 3 * j]))
        r[2] += g
        n0 = dh[0] + obs * (r[0] - dh[0])
        n1 = dh[1] + obs * (r[1] - dh[1])
        n2 = dh[2] + obs * (r[2] - dh[2])
        if math.isfinite(n0 + n1 + n2):
            dh[0], dh[1], dh[2] = n0, n1, n2
    dc = dh.copy()
    nd = math.sqrt(dh[0] * dh[0] + dh[1] * dh[1] + dh[2] * dh[2])
    if nd > d_cap:
        for j in range(3):
            dc[j] = dh[j] * (d_cap / nd)
    # the rows: every one, or (broad phase, a_r > 0) the candidates only, compacted, when every
    # acceleration the tick compares is within a_r (core/broad_phase.py)
    n_rows, bstar, compact = N_all, np.inf, False
    if a_r > 0.0:
        n_c, bstar = braking_candidates(x2, t, gf, gi, sf, si, pt, pp, c.shape[0], pn.shape[0],
                                        a_b, k, eps, sigma, tr, a_r, vo_max, cand)  # fmt: skip
        fm = u_nom[0] / m
        q0, q1, q2 = fm * x2[8] + dc[0], fm * x2[11] + dc[1], (fm * x2[14] + dc[2]) - g
        within = (
            math.sqrt(wn[0] * wn[0] + wn[1] * wn[1] + wn[2] * wn[2]) <= a_r
            and math.sqrt(q0 * q0 + q1 * q1 + q2 * q2) <= a_r
            and g + math.sqrt(dc[0] * dc[0] + dc[1] * dc[1] + dc[2] * dc[2]) < a_r
        )
        if within and n_c < N_all:
            braking_rows_at(cand, n_c, x2, t, c, rho, pn, po, sf, si, pt, pp, pf, a_b, k, eps,
                            sigma, tr, A, b, b1)  # fmt: skip
            n_rows, compact = n_c, True
        else:
            braking_rows(
                x2, t, c, rho, pn, po, sf, si, pt, pp, pf, a_b, k, eps, sigma, tr, A, b, b1
            )
            far = np.ones(N_all, dtype=np.bool_)
            for j in range(n_c):
                far[cand[j]] = False
            for i in range(N_all):
                if far[i]:
                    b1[i] = bstar  # the reported lower bound (as the Python rows do)
    else:
        braking_rows(x2, t, c, rho, pn, po, sf, si, pt, pp, pf, a_b, k, eps, sigma, tr, A, b, b1)
        if fidx >= 0:
            pair_rows(x2, fidx, sep, a_p, p_k, p_eps, p_sigma, p_tr, v_lim, a_b, k, eps, n_obs,
                      A, b, b1)  # fmt: skip
    full_A, full_b, full_b1 = A, b, b1
    A, b, b1 = full_A[:n_rows], full_b[:n_rows], full_b1[:n_rows]
    telc = tel_work[: 32 + n_rows] if compact else tel[: 32 + N_all]
    N = n_rows
    total = u_sum + wn[0] + wn[1] + wn[2] + mem[0] + mem[1] + mem[2] + mem[3]
    if not finite_with_rows(total, x2, A, b, b1):
        return TICK_GENERAL
    for j in range(3):
        if abs(wn[j] - center[j]) > reach[j]:
            return TICK_GENERAL
    feasible = True
    for i in range(N):
        if b[i] - (A[i, 0] * wn[0] + A[i, 1] * wn[1] + A[i, 2] * wn[2]) > 0.0:
            feasible = False
            break
    if feasible:
        for r in range(G.shape[0]):
            if G[r, 0] * wn[0] + G[r, 1] * wn[1] + G[r, 2] * wn[2] - h[r] > 0.0:
                feasible = False
                break
    # the obstacles' rows as the escalation sees them: the world box's faces (rows c.shape[0]
    # ... + pn.shape[0] of the full set) relaxed to −∞ (BrakingFormulation.escalation_rows);
    # read only on a tick that is not passed through, with the escalation on
    ne = min(N, n_obs)
    be = b[:ne]
    if e_step > 0.0 and not feasible:
        be = b[:ne].copy()
        f0, f1 = c.shape[0], c.shape[0] + pn.shape[0]
        for i in range(ne):
            j = cand[i] if compact else i
            if f0 <= j < f1:
                be[i] = -np.inf
    w = np.empty(3)
    tgt = np.empty(3)
    if feasible:
        w[:] = wn
        tgt[:] = wn
    else:  # adjust_nominal: push, the pull toward a_now, the rate limit
        if kappa != 0.0:
            # an escape's nominal (escalated, mem[18] = ±1): within the braking budget; once
            # stuck (σ ≥ 1) the obstacles' roundabout in the sense mem[18], else their push
            # (BrakingFormulation._push)
            wp = wn.copy()
            if e_step > 0.0 and mem[18] != 0.0:
                na = math.sqrt(wn[0] * wn[0] + wn[1] * wn[1] + wn[2] * wn[2])
                if na > a_b:
                    for j in range(3):
                        wp[j] = wn[j] * (a_b / na)
            if e_step > 0.0 and mem[17] >= 1.0 and mem[18] != 0.0:
                pair_push(wp, x2[3:6], A[:ne], be, 1.0, kappa, e_slide, 0.0, mem[18], tgt)
            else:
                acceleration_push(wp, x2[3:6], A[:n_obs], b[:n_obs], 1.0, kappa, tgt)
            if fidx >= 0:  # then the pairs' roundabout
                tp = np.empty(3)
                pair_push(wp, x2[3:6], A[n_obs : n_obs + n_pair], b[n_obs : n_obs + n_pair],
                          1.0, kappa, slide, release, 1.0, tp)  # fmt: skip
                for j in range(3):
                    tgt[j] = (tgt[j] + tp[j]) - wp[j]
        else:
            tgt[:] = wn
        if beta != 0.0:
            fm = u_nom[0] / m
            tgt[0] = (tgt[0] + beta * (fm * x2[8] + dc[0])) / (1.0 + beta)
            tgt[1] = (tgt[1] + beta * (fm * x2[11] + dc[1])) / (1.0 + beta)
            tgt[2] = (tgt[2] + beta * ((fm * x2[14] - g) + dc[2])) / (1.0 + beta)
        if max_step > 0.0:
            s0, s1, s2 = tgt[0] - mem[1], tgt[1] - mem[2], tgt[2] - mem[3]
            n = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
            if n > max_step:
                tgt[0] = mem[1] + s0 * (max_step / n)
                tgt[1] = mem[2] + s1 * (max_step / n)
                tgt[2] = mem[3] + s2 * (max_step / n)
        if not math.isfinite(tgt[0] + tgt[1] + tgt[2]):
            tgt[:] = wn
        if not one_row(tgt, A, b, b, G, h, tol, w):
            if not (full and hard_stage(tgt, A, b, G, h, V, prune, tol, w)):
                return TICK_GENERAL
    # finish(): the escalation (BrakingFormulation.escalation), engagement, pass-through, the
    # owned realisation
    sig = escd = 0.0
    if e_step > 0.0:
        turns = False
        if not feasible:  # a_nom violates an obstacle's row that the push turns around
            for i in range(ne):
                if be[i] - (A[i, 0] * wn[0] + A[i, 1] * wn[1] + A[i, 2] * wn[2]) > 0.0:
                    if math.hypot(A[i, 0], A[i, 1]) > 1e-9 * abs(A[i, 2]):
                        turns = True
                        break
            if turns and fidx >= 0:  # held by another vehicle too: the pairs' business
                for i in range(n_obs, min(N, n_obs + n_pair)):
                    if b[i] - (A[i, 0] * wn[0] + A[i, 1] * wn[1] + A[i, 2] * wn[2]) > 0.0:
                        turns = False
                        break
        if not turns:  # the nominal meets the rows: no roundabout (σ < 1), and σ falls
            sig = max(0.0, min(mem[17], 1.0) - e_step)
        else:
            na = math.sqrt(wn[0] * wn[0] + wn[1] * wn[1] + wn[2] * wn[2])
            if na > 0.0:
                progress = (x2[3] * wn[0] + x2[4] * wn[1] + x2[5] * wn[2]) / na
            else:
                progress = math.sqrt(x2[3] * x2[3] + x2[4] * x2[4] + x2[5] * x2[5])
            if progress < e_speed:
                sig = min(2.0, mem[17] + e_step)
            else:
                sig = max(0.0, mem[17] - e_step)
        if sig > 0.0:  # escalated from σ = 1 to σ = 0, the roundabout's sense chosen at σ = 1
            escd = mem[18]
            if sig >= 1.0 and (escd == 0.0 or mem[17] < 1.0):
                escd = escalation_sense(wn, x2[3:6], A[:ne], be, kappa, e_slide, a_b)
    lam = mem[0]
    engaged = not feasible
    if not engaged:
        fm = u_nom[0] / m
        n0, n1, n2 = fm * x2[8] + dc[0], fm * x2[11] + dc[1], (fm * x2[14] + dc[2]) - g
        for i in range(N):
            if b[i] - (A[i, 0] * n0 + A[i, 1] * n1 + A[i, 2] * n2) > 0.0:
                engaged = True
                break
    C = np.empty((10, 3))
    d = np.empty(10)
    _envelope(x2, J, Jinv, cos_env, rate_env, k_env, C, d)
    if not engaged:
        for r in range(2):
            if d[r] - (C[r, 0] * u_nom[1] + C[r, 1] * u_nom[2] + C[r, 2] * u_nom[3]) > 0.0:
                engaged = True
    passed = (not engaged) and lam <= 0.0
    has_prev = False
    if passed:
        for j in range(4):
            u_out[j] = u_nom[j]
        lam_new = 0.0
    else:
        has_prev = lam > 0.0
        lam_new = min(1.0, lam + rise) if engaged else max(0.0, lam - fall)
        own = np.empty(4)
        f_top = min(f_max, f_hi + m * math.sqrt(dc[0] * dc[0] + dc[1] * dc[1] + dc[2] * dc[2]))
        _own_input(x2, w, A, b, mem[4:7], has_prev, dc, m, g, J, kR, kW, cap, ff, dt, f_lo,
                   f_top, row_cos, own)  # fmt: skip
        for j in range(4):
            u_out[j] = (1.0 - lam_new) * u_nom[j] + lam_new * own[j]
        _fit_rotor_box(u_out, Minv, w2_lo, w2_hi, f_lo, f_top)
        viol = False
        for r in range(2):
            if d[r] - (C[r, 0] * u_out[1] + C[r, 1] * u_out[2] + C[r, 2] * u_out[3]) > 0.0:
                viol = True
        if viol:  # at f, and else at the hover thrust (moment room)
            Mp = np.empty(3)
            M0 = u_out[1:4].copy()
            for attempt in range(2):
                f = u_out[0] if attempt == 0 else min(max(u_out[0], m * g), f_top)
                for i in range(4):
                    base = Minv[i, 0] * f
                    for j in range(3):
                        C[2 + i, j] = Minv[i, 1 + j]
                        C[6 + i, j] = -Minv[i, 1 + j]
                    d[2 + i] = w2_lo - base
                    d[6 + i] = base - w2_hi
                if ldp_project(M0.copy(), C, d, Mp) == 0:
                    if math.isfinite(Mp[0] + Mp[1] + Mp[2]):
                        u_out[0], u_out[1], u_out[2], u_out[3] = f, Mp[0], Mp[1], Mp[2]
                        break
        if not math.isfinite(u_out[0] + u_out[1] + u_out[2] + u_out[3]):
            return TICK_GENERAL
    if bk_h > 0.0:  # the backup check (BrakingFormulation.backup_guard)
        x18 = x2[0:18].copy()
        status, _, _ = backup_rollout(
            x18, u_out.copy(), t, dt, bk_h, dc, bk_brake, bk_gain, m, g, J, Jinv, kR, kW, f_lo,
            f_hi, mix, Minv, w2_lo, w2_hi, w2_hi, c, rho, pn, po, sf, si, pt, pp, pf,
            np.zeros((0, 18)),
        )  # fmt: skip
        if status != 0:
            ub = np.empty(4)
            backup_input(x18, dc, bk_brake, bk_gain, m, g, J, kR, kW, f_lo, f_hi, Minv, w2_lo,
                         w2_hi, ub)  # fmt: skip
            if not math.isfinite(ub[0] + ub[1] + ub[2] + ub[3]):
                return TICK_GENERAL
            status_b, _, _ = backup_rollout(
                x18, ub.copy(), t, dt, bk_h, dc, bk_brake, bk_gain, m, g, J, Jinv, kR, kW, f_lo,
                f_hi, mix, Minv, w2_lo, w2_hi, w2_hi, c, rho, pn, po, sf, si, pt, pp, pf,
                np.zeros((0, 18)),
            )  # fmt: skip
            if status_b == 0:  # the backup is verified: apply it (else keep u_out)
                for j in range(4):
                    u_out[j] = ub[j]
                passed = False
                lam_new = 1.0
    acceleration_telemetry(x2, u_nom, u_out, w, A, b, b1, m, g, tol, telc)  # passed: 0 exactly
    fm = u_out[0] / m  # the realisation error with the compensated estimate (error_of)
    e0 = (fm * x2[8] - w[0]) + dc[0]
    e1 = (fm * x2[11] - w[1]) + dc[1]
    e2 = ((fm * x2[14] - w[2]) - g) + dc[2]
    err = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    telc[12 + N] = err if math.isfinite(err) else 1e300
    telc[13 + N] = lam_new
    telc[14 + N], telc[15 + N], telc[16 + N] = tgt[0], tgt[1], tgt[2]
    telc[17 + N], telc[18 + N], telc[19 + N] = w[0], w[1], w[2]
    if not passed and has_prev:  # the feed-forward's low-passed command (smoothed_command)
        for j in range(3):
            telc[17 + N + j] = mem[4 + j] + ff * (w[j] - mem[4 + j])
    f_real = 0.0  # realised_thrust(u_out): the mixer's clip
    for i in range(4):
        w2i = Minv[i, 0] * u_out[0] + Minv[i, 1] * u_out[1] + Minv[i, 2] * u_out[2]
        w2i = min(max(w2i + Minv[i, 3] * u_out[3], 0.0), w2_hi)
        f_real += kf[i] * w2i
    for j in range(3):
        telc[20 + N + j] = x2[3 + j]
        telc[23 + N + j] = x2[8 + 3 * j]
        telc[27 + N + j] = dh[j]
    telc[26 + N] = f_real if math.isfinite(f_real) else 0.0  # 0: the observer skips a tick
    telc[30 + N] = sig
    telc[31 + N] = escd
    if compact:  # scatter: the candidates' b1 to their rows, the lower bound B* elsewhere
        for j in range(9):
            tel[j] = telc[j]
        for i in range(N_all):
            tel[9 + i] = bstar
        for j in range(n_rows):
            tel[9 + cand[j]] = telc[9 + j]
        for j in range(23):
            tel[9 + N_all + j] = telc[9 + n_rows + j]
        tel[2] = min(telc[2], bstar)
    return TICK_DONE


#: The pair arguments of :func:`braking_tick` for a vehicle without a fleet (``fidx = −1``):
#: ``(fidx, separation, a_p, k, ε, σ, τ_r, speed limit, slide, release)``.
NO_PAIRS = (-1, 1.0, 1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)

#: The grid argument of :func:`braking_tick` with the broad phase off (``a_r = 0``).
NO_GRID = ObstacleGrid(np.zeros((0, 3)), np.zeros(0), np.zeros(0)).kernel_data()


def warm_up() -> None:
    """Compile (or load from the cache) :func:`braking_tick` on representative arguments
    (registered with :func:`tcbf_drake.kernels.register_warm_up` below, so that
    :func:`tcbf_drake.kernels.warm_up` runs it without importing this module)."""
    if not kernels.ENABLED:
        return
    x = np.zeros(18)
    x[6] = x[10] = x[14] = 1.0
    J = np.eye(3) * 1e-3
    c, rho = np.ones((1, 3)), np.ones(1)
    pn, po = np.array([[0.0, 0.0, 1.0]]), np.zeros(1)
    G, h = np.ones((2, 3)), np.ones(2)
    braking_tick(
        x, np.ones(4), np.zeros(3), True, np.zeros(19), 0.0, c, rho, pn, po,
        *ShapeSet.empty().kernel_data(), *NO_GRID, 0.0, 0.0, 3.0, 2.0, 1.0, 0.2, 0.1,
        *NO_PAIRS, G,
        h, np.zeros(3), np.ones(3), 0.5, 1.0, 0.1, 0.004, 0.1, 1.0, 0.5, 9.81, J, J, 300.0, 35.0,
        5.0, 0.04, 0.002,
        1.0, 40.0, 0.2, 0.01, 0.1, 0.7, 0.5, 15.0, 20.0, np.eye(4), 0.1, 2.0, 0.02, 19.6,
        50.0, np.ones(4), 0.34, 0.0, 6.0, 2.0, np.eye(4), 1e-6, np.ones((3, 3)), True, True,
        np.zeros((2, 3)), np.zeros(2), np.zeros(2), np.zeros(2, dtype=np.int64), np.zeros(34),
        np.zeros(4), np.zeros(34),
    )  # fmt: skip


kernels.register_warm_up(warm_up)
