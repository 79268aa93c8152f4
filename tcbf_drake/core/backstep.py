"""Backstepped transferred barriers for the quadrotor: a CBF in which the moments enter the QP
rows, valid by construction for unbounded inputs (the *backstep* formulation).

**Why.** In the paper's instance (``Π(x2) = (p, v)``, ``V̄ = 0``, ``b2 = b1 ∘ Π``, eq. (8)),
only the thrust enters ``ḃ2``, so Definition 1 fails where ``d = p − c ⟂ R e3`` (the thrust
can push only along the body axis). Here the barrier is extended through the attitude
dynamics twice, so that its time derivative depends on ``ḟ`` and on the moments ``M``.

**Dynamic extension.** The thrust ``f`` becomes a state and ``ḟ`` an input. The state is
``x = (p, v, R, Ω, f)`` (19 numbers: the 18-vector of :mod:`tcbf_drake.quadrotor.state`,
then ``f`` [N]), the input ``u = (ḟ, M)``. The realised acceleration
``ξ = (f/m) R e3 − g e3`` is then a function of the state, and with ``Ṙ = R Ω^``,

    ξ̇ = (1/m) [R e3 | −f R e2 | f R e1] (ḟ, Ω_x, Ω_y)ᵀ =: B(R, f) (ḟ, Ω_x, Ω_y)ᵀ,

``B`` invertible for ``f > 0`` (orthogonal columns of norms ``1/m, f/m, f/m``).

**Layer 0 (Σ1).** Per obstacle (centre ``c``, inflated radius ``ρ``), the paper's sphere CBF
(Sec. 4.2): ``d = p − c``, ``h = ‖d‖² − ρ²``, ``b1 = 2 d·v + k1 h``, ``α_b(s) = k2 s``, with
``L_f b1 = 2‖v‖² + 2 k1 d·v`` and ``L_g b1 = 2 dᵀ``. The *smooth safe law* ``k(p, v)`` is the
minimum-norm solution of ``L_f b1 + L_g b1 a ≥ −k2 b1`` smoothed by :func:`smooth_min_norm`:
with ``ψ0 = L_f b1 + k2 b1`` and ``q0 = ‖L_g b1‖² = 4‖d‖²``,

    k = 2 d · s(ψ0, q0; a_s²),   s(ψ, q; σ) = (√(ψ² + σ q) − ψ) / (2q),

so ``L_g b1 k = (√(ψ0² + a_s² q0) − ψ0)/2 ≥ max(0, −ψ0)``: ``k`` meets the abstract CBF
condition everywhere, is smooth (real-analytic) for ``d ≠ 0``, and its derivative ``Dk`` is
bounded on bounded sets away from ``d = 0``. It is not the argmin of a QP (only Lipschitz):
``a_s`` [m/s²] is the smoothing; at ``ψ0 = 0`` the law pushes with ``a_s/2`` along ``d/‖d‖``.

**Layer 1: b2 (eq. (8) with a chosen ``V̄`` and linear margin).** ``ḃ1 = L_f b1 + 2 d·ξ``
sees the realised acceleration only through its component along ``n = d/‖d‖``, so only that
component of the error needs a margin: with ``ε = n·(ξ − k) = n·ξ − 2‖d‖ s0``,

    b2 = b1(p, v) − ε² / (2μ),

the paper's eq. (8) with ``V̄ = ε² = (n·(ξ − k))²`` and ``φ(s) = s/(2μ)`` (``μ`` [1/s³]).
(*Choice*: the issue's suggestion ``V̄ = ‖ξ − k‖²`` also works, but it penalizes tangential
acceleration, which is what lets the vehicle slide around an obstacle; flown on the shipped
scenarios it stopped the vehicle on the shell in 9 of 18, measured.) Then
``ḃ2 = L0 + gᵀ (ḟ, Ω_x, Ω_y)`` with

    L0 = ḃ1 − (1/μ) ε ε̇_0,    gᵀ = −(1/μ) ε nᵀ B,

``ε̇_0`` the part of ``ε̇`` along ``(ṗ, v̇) = (v, ξ)`` (``k``'s derivative in closed form). If
``ε ≠ 0`` then ``g ≠ 0`` (``B`` invertible, ``n ≠ 0``); if ``ε = 0`` then ``b2 = b1`` and
``d·ξ = d·k``, so ``ḃ2 = L_f b1 + L_g b1 k ≥ −k2 b1``. So ``b2`` is a valid CBF with
``α(s) = γ s`` for ``γ ≥ k2`` and unbounded ``(ḟ, Ω_x, Ω_y)``, by construction. The layer-1
safe law is the same smoothed minimum-norm law on the jerk ``j = ξ̇``: ``ψ1 = L0 + γ b2``,
``g_j = −(ε/μ) n``,

    j_s = g_j · s(ψ1, ε²/μ² + q_min; j_s²),    (ḟ_s, Ω_s) = B⁻¹ j_s,

i.e. ``ḟ_s = m (R e3)·j_s``, ``Ω_s,x = −(m/f)(R e2)·j_s``, ``Ω_s,y = (m/f)(R e1)·j_s``. At
``ε = 0``, ``ψ1 ≥ (γ − k2) b1 + (√(ψ0² + a_s² q0) + ψ0)/2 > 0`` on ``b1 ≥ 0``, so ``j_s`` stays
bounded there; ``q_min`` (1e-12) only keeps it finite in the unsafe set.

**Layer 2: b3 (the moments enter).** With ``Ω⊥ = (Ω_x, Ω_y)`` and ``e2 = Ω⊥ − Ω_s``,

    b3 = b2 − ‖Ω⊥ − Ω_s(p, v, R, f)‖² / (2ν)      (ν [1/(m² s)]),

and with ``Ω̇ = J⁻¹(M − Ω × JΩ)`` the CBF condition ``ḃ3 ≥ −γ b3`` is the row

    c0(x) + c_f(x) ḟ + c_M(x)ᵀ M ≥ −γ b3,   c_Mᵀ = −(1/ν) e2ᵀ [J⁻¹]_{xy}.

If ``e2 ≠ 0`` then ``c_M ≠ 0`` (the first two rows of ``J⁻¹`` are independent); if
``e2 = 0`` then ``b3 = b2`` and ``ḟ = ḟ_s`` gives ``ḃ3 = ḃ2 = L0 + gᵀ(ḟ_s, Ω_s) ≥ −γ b2``.
So each ``b3_i`` is a **valid CBF for Σ2 extended by ``f``, with unbounded ``(ḟ, M)``**, by
construction; ``{b3 ≥ 0} ⊂ {b2 ≥ 0} ⊂ {b1 ≥ 0}``, and ``b1 ≥ 0`` keeps ``h ≥ 0`` (if it
holds at the start), i.e. the vehicle outside the inflated sphere. The rows are per
obstacle; whether several rows hold *together*, and whether they hold inside the rotor box,
is not given by the construction: ``tcbf-drake certify`` measures it.

``c0`` and ``c_f`` are the directional derivatives of ``(b2, Ω_s)`` along the drift
``(ṗ, v̇, Ṙ) = (v, ξ, R Ω^)`` and along ``f``. They are computed by **complex-step
differentiation** (``Im F(x + i h δ)/h``, exact to rounding: no subtraction) of the closed
forms above, which are written with analytic operations only (``√``, products; no ``abs``,
no ``max``); the first derivative ``Dk`` inside ``L0`` is in closed form. A test checks the
rows against central differences of ``b3`` along the plant's own ``EvalTimeDerivatives``.

**Against the paper's assumptions.** Definition 2 (simulation function) and the witness map
are not used: ``V̄ = ε²`` is a chosen tracking error of the safe law, not a simulation
function; H1–H3 and Assumption 2 / Prop. 1 are replaced by the construction above (validity
follows from ``B`` and ``J⁻¹`` having full rank, not from a comparison ODE), and the margin is
linear, ``φ(s) = s/(2μ)``, chosen through ``μ`` (and ``ν`` one layer down). What is kept:
eq. (8)'s structure ``b2 = b1 − φ(V̄)``, the CBF condition of Definition 1 (standard sign,
``L_f b ≥ −α(b)``) and the QP of Algorithm 1. Rotor limits, the rotor floor and ``f > 0``
stay hard constraints of the QP (not part of the construction): with them, validity holds
only where the rows can be met inside the rotor box, which ``certify`` measures.

**Discrete time.** The filter runs at a fixed rate and applies ``f`` by zero-order hold, so
``ḟ = (f − f_prev)/Δt`` over a tick; :meth:`BackstepBarrier.filter_rows` writes the row on
``u2 = (f, M)`` that way (the first-order discrete CBF condition ``Δb3 ≥ −γ Δt b3``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Step of the complex-step derivative (any tiny value: there is no subtraction error).
_CS_STEP = 1e-30
#: ``q_min`` of the layer-1 law (keeps ``j_s`` finite where ``e → 0`` in the unsafe set).
_Q_MIN = 1e-12


def smooth_min_norm(psi, q, sigma):
    """The gain ``s(ψ, q; σ) = (√(ψ² + σ q) − ψ)/(2q)`` of the smoothed minimum-norm law.

    For a row ``ψ + gᵀ Δ ≥ 0`` (``ψ`` the residual at the base input, ``g`` its input part,
    ``q = ‖g‖² > 0``), ``Δ = s g`` gives ``gᵀ Δ = (√(ψ² + σq) − ψ)/2 ≥ max(0, −ψ)``: the row
    holds, and ``Δ`` is a smooth (analytic) function of ``(ψ, g)``, unlike the QP's
    ``max(0, −ψ) g/q``; ``σ > 0`` sets the smoothing (units of ``ψ²/q``). Works on complex
    arguments (for complex-step derivatives) and broadcasts.
    """
    return (np.sqrt(psi * psi + sigma * q) - psi) / (2.0 * q)


@dataclass(frozen=True)
class BackstepGains:
    """Gains of the backstepped barrier (module docstring), with units.

    Attributes:
        mu: μ [1/s³] of layer 1, ``b2 = b1 − (n·(ξ − k))²/(2μ)`` (larger: a thinner margin).
        nu: ν [1/(m² s)] of layer 2, ``b3 = b2 − ‖Ω⊥ − Ω_s‖²/(2ν)``.
        gamma: γ [1/s], ``α(s) = γ s`` of layers 1 and 2; ``γ ≥ k_b2`` (see module docstring).
        accel_smoothing: a_s [m/s²] of the layer-0 law ``k``.
        jerk_smoothing: j_s [m/s³] of the layer-1 law.
        alpha_scale: s_α [m²/s] of the layer-2 class-K function (:meth:`BackstepBarrier.alpha`).
    """

    mu: float = 2.0
    nu: float = 10.0
    gamma: float = 3.0
    accel_smoothing: float = 1.0
    jerk_smoothing: float = 1.0
    alpha_scale: float = 0.5

    def validate(self, k_b2: float) -> None:
        for name in ("mu", "nu", "gamma", "accel_smoothing", "jerk_smoothing", "alpha_scale"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"BackstepGains: {name} must be finite and > 0, got {value!r}")
        if self.gamma < k_b2:
            raise ValueError(
                f"BackstepGains: gamma must be >= k_b2 = {k_b2} (so that the layer-1 law is "
                f"bounded on the safe set), got {self.gamma}"
            )


class BackstepBarrier:
    """The backstepped barriers ``b1 ≥ b2 ≥ b3`` of spherical obstacles (module docstring).

    Args:
        centers: (N, 3) obstacle centres [m].  radii: (N,) inflated radii ρ_i [m].
        k_b1 [1/s], k_b2 [1/s]: the abstract sphere CBF's gains (Sec. 4.2).
        mass [kg], gravity [m/s²], inertia: J (3×3) [kg m²].
        gains: :class:`BackstepGains`.

    The extended state is ``x = (x2, f)`` (19 numbers); see :meth:`layers`, :meth:`rows`.
    """

    num_x = 19
    num_inputs = 4

    def __init__(self, centers, radii, k_b1, k_b2, mass, gravity, inertia, gains=None):
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 3)
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        if self.radii.shape != (len(self.centers),):
            raise ValueError(
                f"BackstepBarrier: expected {len(self.centers)} radii, got {self.radii.shape}"
            )
        if not (np.all(self.radii > 0) and np.isfinite(self.centers).all()):
            raise ValueError("BackstepBarrier: radii must be > 0 and centres finite")
        self.k1, self.k2 = float(k_b1), float(k_b2)
        if not (self.k1 > 0 and self.k2 > 0):
            raise ValueError(f"BackstepBarrier: k_b1, k_b2 must be > 0, got {k_b1}, {k_b2}")
        self.m, self.g = float(mass), float(gravity)
        self.J = np.asarray(inertia, dtype=float).reshape(3, 3)
        self.Jinv = np.linalg.inv(self.J)
        self.gains = gains or BackstepGains()
        self.gains.validate(self.k2)
        self.num_rows = len(self.centers)
        self._rho2 = self.radii**2

    # -- the closed forms (complex-safe, vectorized) --------------------------------------
    def _b2_and_rate_law(self, p, v, R, f):
        """``(b1, b2, Ω_s (…, N, 2), ε, ḟ_s, k (…, N, 3))`` for p, v (…, 3), R (…, 3, 3),
        f (…); arrays (…, N) unless noted."""
        gn = self.gains
        m, k1, k2 = self.m, self.k1, self.k2
        d = p[..., None, :] - self.centers  # (…, N, 3)
        dd = np.einsum("...nk,...nk->...n", d, d)
        dv = np.einsum("...nk,...k->...n", d, v)
        vv = np.einsum("...k,...k->...", v, v)[..., None]
        b1 = 2.0 * dv + k1 * (dd - self._rho2)
        psi0 = 2.0 * vv + 2.0 * k1 * dv + k2 * b1
        q0 = 4.0 * dd
        sig0 = gn.accel_smoothing**2
        r0 = np.sqrt(psi0 * psi0 + sig0 * q0)
        s0 = (r0 - psi0) / (2.0 * q0)
        k = 2.0 * d * s0[..., None]
        b3axis = R[..., :, 2]
        xi = (f / m)[..., None] * b3axis
        xi = xi - np.array([0.0, 0.0, self.g])
        nd = np.sqrt(dd)  # ‖d‖ (complex-safe)
        dxi = np.einsum("...nk,...k->...n", d, xi)
        eps = dxi / nd - 2.0 * nd * s0  # n·(ξ − k), n = d/‖d‖
        b2 = b1 - eps * eps / (2.0 * gn.mu)
        # the drift part of ε̇ along (ṗ, v̇) = (v, ξ), with ṡ0 in closed form
        vxi = np.einsum("...k,...k->...", v, xi)[..., None]
        d_dd = 2.0 * dv
        d_dv = vv + dxi
        d_b1 = 2.0 * d_dv + k1 * d_dd
        d_psi0 = 4.0 * vxi + 2.0 * k1 * d_dv + k2 * d_b1
        d_q0 = 4.0 * d_dd
        s_psi = (psi0 / r0 - 1.0) / (2.0 * q0)
        s_q = sig0 / (4.0 * q0 * r0) - s0 / q0
        d_s0 = s_psi * d_psi0 + s_q * d_q0
        d_nd = dv / nd
        eps_drift = vxi / nd - dxi * d_nd / dd - 2.0 * d_nd * s0 - 2.0 * nd * d_s0
        b1dot = 2.0 * vv + 2.0 * dxi + 2.0 * k1 * dv
        L0 = b1dot - eps * eps_drift / gn.mu
        psi1 = L0 + gn.gamma * b2
        q1 = eps * eps / gn.mu**2 + _Q_MIN
        s1 = smooth_min_norm(psi1, q1, gn.jerk_smoothing**2)
        j_s = (d / nd[..., None]) * (-(eps / gn.mu) * s1)[..., None]  # (…, N, 3)
        scale = (m / f)[..., None]
        omega_s = np.stack(
            [
                -scale * np.einsum("...k,...nk->...n", R[..., :, 1], j_s),
                scale * np.einsum("...k,...nk->...n", R[..., :, 0], j_s),
            ],
            axis=-1,
        )
        fdot_s = m * np.einsum("...k,...nk->...n", b3axis, j_s)
        return b1, b2, omega_s, eps, fdot_s, k

    def abstract_residual(self, p, v):
        """``(d (N, 3), ψ0 (N,))``: ``d_i = p − c_i`` and the abstract CBF condition's residual
        at ``a = 0``, ``ψ0_i = L_f b1_i + k2 b1_i`` [m²/s²] (Σ1's row is ``ψ0 + 2 d·a ≥ 0``)."""
        p, v = np.asarray(p, dtype=float), np.asarray(v, dtype=float)
        d = p - self.centers
        dd = np.einsum("nk,nk->n", d, d)
        dv = d @ v
        b1 = 2.0 * dv + self.k1 * (dd - self._rho2)
        return d, 2.0 * (v @ v) + 2.0 * self.k1 * dv + self.k2 * b1

    def alpha(self, b3):
        """The layer-2 class-K function ``α2(s) = γ s (1 + max(s, 0)/s_α)`` (``s_α`` =
        ``gains.alpha_scale`` [m²/s]): ``γ s`` near and below the boundary, steeper inside.
        ``α2(s) ≥ γ s`` for ``s ≥ 0`` and ``= γ s`` for ``s ≤ 0``, so the validity argument at
        ``e2 = 0`` (``ḃ3 = ḃ2 ≥ −γ b2 = −γ b3``) still gives ``ḃ3 ≥ −α2(b3)``. Why steeper:
        ``b3`` depends on ``f``, so every thrust change moves it at once; with ``α = γ s`` a
        thrust step far from every obstacle is limited as if the vehicle were near one, and
        the vehicle loses its altitude loop (measured: forest_demo fell to z < 0)."""
        b3 = np.asarray(b3, dtype=float)
        g = self.gains
        return g.gamma * b3 * (1.0 + np.maximum(b3, 0.0) / g.alpha_scale)

    def safe_law(self, p, v):
        """The layer-0 smooth safe law ``k_i(p, v)`` [m/s²] per obstacle, (N, 3)."""
        d, psi0 = self.abstract_residual(p, v)
        s0 = smooth_min_norm(psi0, 4.0 * np.einsum("nk,nk->n", d, d), self.gains.accel_smoothing**2)
        return 2.0 * d * s0[:, None]

    @staticmethod
    def _split(X):
        X = np.asarray(X)
        if X.shape[-1] != 19:
            raise ValueError(
                f"BackstepBarrier: expected extended states (…, 19) = (x2, f), got {X.shape}"
            )
        return X[..., 0:3], X[..., 3:6], X[..., 6:15].reshape(X.shape[:-1] + (3, 3)), X[..., 18]

    def layers(self, X) -> dict:
        """All layers at extended states ``X`` (…, 19): a dict of arrays (…, N) ``b1``, ``b2``,
        ``b3``, ``accel_error`` (``ε = n·(ξ − k)`` [m/s²]), ``rate_error`` (‖Ω⊥ − Ω_s‖
        [rad/s]), ``fdot_s`` of the layer-1 law, and ``omega_s`` (…, N, 2), ``safe_accel``
        (``k``, …, N, 3)."""
        p, v, R, f = self._split(X)
        b1, b2, om, eps, fdot_s, k = self._b2_and_rate_law(p, v, R, f)
        e2 = np.asarray(X)[..., None, 15:17] - om
        rate2 = np.einsum("...nk,...nk->...n", e2, e2)
        return {
            "b1": b1,
            "b2": b2,
            "b3": b2 - rate2 / (2.0 * self.gains.nu),
            "accel_error": eps,
            "safe_accel": k,
            "rate_error": np.sqrt(rate2),
            "omega_s": om,
            "fdot_s": fdot_s,
        }

    def b3(self, X):
        """``b3`` (…, N) at extended states ``X`` (…, 19)."""
        return self.layers(X)["b3"]

    def rows(self, x):
        """Continuous-time rows on ``u = (ḟ, M)`` [N/s, N m] at one extended state ``x`` (19,):
        ``(A (N, 4), b (N,), b3 (N,))`` with ``A u ≥ b`` ⇔ ``ḃ3_i ≥ −γ b3_i``."""
        return self._rows(x)[:3]

    def _rows(self, x):
        """:meth:`rows` and ``(E0 (N, 2), E (N, 2, 4))`` with ``ė2 = E0 + E u``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (19,):
            raise ValueError(
                f"BackstepBarrier.rows: expected x = (x2, f) of length 19, got {x.shape}"
            )
        if not x[18] > 0:
            raise ValueError(f"BackstepBarrier.rows: the thrust f must be > 0 N, got {x[18]}")
        p, v, R, f = x[0:3], x[3:6], x[6:15].reshape(3, 3), x[18]
        W = x[15:18]
        xi = (f / self.m) * R[:, 2] - np.array([0.0, 0.0, self.g])
        Rdot = R @ np.array([[0.0, -W[2], W[1]], [W[2], 0.0, -W[0]], [-W[1], W[0], 0.0]])
        # two complex-step directions: the drift (v, ξ, R Ω^, ·) and ∂/∂f
        hs = _CS_STEP
        P = np.stack([p + 1j * hs * v, p + 0j])
        Vv = np.stack([v + 1j * hs * xi, v + 0j])
        Rr = np.stack([R + 1j * hs * Rdot, R + 0j])
        Ff = np.array([f + 0j, f + 1j * hs])
        _, b2c, omc, _, _, _ = self._b2_and_rate_law(P, Vv, Rr, Ff)
        b2 = b2c[0].real
        om = omc[0].real
        db2, dom = b2c.imag / hs, omc.imag / hs  # [0]: along the drift, [1]: along f
        nu = self.gains.nu
        e2 = W[None, :2] - om  # (N, 2)
        b3 = b2 - np.einsum("nk,nk->n", e2, e2) / (2.0 * nu)
        wdot_drift = -self.Jinv @ np.cross(W, self.J @ W)
        c0 = db2[0] - np.einsum("nk,nk->n", e2, wdot_drift[None, :2] - dom[0]) / nu
        c_f = db2[1] + np.einsum("nk,nk->n", e2, dom[1]) / nu
        c_M = -(e2 @ self.Jinv[:2, :]) / nu
        A = np.concatenate([c_f[:, None], c_M], axis=1)
        # ė2 = E0 + E u (for the discrete-time correction of filter_rows)
        E0 = wdot_drift[None, :2] - dom[0]
        E = np.empty((len(e2), 2, 4))
        E[:, :, 0] = -dom[1]
        E[:, :, 1:] = self.Jinv[:2, :]
        return A, -self.alpha(b3) - c0, b3, E0, E

    def filter_rows(self, x2, f_prev, dt, with_correction=False):
        """Rows on ``u2 = (f, M)`` [N, N m] for one filter tick of length ``dt`` [s] from the
        applied thrust ``f_prev``: ``ḟ = (f − f_prev)/dt`` in :meth:`rows`. Returns
        ``(A, b, b3)``, and with ``with_correction`` also the :class:`TickCorrection` of the
        tick (the second-order terms the first-order row leaves out)."""
        x = np.concatenate([np.asarray(x2, dtype=float).reshape(-1), [float(f_prev)]])
        A, b, b3, E0, E = self._rows(x)
        cf = A[:, 0]
        A = A.copy()
        A[:, 0] = cf / dt
        b = b + cf * (f_prev / dt)
        if not with_correction:
            return A, b, b3
        E0 = E0 - E[:, :, 0] * (f_prev / dt)  # on (ḟ, M) → on (f, M)
        E[:, :, 0] /= dt
        corr = TickCorrection(dt, self.gains.nu, self.gains.mu, self.m, float(f_prev), E0, E)
        return A, b, b3, corr


@dataclass(frozen=True)
class TickCorrection:
    """The terms of one zero-order-hold tick that are quadratic in the input, which the
    first-order row omits (the drift's own curvature and the cross terms are not modelled).

    Over a tick of length ``Δt`` with ``u2 = (f, M)`` held, ``e2`` moves by ``Δt ė2`` with
    ``ė2 = E0 + E u2`` (``ė2`` is affine in the input) and ``f`` jumps by ``Δf = f − f_prev``;
    ``b3`` then changes by ``Δt (A u2 − b − γ b3)`` *minus*
    ``Δt² ‖ė2‖²/(2ν) + Δf²/(2 μ m²)``: ``−‖e2‖²/(2ν)`` is exactly quadratic in ``Ω⊥`` and
    ``−ε²/(2μ)`` is quadratic in ``f`` (``ε`` is affine in ``f``, slope ``n·R e3/m``, so
    the term is at most ``Δf²/(2 μ m²)``; that bound is used). The discrete-time CBF condition
    ``Δb3 ≥ −γ Δt b3`` with these terms is

        g(u2) = A u2 − b − Δt ‖E0 + E u2‖²/(2ν) − (f − f_prev)²/(2 μ m² Δt) ≥ 0,

    concave in ``u2`` (linear minus convex): its feasible set is convex, and a tangent of ``g``
    is an outer approximation (a cut). Without it the projection overshoots at 500 Hz: with
    ``J`` ~ 4e-3 kg m², a correction of 0.3 N m turns ``Ω`` by 0.15 rad/s in one tick, past
    ``Ω_s``, and the moments chatter while ``b3`` drifts below 0 (measured on forest_demo).
    """

    dt: float
    nu: float
    mu: float
    mass: float
    f_prev: float
    E0: np.ndarray  # (N, 2)
    E: np.ndarray  # (N, 2, 4)

    def value_and_gradient(self, A, b, u2):
        """``(g (N,), ∇g (N, 4))`` at ``u2`` for the rows ``A``, ``b`` of the same tick."""
        r = self.E0 + self.E @ u2  # (N, 2)
        df = u2[0] - self.f_prev
        cq = self.dt / (2.0 * self.nu)
        cf = 1.0 / (2.0 * self.mu * self.mass**2 * self.dt)
        g = A @ u2 - b - cq * np.einsum("nk,nk->n", r, r) - cf * df * df
        grad = A - 2.0 * cq * np.einsum("nk,nkj->nj", r, self.E)
        grad[:, 0] -= 2.0 * cf * df
        return g, grad
