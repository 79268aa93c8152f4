"""Margins ``φ ∈ K∞`` satisfying Assumption 2: ``φ'(s) α_V(s) ≥ α_b(φ(s)) + r(s)``, s ≥ 0.

Every margin provides ``φ(s)`` (:meth:`Margin.__call__`) and ``φ'(s)``
(:meth:`Margin.derivative`), vectorized over ``s ≥ 0``, and documents how it is defined below
the anchor ``s0`` where ``φ(s0) = η`` (Theorem 2).

* :class:`Prop1Margin` — the closed forms of Proposition 1 / Appendix D for
  ``α_b = c_b s``, ``α_V = c_V s`` and ``r ≡ 0`` or ``r = c_r s`` (``λ = c_b/c_V``;
  both ``λ ≠ 1`` and the logarithmic ``λ = 1`` case).
* :class:`LinearMargin` — Appendix E: ``φ = c_φ s`` absorbs ``r = c_φ (c_V − c_b) s``;
  it needs ``c_V > c_b``.
* :class:`ComparisonOdeMargin` — the minimal solution of the comparison ODE (eq. 12,
  Theorem 2) for arbitrary class-K callables, by a numerical ODE solve (SciPy, RK DOP853).
* :class:`PicardMargin` — the same minimal solution by the Picard iteration of eq. (14),
  an independent method.
* :func:`check_assumption2` — evaluates Assumption 2 for any φ on a grid.

*Note on the paper's text*: the main-text statement of Prop. 1 for ``r = c_r s``, ``λ ≠ 1``
prints ``c_r/(c_V(1−λ)) (s^{1−λ} − s0^{1−λ})``; the derivation in Appendix D gives
``c_r/(c_V(1−λ)) (s − s^λ s0^{1−λ})`` (the former, multiplied by ``s^λ``). The appendix form
is used here; it is the one that solves the ODE.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_simpson, solve_ivp
from scipy.interpolate import CubicHermiteSpline


class Margin(ABC):
    """A margin function φ ∈ K∞ with derivative φ'."""

    s0: float
    eta: float

    @abstractmethod
    def __call__(self, s):
        """φ(s) for ``s ≥ 0`` (array-like)."""

    @abstractmethod
    def derivative(self, s):
        """φ'(s) for ``s ≥ 0`` (array-like)."""


def _check_s(s):
    s = np.asarray(s, dtype=float)
    if np.any(s < 0) or np.any(~np.isfinite(s)):
        raise ValueError(f"margin: s must be finite and >= 0, got min {np.min(s)}")
    return s


def _positive(name: str, value: float, owner: str) -> float:
    value = float(value)
    if not value > 0:
        raise ValueError(f"{owner}: {name} must be > 0, got {value}")
    return value


class Prop1Margin(Margin):
    """Closed-form minimal margin of Proposition 1 (Appendix D).

    With ``λ = c_b/c_V``:

    * ``c_r = 0``:        φ(s) = η (s/s0)^λ.
    * ``c_r > 0, λ ≠ 1``: φ(s) = η (s/s0)^λ + c_r/(c_V (1−λ)) · (s − s^λ s0^{1−λ}).
    * ``c_r > 0, λ = 1``: φ(s) = η s/s0 + (c_r/c_V) · s · log(s/s0).

    Below ``s0``: for ``c_r = 0`` the same power law, which solves the ODE with equality on
    all of ``(0, ∞)`` and is class-K∞. For ``c_r > 0`` the closed form may leave K on
    ``[0, s0)`` (it can turn negative), so φ is continued there by the chord
    ``φ(s) = η s/s0``; Assumption 2 then holds on ``[0, s0)`` iff ``η (c_V − c_b)/s0 ≥ c_r``
    — check with :func:`check_assumption2`.

    Args:
        c_b: gain of α_b(s) = c_b s (> 0).  c_V: gain of α_V(s) = c_V s (> 0).
        eta: φ(s0) = η (> 0 so that φ is strictly increasing).  s0: anchor (> 0).
        c_r: gain of the residual r(s) = c_r s (≥ 0; 0 means r ≡ 0).
        lambda_tol: ``|λ − 1|`` below which the logarithmic case is used.
    """

    def __init__(self, c_b, c_V, eta, s0, c_r=0.0, lambda_tol=1e-12):
        owner = "Prop1Margin"
        self.c_b = _positive("c_b", c_b, owner)
        self.c_V = _positive("c_V", c_V, owner)
        self.eta = _positive("eta", eta, owner)
        self.s0 = _positive("s0", s0, owner)
        self.c_r = float(c_r)
        if self.c_r < 0:
            raise ValueError(f"{owner}: c_r must be >= 0, got {c_r}")
        self.lam = self.c_b / self.c_V
        self.logarithmic = abs(self.lam - 1.0) <= lambda_tol

    def alpha_b(self, s):
        return self.c_b * np.asarray(s, dtype=float)

    def alpha_V(self, s):
        return self.c_V * np.asarray(s, dtype=float)

    def r(self, s):
        return self.c_r * np.asarray(s, dtype=float)

    def _closed(self, s):
        lam, s0, eta = self.lam, self.s0, self.eta
        out = eta * (s / s0) ** lam
        if self.c_r > 0:  # only called with s ≥ s0 > 0
            # c_r/(c_V(1−λ)) (s − s^λ s0^{1−λ}) = (c_r/c_V) s · expm1((λ−1)L)/(λ−1), L = log(s/s0):
            # written with expm1 it is accurate for λ near 1 and tends to the λ = 1 form.
            L = np.log(s / s0)
            out = out + self.c_r / self.c_V * s * self._expm1_ratio(L)
        return out

    def _expm1_ratio(self, L):
        """``expm1((λ−1)L)/(λ−1)`` (→ ``L`` as λ → 1)."""
        if self.logarithmic:
            return L
        return np.expm1((self.lam - 1) * L) / (self.lam - 1)

    def _closed_derivative(self, s):
        lam, s0, eta = self.lam, self.s0, self.eta
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(
                s > 0,
                eta * lam / s0 * (s / s0) ** (lam - 1),
                np.inf if lam < 1 else (eta / s0 if lam == 1 else 0.0),
            )
            if self.c_r > 0:  # d/ds [s·E(L)] = E(L) + (s/s0)^{λ−1}, E the expm1 ratio
                L = np.log(s / s0)
                out = out + self.c_r / self.c_V * (self._expm1_ratio(L) + (s / s0) ** (lam - 1))
        return out

    def __call__(self, s):
        s = _check_s(s)
        if self.c_r == 0:
            return self._closed(s)
        return np.where(s >= self.s0, self._closed(np.maximum(s, self.s0)), self.eta * s / self.s0)

    def derivative(self, s):
        """φ'(s). For ``c_r = 0`` and λ < 1, φ'(0) = +∞ (the power law is not Lipschitz)."""
        s = _check_s(s)
        if self.c_r == 0:
            return self._closed_derivative(s)
        return np.where(
            s >= self.s0,
            self._closed_derivative(np.maximum(s, self.s0)),
            self.eta / self.s0 + 0.0 * s,
        )


class LinearMargin(Margin):
    """Appendix E (Corollary): ``φ(s) = c_φ s``.

    It satisfies Assumption 2 with equality for ``α_b = c_b s``, ``α_V = c_V s`` iff
    ``r(s) = c_φ (c_V − c_b) s``; ``φ, r ∈ K`` need ``c_φ > 0`` and ``c_V > c_b``
    (raises ``ValueError`` otherwise). :attr:`absorbed_residual_gain` is that ``c_r``.
    Defined by the same formula for all ``s ≥ 0``; ``s0`` is any anchor (η = c_φ s0).
    """

    def __init__(self, c_phi, c_b, c_V, s0=1.0):
        owner = "LinearMargin"
        self.c_phi = _positive("c_phi", c_phi, owner)
        self.c_b = _positive("c_b", c_b, owner)
        self.c_V = _positive("c_V", c_V, owner)
        if not self.c_V > self.c_b:
            raise ValueError(
                f"LinearMargin: Appendix E needs c_V > c_b for a class-K residual, got "
                f"c_V = {self.c_V} <= c_b = {self.c_b}"
            )
        self.s0 = _positive("s0", s0, owner)
        self.eta = self.c_phi * self.s0
        self.absorbed_residual_gain = self.c_phi * (self.c_V - self.c_b)

    def __call__(self, s):
        return self.c_phi * _check_s(s)

    def derivative(self, s):
        return self.c_phi + 0.0 * _check_s(s)


class _TabulatedMargin(Margin):
    """Minimal solution of the comparison ODE tabulated on ``[s0, s_max]``.

    ``φ'(s) = (α_b(φ) + r(s))/α_V(s)`` there (evaluated exactly from the ODE right-hand
    side), and φ between grid points by cubic Hermite interpolation of (φ, φ').
    Below ``s0``: the chord ``φ(s) = η s/s0`` (class K; Assumption 2 on ``[0, s0)`` is not
    implied — check it). Above ``s_max``: linear continuation with slope ``φ'(s_max)``
    (Assumption 2 not implied there either; choose ``s_max`` above the ``V`` you expect).
    """

    def __init__(self, alpha_b, alpha_V, r, s0, eta, s_max, owner):
        for name, fn in (("alpha_b", alpha_b), ("alpha_V", alpha_V)):
            if not callable(fn):
                raise TypeError(f"{owner}: {name} must be callable, got {type(fn).__name__}")
        self.alpha_b = alpha_b
        self.alpha_V = alpha_V
        self.r = r if r is not None else (lambda s: 0.0 * np.asarray(s, dtype=float))
        self.s0 = _positive("s0", s0, owner)
        self.eta = _positive("eta", eta, owner)
        self.s_max = float(s_max)
        if not self.s_max > self.s0:
            raise ValueError(f"{owner}: s_max must exceed s0 = {self.s0}, got {self.s_max}")

    def rhs(self, s, y):
        """Right-hand side λ(s, y) = (α_b(y) + r(s)) / α_V(s) of eq. (12)."""
        return (np.asarray(self.alpha_b(y)) + np.asarray(self.r(s))) / np.asarray(self.alpha_V(s))

    def _tabulate(self, s_grid, y_grid):
        self.grid = np.asarray(s_grid, dtype=float)
        self.values = np.asarray(y_grid, dtype=float)
        self.slopes = self.rhs(self.grid, self.values)
        self._spline = CubicHermiteSpline(self.grid, self.values, self.slopes)

    def __call__(self, s):
        s = _check_s(s)
        inside = np.clip(s, self.s0, self.s_max)
        out = self._spline(inside)
        out = np.where(s < self.s0, self.eta * s / self.s0, out)
        return np.where(s > self.s_max, self.values[-1] + self.slopes[-1] * (s - self.s_max), out)

    def derivative(self, s):
        s = _check_s(s)
        inside = np.clip(s, self.s0, self.s_max)
        out = self.rhs(inside, self._spline(inside))
        out = np.where(s < self.s0, self.eta / self.s0, out)
        return np.where(s > self.s_max, self.slopes[-1], out)


class ComparisonOdeMargin(_TabulatedMargin):
    """Theorem 2: the minimal φ, solving ``y' = (α_b(y) + r(s))/α_V(s)``, ``y(s0) = η``.

    Solved with SciPy's DOP853 (rtol, atol given) on ``[s0, s_max]``, dense output sampled
    on ``num_points`` log-spaced points. Arguments as in :class:`PicardMargin`.
    """

    def __init__(
        self, alpha_b, alpha_V, r=None, *, s0, eta, s_max, rtol=1e-12, atol=1e-14, num_points=2001
    ):
        super().__init__(alpha_b, alpha_V, r, s0, eta, s_max, "ComparisonOdeMargin")
        sol = solve_ivp(
            lambda s, y: np.atleast_1d(self.rhs(s, y[0])),
            (self.s0, self.s_max),
            [self.eta],
            method="DOP853",
            rtol=rtol,
            atol=atol,
            dense_output=True,
        )
        if not sol.success:
            raise RuntimeError(f"ComparisonOdeMargin: ODE solve failed: {sol.message}")
        grid = np.geomspace(self.s0, self.s_max, num_points)
        self._tabulate(grid, sol.sol(grid)[0])


class PicardMargin(_TabulatedMargin):
    """The minimal φ by the Picard iteration of eq. (14):
    ``y_{k+1}(s) = η + ∫_{s0}^{s} (α_b(y_k(τ)) + r(τ))/α_V(τ) dτ``, ``y_0 ≡ η``.

    The integral is evaluated with the composite Simpson rule in ``σ = log s`` on a uniform
    grid of ``num_points`` points (``dτ = τ dσ``). Iterates until the sup-norm change is below
    ``tol`` (relative), or raises ``RuntimeError`` after ``max_iterations``.

    Args:
        alpha_b, alpha_V: class-K callables (vectorized). r: class-K callable or ``None`` (≡ 0).
        s0, eta: anchor φ(s0) = η.  s_max: upper end of the tabulated range.
        tol: relative sup-norm change that ends the iteration.  max_iterations: its cap.
        num_points: points of the log-spaced grid.
    Attributes:
        iterations: number of Picard iterations used.
    """

    def __init__(
        self,
        alpha_b,
        alpha_V,
        r=None,
        *,
        s0,
        eta,
        s_max,
        tol=1e-13,
        max_iterations=500,
        num_points=8001,
    ):
        super().__init__(alpha_b, alpha_V, r, s0, eta, s_max, "PicardMargin")
        sigma = np.linspace(np.log(self.s0), np.log(self.s_max), num_points)
        s = np.exp(sigma)
        y = np.full_like(s, self.eta)
        for k in range(1, max_iterations + 1):
            integrand = self.rhs(s, y) * s
            y_new = self.eta + cumulative_simpson(integrand, x=sigma, initial=0.0)
            change = np.max(np.abs(y_new - y)) / max(np.max(np.abs(y_new)), 1e-300)
            y = y_new
            if change < tol:
                self.iterations = k
                break
        else:
            raise RuntimeError(
                f"PicardMargin: no convergence in {max_iterations} iterations "
                f"(last relative change {change:.3e}); shorten [s0, s_max]"
            )
        self._tabulate(s, y)


@dataclass(frozen=True)
class Assumption2Report:
    """Result of :func:`check_assumption2`.

    Attributes:
        satisfied: worst violation ≤ tolerance.
        worst_violation: ``max_s [α_b(φ(s)) + r(s) − φ'(s) α_V(s)]`` (> 0 means violated).
        worst_relative_violation: the same divided by ``max(1, |α_b(φ)+r|)`` at that s.
        s_worst: where the worst violation occurs.
        tolerance: the tolerance used.
    """

    satisfied: bool
    worst_violation: float
    worst_relative_violation: float
    s_worst: float
    tolerance: float


def check_assumption2(
    phi: Margin,
    alpha_b: Callable,
    alpha_V: Callable,
    r: Callable | None = None,
    s=None,
    *,
    s_min: float = 1e-6,
    s_max: float = 1e3,
    num: int = 2001,
    rtol: float = 1e-7,
) -> Assumption2Report:
    """Evaluate Assumption 2, ``φ'(s) α_V(s) ≥ α_b(φ(s)) + r(s)``, over a range of ``s``.

    Args:
        phi: any margin (provides ``phi(s)`` and ``phi.derivative(s)``).
        alpha_b, alpha_V, r: class-K callables (``r=None`` means ``r ≡ 0``).
        s: explicit grid; otherwise ``num`` log-spaced points in ``[s_min, s_max]`` plus 0.
        rtol: relative tolerance: satisfied iff every violation ≤ ``rtol·max(1, |rhs|)``.
    """
    grid = np.concatenate([[0.0], np.geomspace(s_min, s_max, num)]) if s is None else s
    grid = _check_s(grid)
    rr = np.zeros_like(grid) if r is None else np.asarray(r(grid), dtype=float)
    rhs = np.asarray(alpha_b(phi(grid)), dtype=float) + rr
    with np.errstate(invalid="ignore"):
        lhs = np.asarray(phi.derivative(grid), dtype=float) * np.asarray(alpha_V(grid), dtype=float)
    lhs = np.where(np.isnan(lhs), 0.0, lhs)  # ∞·0 at s = 0: the inequality reads 0 ≥ 0
    violation = rhs - lhs
    scale = np.maximum(1.0, np.abs(rhs))
    k = int(np.argmax(violation / scale))
    return Assumption2Report(
        satisfied=bool(np.all(violation <= rtol * scale)),
        worst_violation=float(violation[k]),
        worst_relative_violation=float(violation[k] / scale[k]),
        s_worst=float(grid[k]),
        tolerance=rtol,
    )
