"""Compiled kernels of the per-tick hot paths (Numba), with the pure-Python forms as reference.

Each kernel here is the float-only, fixed-size arithmetic of a function written out elsewhere
in plain Python (the *reference form*, cited in each docstring). The systems call the kernel
when :data:`ENABLED`; otherwise, or when ``TCBF_DRAKE_JIT=0`` is set before the import, the
reference form. The same operations in the same order, so the results agree to rounding
(tests/test_speed_equivalence.py compares every kernel with its reference form, and whole
flights with the kernels on and off).

Why: a tick of the default flight is ~30 Python callbacks' worth of small-array numpy calls
(~1 µs each, whatever the size) on 3- to 18-vectors; compiled, the arithmetic costs
nanoseconds and what remains is the callback itself (``python -m benchmarks.flight_profile``).

Kernels compile on first use (≈ 0.5 s each) and are cached on disk (Numba's cache, in
``numba.config.CACHE_DIR``; this module sets it to ``~/.cache/tcbf_drake/numba/<digest>`` when
``NUMBA_CACHE_DIR`` is unset, without writing into ``os.environ``,
so that nothing is written next to the sources, and a folder per digest of the sources, so that
an edit of a called kernel's module is never served from a stale cache).
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np


def _sources_digest() -> str:
    """A digest of the package's Python sources. Numba's cache checks only the file that
    defines a compiled function, not the files of the compiled functions it calls (a tick in
    ``safety/braking_tick.py`` inlines the distances of ``core/shapes.py``): so the cache lives
    in a folder per digest, and any edit of any source starts a fresh cache."""
    import hashlib

    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        try:
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
        except OSError:
            continue
    return h.hexdigest()[:16]


def _cache_dir() -> str:
    """``~/.cache/tcbf_drake/numba/<digest of the sources>``, or a temporary folder when that
    is not writable."""
    digest = _sources_digest()
    for base in (Path.home() / ".cache", Path(tempfile.gettempdir())):
        path = base / "tcbf_drake" / "numba" / digest
        try:
            path.mkdir(parents=True, exist_ok=True)
            if os.access(path, os.W_OK):
                return str(path)
        except OSError:
            continue
    return tempfile.mkdtemp(prefix="tcbf_drake_numba_")


ENABLED = os.environ.get("TCBF_DRAKE_JIT", "1") != "0"
#: The folder of Numba's disk cache ("" without Numba).
CACHE_DIR = ""
try:
    if not ENABLED:
        raise ImportError
    from numba import config as _numba_config
    from numba import njit

    # Numba's own setting, not the process's environment (nothing is written into os.environ,
    # so child processes and other libraries see the environment the user set): Numba reads
    # config.CACHE_DIR when a function is decorated and keeps a value set here unless a
    # NUMBA_* variable of the environment changes. NUMBA_CACHE_DIR set by the user wins.
    if not _numba_config.CACHE_DIR:
        _numba_config.CACHE_DIR = _cache_dir()
    CACHE_DIR = _numba_config.CACHE_DIR
    _jit = njit(cache=True, nogil=True, error_model="numpy")
except ImportError:  # no Numba, or disabled: the systems use the reference forms
    ENABLED = False

    def _jit(f):
        return f


# -- SE(3) controller (reference: tcbf_drake.nominal.se3.SE3Controller.compute_both) ----------
@_jit
def _frame(F0, F1, F2, G0, G1, G2, psi, psid):
    """Columns of ``R_d`` and their rates from ``F`` and ``Ḟ = G`` (se3._frame)."""
    n = math.sqrt(F0 * F0 + F1 * F1 + F2 * F2)
    z0, z1, z2 = F0 / n, F1 / n, F2 / n
    k = z0 * G0 + z1 * G1 + z2 * G2
    zd0, zd1, zd2 = (G0 - k * z0) / n, (G1 - k * z1) / n, (G2 - k * z2) / n
    cp, sp = math.cos(psi), math.sin(psi)
    sd0, sd1 = -psid * sp, psid * cp
    c0, c1, c2 = z1 * 0.0 - z2 * sp, z2 * cp - z0 * 0.0, z0 * sp - z1 * cp
    nc = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    y0, y1, y2 = c0 / nc, c1 / nc, c2 / nc
    # d/dt (b_z × σ) = ḃ_z × σ + b_z × σ̇
    e0, e1, e2 = zd1 * 0.0 - zd2 * sp, zd2 * cp - zd0 * 0.0, zd0 * sp - zd1 * cp
    f0, f1, f2 = z1 * 0.0 - z2 * sd1, z2 * sd0 - z0 * 0.0, z0 * sd1 - z1 * sd0
    cd0, cd1, cd2 = e0 + f0, e1 + f1, e2 + f2
    k = y0 * cd0 + y1 * cd1 + y2 * cd2
    yd0, yd1, yd2 = (cd0 - k * y0) / nc, (cd1 - k * y1) / nc, (cd2 - k * y2) / nc
    x0, x1, x2 = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0
    g0, g1, g2 = yd1 * z2 - yd2 * z1, yd2 * z0 - yd0 * z2, yd0 * z1 - yd1 * z0
    h0, h1, h2 = y1 * zd2 - y2 * zd1, y2 * zd0 - y0 * zd2, y0 * zd1 - y1 * zd0
    return (
        x0,
        x1,
        x2,
        y0,
        y1,
        y2,
        z0,
        z1,
        z2,
        g0 + h0,
        g1 + h1,
        g2 + h2,
        yd0,
        yd1,
        yd2,
        zd0,
        zd1,
        zd2,
    )


@_jit
def _flat_omega(a0, a1, a2, j0, j1, j2, psi, psid, g):
    """``Ω_d`` of the reference (se3.flat_angular_velocity)."""
    f = _frame(a0, a1, a2 + g, j0, j1, j2, psi, psid)
    return (
        f[6] * f[12] + f[7] * f[13] + f[8] * f[14],
        f[0] * f[15] + f[1] * f[16] + f[2] * f[17],
        f[3] * f[9] + f[4] * f[10] + f[5] * f[11],
    )


@_jit
def se3_control(x, r, p, J, out):
    """``out = (u_nom (4), a_nom (3))`` of the SE(3) law; ``p = (m, g, k_p, k_v, k_R, k_Ω, h,
    tan(max_tilt), f_min_fraction)``, ``J`` (3, 3)."""
    m, g, kp, kv, kR, kW, h, tan_tilt, fmin = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    F0 = m * r[6] - kp * (x[0] - r[0]) - kv * (x[3] - r[3])
    F1 = m * r[7] - kp * (x[1] - r[1]) - kv * (x[4] - r[4])
    F2 = m * (r[8] + g) - kp * (x[2] - r[2]) - kv * (x[5] - r[5])
    mg = m * g
    if not (math.isfinite(F0) and math.isfinite(F1) and math.isfinite(F2)):
        F0, F1, F2 = 0.0, 0.0, mg
    else:  # the thrust cone (SE3Controller.thrust_cone)
        F2 = max(F2, fmin * mg)
        horizontal = math.hypot(F0, F1)
        limit = tan_tilt * F2
        scale = 1.0 if horizontal <= limit else limit / horizontal
        F0, F1 = F0 * scale, F1 * scale
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        x[6],
        x[7],
        x[8],
        x[9],
        x[10],
        x[11],
        x[12],
        x[13],
        x[14],
    )
    wx, wy, wz = x[15], x[16], x[17]
    f = F0 * r02 + F1 * r12 + F2 * r22
    fr = _frame(F0, F1, F2, 0.0, 0.0, 0.0, r[15], 0.0)
    d00, d01, d02, d10, d11, d12, d20, d21, d22 = (
        fr[0],
        fr[1],
        fr[2],
        fr[3],
        fr[4],
        fr[5],
        fr[6],
        fr[7],
        fr[8],
    )
    psi, psid = r[15], r[16]
    Od = _flat_omega(r[6], r[7], r[8], r[9], r[10], r[11], psi, psid, g)
    Op = _flat_omega(
        r[6] + h * r[9], r[7] + h * r[10], r[8] + h * r[11],
        r[9] + h * r[12], r[10] + h * r[13], r[11] + h * r[14],
        psi + h * psid, psid, g,
    )  # fmt: skip
    Om = _flat_omega(
        r[6] - h * r[9], r[7] - h * r[10], r[8] - h * r[11],
        r[9] - h * r[12], r[10] - h * r[13], r[11] - h * r[14],
        psi - h * psid, psid, g,
    )  # fmt: skip
    Odd0, Odd1, Odd2 = (
        (Op[0] - Om[0]) / (2 * h),
        (Op[1] - Om[1]) / (2 * h),
        (Op[2] - Om[2]) / (2 * h),
    )
    # T = R^T R_d: T[i][k] = c_i . d_k with c_i the columns of R, d_k those of R_d
    T00 = r00 * d00 + r10 * d01 + r20 * d02
    T01 = r00 * d10 + r10 * d11 + r20 * d12
    T02 = r00 * d20 + r10 * d21 + r20 * d22
    T10 = r01 * d00 + r11 * d01 + r21 * d02
    T11 = r01 * d10 + r11 * d11 + r21 * d12
    T12 = r01 * d20 + r11 * d21 + r21 * d22
    T20 = r02 * d00 + r12 * d01 + r22 * d02
    T21 = r02 * d10 + r12 * d11 + r22 * d12
    T22 = r02 * d20 + r12 * d21 + r22 * d22
    q0 = T00 * Od[0] + T01 * Od[1] + T02 * Od[2]
    q1 = T10 * Od[0] + T11 * Od[1] + T12 * Od[2]
    q2 = T20 * Od[0] + T21 * Od[1] + T22 * Od[2]
    qd0 = T00 * Odd0 + T01 * Odd1 + T02 * Odd2
    qd1 = T10 * Odd0 + T11 * Odd1 + T12 * Odd2
    qd2 = T20 * Odd0 + T21 * Odd1 + T22 * Odd2
    # e_R = 1/2 (d2.c1 - c2.d1, d0.c2 - c0.d2, d1.c0 - c1.d0)
    eR0 = 0.5 * ((d20 * r01 + d21 * r11 + d22 * r21) - (r02 * d10 + r12 * d11 + r22 * d12))
    eR1 = 0.5 * ((d00 * r02 + d01 * r12 + d02 * r22) - (r00 * d20 + r10 * d21 + r20 * d22))
    eR2 = 0.5 * ((d10 * r00 + d11 * r10 + d12 * r20) - (r01 * d00 + r11 * d01 + r21 * d02))
    eW0, eW1, eW2 = wx - q0, wy - q1, wz - q2
    wq0, wq1, wq2 = wy * q2 - wz * q1, wz * q0 - wx * q2, wx * q1 - wy * q0
    t0 = -kR * eR0 - kW * eW0 - wq0 + qd0
    t1 = -kR * eR1 - kW * eW1 - wq1 + qd1
    t2 = -kR * eR2 - kW * eW2 - wq2 + qd2
    Jw0 = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    Jw1 = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    Jw2 = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    out[0] = f
    out[1] = J[0, 0] * t0 + J[0, 1] * t1 + J[0, 2] * t2 + (wy * Jw2 - wz * Jw1)
    out[2] = J[1, 0] * t0 + J[1, 1] * t1 + J[1, 2] * t2 + (wz * Jw0 - wx * Jw2)
    out[3] = J[2, 0] * t0 + J[2, 1] * t1 + J[2, 2] * t2 + (wx * Jw1 - wy * Jw0)
    out[4] = F0 / m
    out[5] = F1 / m
    out[6] = F2 / m - g
    return out


# -- the plant (reference: tcbf_drake.quadrotor.plant._quadrotor_dynamics_float) -----------------
@_jit
def quadrotor_xdot(x, w2, mix, m, g, J, Jinv, d, out):
    """``out = ẋ2`` for squared rotor speeds ``w2`` through the mixer matrix ``mix`` and the
    disturbance ``d = (F_W, τ_B)``."""
    f = mix[0, 0] * w2[0] + mix[0, 1] * w2[1] + mix[0, 2] * w2[2] + mix[0, 3] * w2[3]
    M0 = mix[1, 0] * w2[0] + mix[1, 1] * w2[1] + mix[1, 2] * w2[2] + mix[1, 3] * w2[3]
    M1 = mix[2, 0] * w2[0] + mix[2, 1] * w2[1] + mix[2, 2] * w2[2] + mix[2, 3] * w2[3]
    M2 = mix[3, 0] * w2[0] + mix[3, 1] * w2[1] + mix[3, 2] * w2[2] + mix[3, 3] * w2[3]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        x[6],
        x[7],
        x[8],
        x[9],
        x[10],
        x[11],
        x[12],
        x[13],
        x[14],
    )
    wx, wy, wz = x[15], x[16], x[17]
    fm = f / m
    out[0], out[1], out[2] = x[3], x[4], x[5]
    out[3] = r02 * fm + d[0] / m
    out[4] = r12 * fm + d[1] / m
    out[5] = r22 * fm - g + d[2] / m
    out[6], out[7], out[8] = r01 * wz - r02 * wy, r02 * wx - r00 * wz, r00 * wy - r01 * wx
    out[9], out[10], out[11] = r11 * wz - r12 * wy, r12 * wx - r10 * wz, r10 * wy - r11 * wx
    out[12], out[13], out[14] = r21 * wz - r22 * wy, r22 * wx - r20 * wz, r20 * wy - r21 * wx
    hx = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    hy = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    hz = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    mx = M0 + d[3] - (wy * hz - wz * hy)
    my = M1 + d[4] - (wz * hx - wx * hz)
    mz = M2 + d[5] - (wx * hy - wy * hx)
    out[15] = Jinv[0, 0] * mx + Jinv[0, 1] * my + Jinv[0, 2] * mz
    out[16] = Jinv[1, 0] * mx + Jinv[1, 1] * my + Jinv[1, 2] * mz
    out[17] = Jinv[2, 0] * mx + Jinv[2, 1] * my + Jinv[2, 2] * mz
    return out


# -- sphere barriers (reference: SphereAccelerationRows.rows, PaperTransferredBarrier) ----------
@_jit
def sphere_acceleration_rows(x2, c, rho2, k1, k2, eps, A, b, b1):
    """Rows of the acceleration formulation, ``A_i = 2 d_i``,
    ``b_i = −k2 b1_i − 2‖v‖² − 2 k1 d_i·v + 2 ε ‖d_i‖`` (reduced_order.SphereAccelerationRows)."""
    vx, vy, vz = x2[3], x2[4], x2[5]
    vv = vx * vx + vy * vy + vz * vz
    for i in range(c.shape[0]):
        d0, d1, d2 = x2[0] - c[i, 0], x2[1] - c[i, 1], x2[2] - c[i, 2]
        dv = d0 * vx + d1 * vy + d2 * vz
        dd = d0 * d0 + d1 * d1 + d2 * d2
        b1[i] = 2.0 * dv + k1 * (dd - rho2[i])
        bi = -k2 * b1[i] - 2.0 * vv - (2.0 * k1) * dv
        if eps != 0.0:
            bi += (2.0 * eps) * math.sqrt(dd)
        b[i] = bi
        A[i, 0], A[i, 1], A[i, 2] = 2.0 * d0, 2.0 * d1, 2.0 * d2


@_jit
def sphere_b2(x2, c, rho2, k1, phi0, out):
    """``b2_i = 2 d_i·v + k1 (‖d_i‖² − ρ_i²) − φ(0)`` (PaperTransferredBarrier.V_and_b2)."""
    for i in range(c.shape[0]):
        d0, d1, d2 = x2[0] - c[i, 0], x2[1] - c[i, 1], x2[2] - c[i, 2]
        out[i] = (
            2.0 * (d0 * x2[3] + d1 * x2[4] + d2 * x2[5])
            + k1 * (d0 * d0 + d1 * d1 + d2 * d2 - rho2[i])
            - phi0
        )
    return out


# -- the filter's one-half-space fast path (reference: QpStages.one_row) ----------------------
@_jit
def one_row(w, A, lb, b, G, h, tol, out):
    """The projection of ``w`` onto the row it violates most (by distance) among those ``lb``
    keeps, written to ``out``; returns whether it is accepted (every other row and ``G u ≤ h``
    hold without tolerance, that row to ``tol``)."""
    n, m = A.shape
    best, i = -np.inf, -1
    for k in range(n):
        s = 0.0
        nn = 0.0
        for j in range(m):
            s += A[k, j] * w[j]
            nn += A[k, j] * A[k, j]
        gap = lb[k] - s
        if nn > 0.0:
            dist = gap / math.sqrt(nn)
            if dist > best:
                best, i = dist, k
    if i < 0 or not best > 0.0:
        return False
    s = 0.0
    nn = 0.0
    for j in range(m):
        s += A[i, j] * w[j]
        nn += A[i, j] * A[i, j]
    t = (lb[i] - s) / nn
    for j in range(m):
        out[j] = w[j] + t * A[i, j]
    for k in range(n):
        s = 0.0
        for j in range(m):
            s += A[k, j] * out[j]
        res = b[k] - s
        if k == i:
            if res > tol:
                return False
        elif res > 0.0:
            return False
    for k in range(G.shape[0]):
        s = 0.0
        for j in range(m):
            s += G[k, j] * out[j]
        if s - h[k] > 0.0:
            return False
    return True


# -- the acceleration formulation's realisation (reference: formulations.thrust_vector_correction)
@_jit
def _e_R(r00, r01, r02, r10, r11, r12, r20, r21, r22, w0, w1, w2, cp, sp):
    n = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    z0, z1, z2 = w0 / n, w1 / n, w2 / n
    c0, c1, c2 = -z2 * sp, z2 * cp, z0 * sp - z1 * cp
    nc = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    y0, y1, y2 = c0 / nc, c1 / nc, c2 / nc
    x0, x1, x2 = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0
    return (
        0.5 * (z0 * r01 + z1 * r11 + z2 * r21 - (r02 * y0 + r12 * y1 + r22 * y2)),
        0.5 * (x0 * r02 + x1 * r12 + x2 * r22 - (r00 * z0 + r10 * z1 + r20 * z2)),
        0.5 * (y0 * r00 + y1 * r10 + y2 * r20 - (r01 * x0 + r11 * x1 + r21 * x2)),
    )


@_jit
def thrust_vector_correction(x2, u_nom, a_nom, a, mass, gravity, Jk, out):
    """``u_nom`` corrected from ``a_nom`` to ``a`` by the geometric attitude map."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        x2[6],
        x2[7],
        x2[8],
        x2[9],
        x2[10],
        x2[11],
        x2[12],
        x2[13],
        x2[14],
    )
    f = u_nom[0] + mass * (
        (a[0] - a_nom[0]) * r02 + (a[1] - a_nom[1]) * r12 + (a[2] - a_nom[2]) * r22
    )
    psi = math.atan2(r10, r00)
    cp, sp = math.cos(psi), math.sin(psi)
    e1 = _e_R(r00, r01, r02, r10, r11, r12, r20, r21, r22, a[0], a[1], a[2] + gravity, cp, sp)
    e0 = _e_R(
        r00, r01, r02, r10, r11, r12, r20, r21, r22, a_nom[0], a_nom[1], a_nom[2] + gravity, cp, sp
    )
    d0, d1, d2 = e1[0] - e0[0], e1[1] - e0[1], e1[2] - e0[2]
    out[0] = f
    out[1] = u_nom[1] - (Jk[0, 0] * d0 + Jk[0, 1] * d1 + Jk[0, 2] * d2)
    out[2] = u_nom[2] - (Jk[1, 0] * d0 + Jk[1, 1] * d1 + Jk[1, 2] * d2)
    out[3] = u_nom[3] - (Jk[2, 0] * d0 + Jk[2, 1] * d1 + Jk[2, 2] * d2)
    return out


# -- the deadlock-breaking push (reference: formulations.circulation_push and
#    AccelerationFormulation.adjust_nominal) --------------------------------------------------
@_jit
def acceleration_push(a_nom, v, A, b, k_b1, kappa, out):
    """``out = a_nom + push`` for the rows ``a_nom`` violates (``A a_nom < b``)."""
    dr0, dr1, dr2 = a_nom[0] + k_b1 * v[0], a_nom[1] + k_b1 * v[1], a_nom[2] + k_b1 * v[2]
    p0, p1 = 0.0, 0.0
    for i in range(A.shape[0]):
        s = A[i, 0] * a_nom[0] + A[i, 1] * a_nom[1] + A[i, 2] * a_nom[2]
        if not s < b[i]:
            continue
        nrm = math.sqrt(A[i, 0] * A[i, 0] + A[i, 1] * A[i, 1] + A[i, 2] * A[i, 2])
        if not nrm > 0.0:
            continue
        n0, n1, n2 = A[i, 0] / nrm, A[i, 1] / nrm, A[i, 2] / nrm
        corr = (b[i] - s) / nrm
        nd = n0 * dr0 + n1 * dr1 + n2 * dr2
        t0, t1, t2 = dr0 - nd * n0, dr1 - nd * n1, dr2 - nd * n2
        k = kappa * corr - math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        if k > 0.0:
            p0 -= k * n1
            p1 += k * n0
    out[0], out[1], out[2] = a_nom[0] + p0, a_nom[1] + p1, a_nom[2]
    return out


_WARM = False


#: [s] How long :func:`warm_up` runs before it says it is compiling (a load from Numba's disk
#: cache takes well under this; compiling on a new machine takes ~20 s).
NOTICE_AFTER_S = 1.0


def _notice() -> None:
    import sys

    print(
        "[tcbf-drake] compiling the filter's kernels (once per machine: Numba caches them in "
        f"{CACHE_DIR or 'its cache'}; about 20 s) ...",
        file=sys.stderr,
        flush=True,
    )


#: Warm-ups of compiled ticks that live beside their owners (the braking formulation's,
#: :mod:`tcbf_drake.safety.braking_tick`), registered when their module is imported; this
#: module imports none of them (it is the ground floor).
_OWNER_WARM_UPS: list = []
_OWNERS_WARM: set = set()


def register_warm_up(fn) -> None:
    """Have :func:`warm_up` also run ``fn()`` (once per process): for a compiled tick defined
    beside its owner, which calls this at its import."""
    if fn not in _OWNER_WARM_UPS:
        _OWNER_WARM_UPS.append(fn)


def warm_up(notice=_notice) -> None:
    """Compile (or load from the cache) every kernel now, on representative arguments; once
    per process (:func:`tcbf_drake.simulate.simulate` calls it before its clock starts, so a
    flight's real-time factor does not include compilation), and each registered owner's
    kernel (:func:`register_warm_up`) once, even if it was imported after a first call. If
    that takes longer than :data:`NOTICE_AFTER_S` (a compile, not a cache load),
    ``notice()`` is called once, while it runs (default: one line on stderr; ``None``:
    silent)."""
    global _WARM
    pending = [fn for fn in _OWNER_WARM_UPS if fn not in _OWNERS_WARM]
    if not ENABLED or (_WARM and not pending):
        return
    import threading

    timer = threading.Timer(NOTICE_AFTER_S, notice) if notice is not None else None
    if timer is not None:
        timer.daemon = True
        timer.start()
    try:
        if not _WARM:
            _warm_up()
            _warm_up_ticks()
            _WARM = True
        for fn in pending:
            fn()
            _OWNERS_WARM.add(fn)
    finally:
        if timer is not None:
            timer.cancel()


def _warm_up() -> None:
    x = np.zeros(18)
    x[6] = x[10] = x[14] = 1.0
    J = np.eye(3) * 1e-3
    se3_control(
        x, np.zeros(17), np.array([0.5, 9.81, 8, 4, 300, 35, 1e-3, 1.7, 0.2]), J, np.zeros(7)
    )
    quadrotor_xdot(x, np.ones(4), np.eye(4), 0.5, 9.81, J, J, np.zeros(6), np.zeros(18))
    c, r2 = np.ones((2, 3)), np.ones(2)
    A, b, b1 = np.zeros((2, 3)), np.zeros(2), np.zeros(2)
    sphere_acceleration_rows(x, c, r2, 1.0, 1.0, 0.1, A, b, b1)
    sphere_b2(x, c, r2, 1.0, 0.0, np.zeros(2))
    one_row(np.zeros(3), A + 1.0, b, b, A, b, 1e-6, np.zeros(3))
    thrust_vector_correction(x, np.ones(4), np.zeros(3), np.ones(3), 0.5, 9.81, J, np.zeros(4))
    acceleration_push(np.zeros(3), np.zeros(3), A + 1.0, b + 1.0, 1.0, 0.5, np.zeros(3))
    tel = np.zeros(12 + 2 + 1)
    acceleration_tick(
        x, np.ones(4), np.zeros(3), True, c, r2, 1.0, 1.0, 0.1, A, b, np.zeros(3), np.ones(3),
        0.5, 0.5, 9.81, J, 1e-6, np.ones((3, 3)), True, True, np.zeros((2, 3)), np.zeros(2),
        np.zeros(2), np.zeros(4), tel,
    )  # fmt: skip


# -- the exact hard stage (reference: tcbf_drake.safety.ldp with SciPy's NNLS, and
#    QpStages.pruned / hard_stage) ------------------------------------------------------------
@_jit
def nnls(A, b, maxiter, x):
    """Lawson–Hanson active-set NNLS (Lawson & Hanson 1974, ch. 23, as SciPy's ``nnls``):
    ``x = argmin_{x ≥ 0} ‖A x − b‖``, written to ``x``; returns 0, or 1 at the iteration
    limit. The passive set's least squares by LAPACK's ``gelsd`` (``np.linalg.lstsq``)."""
    M, n = A.shape
    for j in range(n):
        x[j] = 0.0
    passive = np.zeros(n, dtype=np.bool_)
    scale = 1.0
    for i in range(M):
        for j in range(n):
            scale = max(scale, abs(A[i, j]))
    tol = 10.0 * max(M, n) * 2.220446049250313e-16 * scale
    w = A.T @ b
    it = 0
    while True:
        t, wmax = -1, tol
        for j in range(n):
            if not passive[j] and w[j] > wmax:
                t, wmax = j, w[j]
        if t < 0:
            return 0
        passive[t] = True
        while True:
            it += 1
            if it > maxiter:
                return 1
            idx = np.flatnonzero(passive)
            z = np.linalg.lstsq(np.ascontiguousarray(A[:, idx]), b)[0]
            if z.min() > 0.0:
                for k in range(idx.shape[0]):
                    x[idx[k]] = z[k]
                break
            alpha = np.inf
            for k in range(idx.shape[0]):
                if z[k] <= 0.0:
                    j = idx[k]
                    alpha = min(alpha, x[j] / (x[j] - z[k]))
            for k in range(idx.shape[0]):
                j = idx[k]
                x[j] += alpha * (z[k] - x[j])
                if x[j] <= tol:
                    x[j] = 0.0
                    passive[j] = False
        w = A.T @ (b - A @ x)


@_jit
def ldp_project(u0, C, d, out):
    """``out = argmin ‖u − u0‖ s.t. C u ≥ d`` by least-distance programming (ldp.project):
    returns 0 (ok), 1 (infeasible) or 2 (NNLS failed)."""
    n, m = C.shape
    E = np.empty((m + 1, n))
    for i in range(n):
        s = 0.0
        for j in range(m):
            E[j, i] = C[i, j]
            s += C[i, j] * u0[j]
        E[m, i] = d[i] - s
    f = np.zeros(m + 1)
    f[m] = 1.0
    y = np.empty(n)
    if nnls(E, f, 3 * n, y):
        return 2
    r = E @ y - f
    if abs(r[m]) < 1e-12:
        return 1
    for j in range(m):
        out[j] = u0[j] - r[j] / r[m]
    return 0


@_jit
def hard_stage(target, A, b, G, h, V, prune, tol, out):
    """The hard stage solved exactly: rows that cannot be active over the input polytope's
    vertices ``V`` relaxed (if ``prune``), the projection of ``target`` onto ``{A u ≥ b,
    G u ≤ h}`` by :func:`ldp_project`, accepted if its residual against *all* rows is ≤
    ``tol``. Returns whether ``out`` holds the accepted solution."""
    N, m = A.shape
    keep = np.ones(N, dtype=np.bool_)
    if prune:
        for i in range(N):
            mn = np.inf
            for k in range(V.shape[0]):
                s = 0.0
                for j in range(m):
                    s += A[i, j] * V[k, j]
                mn = min(mn, s)
            keep[i] = not (mn >= b[i] + tol)
    n_keep = 0
    for i in range(N):
        n_keep += keep[i]
    K = G.shape[0]
    C = np.empty((n_keep + K, m))
    d = np.empty(n_keep + K)
    r = 0
    for i in range(N):
        if keep[i]:
            for j in range(m):
                C[r, j] = A[i, j]
            d[r] = b[i]
            r += 1
    for k in range(K):
        for j in range(m):
            C[r, j] = -G[k, j]
        d[r] = -h[k]
        r += 1
    if ldp_project(target, C, d, out) != 0:
        return False
    for i in range(N):
        s = 0.0
        for j in range(m):
            s += A[i, j] * out[j]
        if b[i] - s > tol:
            return False
    for k in range(K):
        s = 0.0
        for j in range(m):
            s += G[k, j] * out[j]
        if s - h[k] > tol:
            return False
    return True


@_jit
def _finite_norm_diff(u, v):
    """``‖u − v‖`` scaled against overflow, capped at 1e300 (filter._finite_norm)."""
    scale = 0.0
    for j in range(u.shape[0]):
        scale = max(scale, abs(u[j] - v[j]))
    if not math.isfinite(scale):
        return 1e300
    if scale == 0.0:
        return 0.0
    t = 0.0
    for j in range(u.shape[0]):
        t += ((u[j] - v[j]) / scale) ** 2
    r = scale * math.sqrt(t)
    return r if r < 1e300 else 1e300


# -- a whole filter tick of the acceleration formulation on sphere barriers (reference:
#    TcbfFilter._tick with AccelerationFormulation and SphereAccelerationRows) ----------------
#: :func:`acceleration_tick` finished the tick (the outputs are written).
TICK_DONE = 0
#: :func:`acceleration_tick` met a case it leaves to the general path (non-finite data, an
#: absurd nominal, or a QP the one-half-space projection does not solve): nothing is written.
TICK_GENERAL = 1


@_jit
def acceleration_tick(
    x2, u_nom, a_in, has_a, c, rho2, k1, k2, eps, G, h, center, reach, kappa, m, g, Jk, tol,
    V, prune, full, A, b, b1, u_out, tel,
):  # fmt: skip
    """One tick of the acceleration formulation's filter for the common cases: the nominal
    passes (``u = u_nom``), or the one-half-space projection solves the QP, or (``full``:
    the filter's exact solver) :func:`hard_stage` does, with the vertices ``V`` for pruning
    (``prune``). Writes ``u_out``
    (4) and the telemetry ``tel`` (status, slack, min_b2, active_rows, intervention,
    u_nom (4), b2 (N), qp_solution (3), realisation_error) and returns :data:`TICK_DONE`, or
    returns :data:`TICK_GENERAL`. ``A``, ``b``, ``b1`` are work arrays (N×3, N, N)."""
    N = c.shape[0]
    u_sum = u_nom[0] + u_nom[1] + u_nom[2] + u_nom[3]
    if not math.isfinite(u_sum):
        return TICK_GENERAL
    # the nominal decision (AccelerationFormulation.nominal)
    if has_a and math.isfinite(a_in[0] + a_in[1] + a_in[2]):
        w0, w1, w2 = a_in[0], a_in[1], a_in[2]
    else:
        fm = u_nom[0] / m
        w0, w1, w2 = fm * x2[8], fm * x2[11], fm * x2[14] - g
    sphere_acceleration_rows(x2, c, rho2, k1, k2, eps, A, b, b1)
    if not finite_with_rows(u_sum + w0 + w1 + w2, x2, A, b, b1):
        return TICK_GENERAL
    if abs(w0 - center[0]) > reach[0] or abs(w1 - center[1]) > reach[1]:
        return TICK_GENERAL
    if abs(w2 - center[2]) > reach[2]:
        return TICK_GENERAL
    feasible = True
    for i in range(N):
        if b[i] - (A[i, 0] * w0 + A[i, 1] * w1 + A[i, 2] * w2) > 0.0:
            feasible = False
            break
    if feasible:
        for k in range(G.shape[0]):
            if G[k, 0] * w0 + G[k, 1] * w1 + G[k, 2] * w2 - h[k] > 0.0:
                feasible = False
                break
    wn = np.empty(3)
    wn[0], wn[1], wn[2] = w0, w1, w2
    if feasible:  # u_nom itself
        for j in range(4):
            u_out[j] = u_nom[j]
        w = wn
    else:
        target = np.empty(3)
        if kappa != 0.0:
            acceleration_push(wn, x2[3:6], A, b, k1, kappa, target)
            if not math.isfinite(target[0] + target[1] + target[2]):
                target[:] = wn
        else:
            target[:] = wn
        w = np.empty(3)
        if not one_row(target, A, b, b, G, h, tol, w):
            if not (full and hard_stage(target, A, b, G, h, V, prune, tol, w)):
                return TICK_GENERAL
        thrust_vector_correction(x2, u_nom, wn, w, m, g, Jk, u_out)
        if not math.isfinite(u_out[0] + u_out[1] + u_out[2] + u_out[3]):
            return TICK_GENERAL
    acceleration_telemetry(x2, u_nom, u_out, w, A, b, b1, m, g, tol, tel)
    return TICK_DONE


@_jit
def clip_into_box(T, Tinv, lo, hi, u, u_ref, out):
    """When ``T u`` leaves the box ``lo ≤ T u ≤ hi`` by more than rounding (1e-9 of the box),
    write into ``out`` the input the actuators would make of it, ``T⁻¹ clip(T u)``, and return
    ``‖out − u_ref‖``; else return ``-1.0`` and write nothing (``u`` is never written)."""
    n = u.shape[0]
    tol = 0.0
    for i in range(n):
        tol = max(tol, max(abs(lo[i]), abs(hi[i])))
    tol = 1e-9 * (1.0 + tol)
    w = T @ u
    outside = False
    for i in range(n):
        if not (w[i] >= lo[i] - tol and w[i] <= hi[i] + tol):
            outside = True
    if not outside:
        return -1.0
    for i in range(n):
        if not math.isfinite(w[i]):
            w[i] = 0.5 * (lo[i] + hi[i])
        w[i] = min(max(w[i], lo[i]), hi[i])
    c = Tinv @ w
    for i in range(n):
        out[i] = c[i]
    return _finite_norm_diff(out, u_ref)


@_jit
def finite_with_rows(total, x2, A, b, b1):
    """Whether ``total`` plus every entry of the state ``x2`` and of the rows ``A`` (·, 3),
    ``b``, ``b1`` is finite: one reduction (a sum is finite iff every term is, or it overflows,
    and then the tick takes the general path)."""
    for i in range(x2.shape[0]):
        total += x2[i]
    for i in range(A.shape[0]):
        total += A[i, 0] + A[i, 1] + A[i, 2] + b[i] + b1[i]
    return math.isfinite(total)


@_jit
def acceleration_telemetry(x2, u_nom, u_out, w, A, b, b1, m, g, tol, tel):
    """The telemetry of a hard-stage tick on the acceleration ``w`` (status, slack, min_b2,
    active_rows, intervention, u_nom (4), b2 (N), qp_solution (3), realisation_error), shared
    by :func:`acceleration_tick` and the braking formulation's tick."""
    N = A.shape[0]
    fm = u_out[0] / m
    e0, e1, e2 = fm * x2[8] - w[0], fm * x2[11] - w[1], fm * x2[14] - g - w[2]
    err = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    active = 0
    min_b2 = np.inf
    for i in range(N):
        if abs(A[i, 0] * w[0] + A[i, 1] * w[1] + A[i, 2] * w[2] - b[i]) <= tol:
            active += 1
        min_b2 = min(min_b2, b1[i])
        tel[9 + i] = b1[i]
    for j in range(4):
        tel[5 + j] = u_nom[j]
    tel[0], tel[1], tel[2], tel[3] = 0.0, 0.0, min_b2, float(active)
    tel[4] = _finite_norm_diff(u_out, u_nom)
    tel[9 + N], tel[10 + N], tel[11 + N] = w[0], w[1], w[2]
    tel[12 + N] = err if math.isfinite(err) else 1e300


@_jit
def paper_rows(x2, c, rho2, k1, k2, r0, phi0, m, g, A, b, b2):
    """Rows of eq. (19) for the paper's instance with ``α_e(s) = k_b2 s``
    (PaperTransferredBarrier.fast_qp_rows): ``A_i = (2 d_i·R e3 / m, 0, 0, 0)``,
    ``b_i = r(0) − 2‖v‖² − k_b2 b2_i − 2 k_b1 d_i·v + 2 g d_i,z``."""
    vx, vy, vz = x2[3], x2[4], x2[5]
    vv = vx * vx + vy * vy + vz * vz
    for i in range(c.shape[0]):
        d0, d1, d2 = x2[0] - c[i, 0], x2[1] - c[i, 1], x2[2] - c[i, 2]
        dv = d0 * vx + d1 * vy + d2 * vz
        b2[i] = 2.0 * dv + k1 * (d0 * d0 + d1 * d1 + d2 * d2 - rho2[i]) - phi0
        A[i, 0] = (2.0 / m) * (d0 * x2[8] + d1 * x2[11] + d2 * x2[14])
        A[i, 1], A[i, 2], A[i, 3] = 0.0, 0.0, 0.0
        b[i] = (r0 - 2.0 * vv) - k2 * b2[i] - (2.0 * k1) * dv + (2.0 * g) * d2


@_jit
def paper_tick(x2, u_nom, c, rho2, k1, k2, r0, phi0, m, g, G, h, center, reach, tol,
               V, prune, full, A, b, b2, u_out, tel):  # fmt: skip
    """One tick of the paper formulation's filter (Algorithm 1, eq. 19) for the common cases
    (see :func:`acceleration_tick`); the decision is ``u2`` itself (realisation error 0)."""
    N = c.shape[0]
    total = 0.0
    for j in range(4):
        total += u_nom[j]
    if not math.isfinite(total):
        return TICK_GENERAL
    paper_rows(x2, c, rho2, k1, k2, r0, phi0, m, g, A, b, b2)
    total += total  # the Python path adds u_nom twice (as u and as w_nom)
    for i in range(x2.shape[0]):
        total += x2[i]
    for i in range(N):
        total += A[i, 0] + b[i] + b2[i]
    if not math.isfinite(total):
        return TICK_GENERAL
    for j in range(4):
        if abs(u_nom[j] - center[j]) > reach[j]:
            return TICK_GENERAL
    feasible = True
    for i in range(N):
        if b[i] - A[i, 0] * u_nom[0] > 0.0:
            feasible = False
            break
    if feasible:
        for k in range(G.shape[0]):
            s = G[k, 0] * u_nom[0] + G[k, 1] * u_nom[1] + G[k, 2] * u_nom[2] + G[k, 3] * u_nom[3]
            if s - h[k] > 0.0:
                feasible = False
                break
    if feasible:
        for j in range(4):
            u_out[j] = u_nom[j]
    elif not one_row(u_nom, A, b, b, G, h, tol, u_out):
        if not (full and hard_stage(u_nom, A, b, G, h, V, prune, tol, u_out)):
            return TICK_GENERAL
    active = 0
    min_b2 = np.inf
    for i in range(N):
        if abs(A[i, 0] * u_out[0] - b[i]) <= tol:
            active += 1
        min_b2 = min(min_b2, b2[i])
        tel[9 + i] = b2[i]
    for j in range(4):
        tel[5 + j] = u_nom[j]
        tel[9 + N + j] = u_out[j]
    tel[0], tel[1], tel[2], tel[3] = 0.0, 0.0, min_b2, float(active)
    tel[4] = _finite_norm_diff(u_out, u_nom)
    tel[13 + N] = 0.0
    return TICK_DONE


def _warm_up_ticks() -> None:
    x = np.zeros(18)
    x[6] = x[10] = x[14] = 1.0
    c, r2 = np.ones((2, 3)), np.ones(2)
    G, h = np.ones((2, 4)), np.ones(2)
    paper_tick(
        x, np.ones(4), c, r2, 1.0, 1.0, 0.0, 0.0, 0.5, 9.81, G, h, np.zeros(4), np.ones(4), 1e-6,
        np.ones((3, 4)), True, True, np.zeros((2, 4)), np.zeros(2), np.zeros(2), np.zeros(4),
        np.zeros(16),
    )  # fmt: skip
    ldp_project(np.zeros(3), np.eye(3), np.ones(3), np.zeros(3))
