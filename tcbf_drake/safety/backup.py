"""The backup check of the ``braking`` formulation: every applied input is verified on the full
rigid-body model before it is applied (opt-in: ``filter.braking.backup_horizon`` > 0; a single
vehicle among static obstacles; a fleet refuses it).

**What it checks.** The rows of :mod:`tcbf_drake.core.braking` are a CBF of Σ1; they keep the
inflated set only while the realised acceleration follows the QP's ``a*`` to within ``ε``
(H2 of Assumption 1 replaced by ``‖e_a‖ ≤ ε``), which the attitude loop does not guarantee:
a vehicle tilted toward an obstacle and turning needs time to turn its thrust around. The
check closes that gap on the model instead of assuming it. At each tick, with the input ``u``
the filter is about to apply, it simulates the *whole* vehicle (the 18 states of
:mod:`tcbf_drake.quadrotor.state`, the mixer's clip ``clip(M⁻¹u, 0, ω²_max)``, the rigid-body
dynamics of the plant, the disturbance estimate held constant) for one tick under ``u`` and
then under the **backup law** ``π_b`` until the vehicle is at rest:

    π_b(x):  a_b = −sat(k_v v, a_max),  w = a_b + g e3 − d̂,
             f = m max(w·R e3, w_z / max(e3·R e3, 0.5)),  M = the owned attitude law toward w,
             fitted into the rotor box (the formulation's own realisation, no rows),

(``k_v`` = ``backup_gain``, ``a_max`` = ``backup_brake``) at the filter's period with a
zero-order hold, integrated as the plant is (fixed-step RK3 at the same step). ``u`` is
*verified* when the simulated vehicle stays outside every inflated static obstacle the rows
see (spheres, kept half-spaces, static shapes) and comes to rest (``‖v‖ ≤ 0.1 m/s``,
``‖Ω‖ ≤ 0.5 rad/s``, tilt ≤ 10°, with the distance ``‖v‖/k_v`` it may still cover kept free)
within the horizon. A verified ``u`` is applied. Otherwise ``π_b(x)`` is applied if it is
itself verified; if neither is, the state is outside what the check can vouch for (the
induction below was broken, e.g. by a disturbance outside the model) and the filter's own
``u`` stays.

**Why that keeps the inflated set (Gurriet et al.'s backup set, one step at a time).** Call a
state *recoverable* when the backup law from it stays outside the inflated set and reaches
rest. If ``x_k`` is recoverable, either the applied ``u`` was verified, so ``x_{k+1}`` is
recoverable by the check itself, or ``π_b(x_k)`` is applied (it is verified, since ``x_k`` is
recoverable), so ``x_{k+1}`` lies on the backup trajectory from ``x_k`` and is recoverable as
its tail (the law is a function of the state alone). A vehicle at rest outside the inflated set
is recoverable (the scenario's validation keeps start and goal outside it), so by induction
every state of the flight is: no row, no ``ε`` and no bound on the attitude loop's transient is
assumed, and the rotor limits, the mixer's clip and the attitude dynamics are in the check.
*What it assumes instead*: the model (the plant, its parameters, the disturbance equal to the
held estimate ``d̂``; an input delay or sensor noise is outside it), static obstacles (a moving
one is left to the rows: rest is no refuge from it, and measured, with moving obstacles in the
check the backup stopped a vehicle in a crossing sphere's path), and the horizon long enough to
come to rest (a state that is not at rest by then is not verified). It is a check on the model
at the filter's own step and integrator, not a CBF certificate: ``certify`` samples the rows,
not the check. The rollout equals Drake's simulation of the same law to 1e-5 (the plant's SO(3)
projection; ``tests/test_backup.py``).

**Cost.** One or two simulated backups per tick, ``T/Δt`` steps of the dynamics and the
attitude law (``T`` the time to rest: 0.6–0.8 s from 1.5 m/s, 300–400 steps, ≈ 100 µs), then
the obstacles: each static one rejected at once when the box around the simulated positions
cannot reach it, the others measured at every simulated position.
"""

from __future__ import annotations

import math

import numpy as np

from tcbf_drake.core.shapes import shape_geometry_one
from tcbf_drake.kernels import _e_R, _jit, quadrotor_xdot

#: A simulated vehicle is at rest below these: speed [m/s], body rate [rad/s], cos(tilt). The
#: distance it may still cover, ``‖v‖/k_v`` (the law's exponential tail), is kept free too.
REST_SPEED, REST_RATE, REST_COS_TILT = 0.1, 0.5, math.cos(math.radians(10.0))

#: Status of :func:`backup_rollout`: verified; an inflated obstacle entered; not at rest
#: within the horizon; a non-finite state. ``UNRECOVERABLE`` (the formulation's): neither the
#: input nor the backup law's is verified.
VERIFIED, ENTERED, NOT_AT_REST, NOT_FINITE, UNRECOVERABLE = 0, 1, 2, 3, 4


@_jit
def backup_input(x, dc, a_brake, k_v, m, g, J, kR, kW, f_lo, f_hi, Minv, w2_lo, w2_hi, out):
    """``out = π_b(x)``: the braking command ``−sat(k_v v, a_brake)`` realised by the owned
    attitude law (no feed-forward, no rows) and fitted into the rotor box (module docstring)."""
    a0, a1, a2 = -k_v * x[3], -k_v * x[4], -k_v * x[5]
    na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if na > a_brake:
        a0, a1, a2 = a0 * (a_brake / na), a1 * (a_brake / na), a2 * (a_brake / na)
    w0, w1, w2 = a0 - dc[0], a1 - dc[1], (a2 - dc[2]) + g
    # the thrust: the command's component along the body axis, and at least what keeps the
    # command's vertical part while the axis is within 60° of vertical (so that a vehicle
    # tilted away from the command does not fall while it turns)
    f = m * max(w0 * x[8] + w1 * x[11] + w2 * x[14], w2 / max(x[14], 0.5))
    f = min(max(f, f_lo), f_hi)
    hz = math.sqrt(x[6] * x[6] + x[9] * x[9])  # the heading ψ = atan2(R10, R00), as cos, sin
    cp, sp = (x[6] / hz, x[9] / hz) if hz > 0.0 else (1.0, 0.0)
    eR = _e_R(x[6], x[7], x[8], x[9], x[10], x[11], x[12], x[13], x[14], w0, w1, w2, cp, sp)
    om0, om1, om2 = x[15], x[16], x[17]
    t0, t1, t2 = -kR * eR[0] - kW * om0, -kR * eR[1] - kW * om1, -kR * eR[2] - kW * om2
    jw0 = J[0, 0] * om0 + J[0, 1] * om1 + J[0, 2] * om2
    jw1 = J[1, 0] * om0 + J[1, 1] * om1 + J[1, 2] * om2
    jw2 = J[2, 0] * om0 + J[2, 1] * om1 + J[2, 2] * om2
    m0 = J[0, 0] * t0 + J[0, 1] * t1 + J[0, 2] * t2 + (om1 * jw2 - om2 * jw1)
    m1 = J[1, 0] * t0 + J[1, 1] * t1 + J[1, 2] * t2 + (om2 * jw0 - om0 * jw2)
    m2 = J[2, 0] * t0 + J[2, 1] * t1 + J[2, 2] * t2 + (om0 * jw1 - om1 * jw0)
    # the rotor box: roll and pitch first, then yaw (BrakingFormulation.fit_rotor_box)
    s_xy, s_z = 1.0, 1.0
    for i in range(4):
        base = Minv[i, 0] * f
        d = Minv[i, 1] * m0 + Minv[i, 2] * m1
        if d > 0.0 and base + d > w2_hi:
            s_xy = min(s_xy, max(0.0, (w2_hi - base) / d))
        elif d < 0.0 and base + d < w2_lo:
            s_xy = min(s_xy, max(0.0, (w2_lo - base) / d))
    if s_xy < 1.0:
        out[0], out[1], out[2], out[3] = f, s_xy * m0, s_xy * m1, 0.0
        return
    for i in range(4):
        base = Minv[i, 0] * f + Minv[i, 1] * m0 + Minv[i, 2] * m1
        d = Minv[i, 3] * m2
        if d > 0.0 and base + d > w2_hi:
            s_z = min(s_z, max(0.0, (w2_hi - base) / d))
        elif d < 0.0 and base + d < w2_lo:
            s_z = min(s_z, max(0.0, (w2_lo - base) / d))
    out[0], out[1], out[2], out[3] = f, m0, m1, s_z * m2


@_jit
def _mixed(u, Minv, w2_max, out):
    """``out = clip(M⁻¹ u, 0, ω²_max)``: the rotor speeds the mixer hands the plant."""
    for i in range(4):
        wi = Minv[i, 0] * u[0] + Minv[i, 1] * u[1] + Minv[i, 2] * u[2] + Minv[i, 3] * u[3]
        out[i] = min(max(wi, 0.0), w2_max)


@_jit
def _rk3(x, w2, h, mix, m, g, J, Jinv, d, k1, k2, k3, tmp):
    """One step of Kutta's third-order method (the plant's fixed-step integrator) on the
    plant's own derivative (:func:`tcbf_drake.kernels.quadrotor_xdot`), in place."""
    quadrotor_xdot(x, w2, mix, m, g, J, Jinv, d, k1)
    for i in range(18):
        tmp[i] = x[i] + 0.5 * h * k1[i]
    quadrotor_xdot(tmp, w2, mix, m, g, J, Jinv, d, k2)
    for i in range(18):
        tmp[i] = x[i] + h * (2.0 * k2[i] - k1[i])
    quadrotor_xdot(tmp, w2, mix, m, g, J, Jinv, d, k3)
    for i in range(18):
        x[i] += h * (k1[i] + 4.0 * k2[i] + k3[i]) / 6.0


@_jit
def _static_shape(i, sf, si):
    """Whether shape ``i`` does not move (no path, no velocity)."""
    return si[i, 1] == 0 and sf[i, 16] == 0.0 and sf[i, 17] == 0.0 and sf[i, 18] == 0.0


@_jit
def backup_rollout(
    x0, u0, t0, dt, horizon, dc, a_brake, k_v, m, g, J, Jinv, kR, kW, f_lo, f_hi, mix, Minv,
    w2_lo, w2_hi, w2_max, c, rho, pn, po, sf, si, pt, pp, pf, traj,
):  # fmt: skip
    """Simulate ``u0`` for one tick from ``x0`` at ``t0``, then the backup law until rest
    (module docstring). Returns ``(status, least clearance [m], steps)``; ``traj`` (S, 18),
    when it has rows, receives the simulated states after each tick (for the tests).

    Two passes: the flight to rest first, then the obstacles, each static one rejected at
    once when the box around the simulated positions cannot reach it (the signed distance is
    1-Lipschitz: ``s(q) ≥ s(centre) − half diagonal`` for every ``q`` of the box), the others
    measured at every simulated position (moving shapes at their simulated times)."""
    steps_max = int(math.ceil(horizon / dt))
    P = np.empty((steps_max + 1, 3))
    x = x0.copy()
    P[0, 0], P[0, 1], P[0, 2] = x[0], x[1], x[2]
    d = np.zeros(6)
    for j in range(3):
        d[j] = m * dc[j]  # the held disturbance estimate, as a force
    w2 = np.empty(4)
    u = u0.copy()
    k1, k2, k3, tmp = np.empty(18), np.empty(18), np.empty(18), np.empty(18)
    status, n, tail = NOT_AT_REST, steps_max, 0.0
    for k in range(steps_max):
        _mixed(u, Minv, w2_max, w2)
        _rk3(x, w2, dt, mix, m, g, J, Jinv, d, k1, k2, k3, tmp)
        if k < traj.shape[0]:
            traj[k, :] = x
        P[k + 1, 0], P[k + 1, 1], P[k + 1, 2] = x[0], x[1], x[2]
        if not math.isfinite(x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + x[15] + x[16] + x[17]):
            return NOT_FINITE, -math.inf, k + 1
        sp = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
        om = math.sqrt(x[15] * x[15] + x[16] * x[16] + x[17] * x[17])
        if k > 0 and sp <= REST_SPEED and om <= REST_RATE and x[14] >= REST_COS_TILT:
            status, n, tail = VERIFIED, k + 1, sp / k_v
            break
        backup_input(x, dc, a_brake, k_v, m, g, J, kR, kW, f_lo, f_hi, Minv, w2_lo, w2_hi, u)
    lo0, lo1, lo2 = P[0, 0], P[0, 1], P[0, 2]
    hi0, hi1, hi2 = lo0, lo1, lo2
    for k in range(1, n + 1):
        lo0, lo1, lo2 = min(lo0, P[k, 0]), min(lo1, P[k, 1]), min(lo2, P[k, 2])
        hi0, hi1, hi2 = max(hi0, P[k, 0]), max(hi1, P[k, 1]), max(hi2, P[k, 2])
    m0, m1, m2 = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2)
    half = 0.5 * math.sqrt((hi0 - lo0) ** 2 + (hi1 - lo1) ** 2 + (hi2 - lo2) ** 2)
    least = math.inf
    for i in range(len(rho)):
        e0, e1, e2 = m0 - c[i, 0], m1 - c[i, 1], m2 - c[i, 2]
        bound = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - rho[i] - half
        if bound > 0.0:
            least = min(least, bound)
            continue
        for k in range(n + 1):
            e0, e1, e2 = P[k, 0] - c[i, 0], P[k, 1] - c[i, 1], P[k, 2] - c[i, 2]
            least = min(least, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - rho[i])
    for i in range(len(po)):
        bound = pn[i, 0] * m0 + pn[i, 1] * m1 + pn[i, 2] * m2 - po[i] - half
        if bound > 0.0:
            least = min(least, bound)
            continue
        for k in range(n + 1):
            least = min(least, pn[i, 0] * P[k, 0] + pn[i, 1] * P[k, 1] + pn[i, 2] * P[k, 2]
                        - po[i])  # fmt: skip
    zero = np.zeros(3)
    q = np.empty(3)
    for i in range(si.shape[0]):
        if not _static_shape(i, sf, si):
            continue  # a moving obstacle is the rows' (rest is no refuge from it)
        q[0], q[1], q[2] = m0, m1, m2
        bound = shape_geometry_one(i, q, zero, t0, sf, si, pt, pp, pf)[0] - half
        if bound > 0.0:
            least = min(least, bound)
            continue
        for k in range(n + 1):
            q[0], q[1], q[2] = P[k, 0], P[k, 1], P[k, 2]
            least = min(least, shape_geometry_one(i, q, zero, t0 + k * dt, sf, si, pt, pp, pf)[0])
    if least < tail:  # (0 unless at rest)
        return ENTERED, least, n
    return status, least, n
