"""Tests of ``tcbf_drake.core.margins``: Assumption 2, Theorem 2, Proposition 1 / Appendix D,
Appendix E, and the Assumption-2 checker.

Independent references: formulas re-derived here from Appendix D (the integrating-factor
representation evaluated with ``scipy.integrate.quad``), the three package methods
(closed form, ODE, Picard) cross-checked against each other, and violations recomputed by hand.
"""

import numpy as np
import pytest
from scipy.integrate import quad

from tcbf_drake.core import (
    ComparisonOdeMargin,
    LinearMargin,
    Margin,
    PicardMargin,
    Prop1Margin,
    check_assumption2,
)

RTOL = 1e-6


def _lin(c):
    return lambda s: c * np.asarray(s, dtype=float)


def _rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300))


def _appendix_d_reference(s, c_b, c_V, eta, s0, r):
    """Appendix D: φ(s) = (s/s0)^λ η + (1/c_V) s^λ ∫_{s0}^{s} τ^{−λ−1} r(τ) dτ (by quadrature),
    and φ'(s) from the ODE itself, φ' = (c_b φ + r(s))/(c_V s)."""
    lam = c_b / c_V
    phi = np.array(
        [
            (si / s0) ** lam * eta
            + si**lam
            / c_V
            * quad(lambda t: t ** (-lam - 1) * r(t), s0, si, epsabs=0, epsrel=1e-13, limit=200)[0]
            for si in s
        ]
    )
    dphi = (c_b * phi + np.array([r(si) for si in s])) / (c_V * s)
    return phi, dphi


def _my_closed_form(s, c_b, c_V, eta, s0, c_r):
    """Closed form re-derived by hand from Appendix D for r = c_r s (both λ cases)."""
    lam = c_b / c_V
    if abs(lam - 1) < 1e-14:
        phi = eta * s / s0 + c_r / c_V * s * np.log(s / s0)
        dphi = eta / s0 + c_r / c_V * (np.log(s / s0) + 1)
    else:
        phi = eta * (s / s0) ** lam + c_r / (c_V * (1 - lam)) * (s - s**lam * s0 ** (1 - lam))
        dphi = eta * lam / s0 * (s / s0) ** (lam - 1) + c_r / (c_V * (1 - lam)) * (
            1 - lam * s ** (lam - 1) * s0 ** (1 - lam)
        )
    return phi, dphi


PROP1_CASES = {
    "r0_lam_lt_1": dict(c_b=1.0, c_V=2.0, c_r=0.0, eta=0.3, s0=0.5, s_max=50.0),
    "r0_lam_gt_1": dict(c_b=3.0, c_V=2.0, c_r=0.0, eta=0.3, s0=0.5, s_max=50.0),
    "lin_lam_gt_1": dict(c_b=3.0, c_V=2.0, c_r=0.7, eta=0.3, s0=0.5, s_max=50.0),
    "lin_lam_lt_1": dict(c_b=0.6, c_V=2.0, c_r=0.7, eta=0.2, s0=1.0, s_max=80.0),
    "lin_lam_eq_1": dict(c_b=2.0, c_V=2.0, c_r=0.5, eta=0.3, s0=0.5, s_max=50.0),
}


@pytest.mark.parametrize("name", list(PROP1_CASES))
def test_prop1_ode_picard_and_hand_closed_form_agree(name):
    c = PROP1_CASES[name]
    s0, eta, s_max = c["s0"], c["eta"], c["s_max"]
    closed = Prop1Margin(c["c_b"], c["c_V"], eta, s0, c_r=c["c_r"])
    assert closed.logarithmic == (name == "lin_lam_eq_1")
    a_b, a_V = _lin(c["c_b"]), _lin(c["c_V"])
    r = _lin(c["c_r"]) if c["c_r"] > 0 else None
    ode = ComparisonOdeMargin(a_b, a_V, r, s0=s0, eta=eta, s_max=s_max)
    pic = PicardMargin(a_b, a_V, r, s0=s0, eta=eta, s_max=s_max)
    s = np.concatenate([np.geomspace(s0, s_max, 157), np.linspace(s0, s_max, 113)])
    mine, dmine = _my_closed_form(s, c["c_b"], c["c_V"], eta, s0, c["c_r"])
    for m in (closed, ode, pic):
        assert _rel(m(s), mine) < RTOL, type(m).__name__
        assert _rel(m.derivative(s), dmine) < RTOL, type(m).__name__
    assert _rel(ode(s), pic(s)) < RTOL
    assert _rel(ode.derivative(s), pic.derivative(s)) < RTOL
    assert closed(s0) == pytest.approx(eta, rel=1e-14)
    assert ode(s0) == pytest.approx(eta, rel=1e-12) and pic(s0) == pytest.approx(eta, rel=1e-12)
    # the minimal solution satisfies the ODE with equality, hence Assumption 2 on [s0, s_max]
    for m in (closed, ode, pic):
        rep = check_assumption2(m, a_b, a_V, r, s=s, rtol=1e-7)
        assert rep.satisfied, (type(m).__name__, rep)


def test_prop1_against_appendix_d_quadrature_with_nonlinear_residual():
    """Appendix D's general representation with a nonlinear r, evaluated by quadrature,
    against the ODE and Picard margins (independent of the closed forms)."""
    c_b, c_V, eta, s0, s_max = 1.2, 2.0, 0.4, 0.5, 40.0

    def r(s):
        s = np.asarray(s, dtype=float)
        return 0.3 * s**2 / (1 + s)

    s = np.geomspace(s0, s_max, 41)
    phi_ref, dphi_ref = _appendix_d_reference(s, c_b, c_V, eta, s0, r)
    ode = ComparisonOdeMargin(_lin(c_b), _lin(c_V), r, s0=s0, eta=eta, s_max=s_max)
    pic = PicardMargin(_lin(c_b), _lin(c_V), r, s0=s0, eta=eta, s_max=s_max)
    for m in (ode, pic):
        assert _rel(m(s), phi_ref) < RTOL
        assert _rel(m.derivative(s), dphi_ref) < RTOL


def test_prop1_linear_residual_against_appendix_d_quadrature():
    c_b, c_V, c_r, eta, s0 = 3.0, 2.0, 0.7, 0.3, 0.5
    s = np.geomspace(s0, 50.0, 23)
    phi_ref, dphi_ref = _appendix_d_reference(s, c_b, c_V, eta, s0, lambda t: c_r * t)
    m = Prop1Margin(c_b, c_V, eta, s0, c_r=c_r)
    assert _rel(m(s), phi_ref) < 1e-9
    assert _rel(m.derivative(s), dphi_ref) < 1e-9


def test_prop1_r0_power_law_below_s0_and_at_zero():
    """r ≡ 0: φ = η (s/s0)^λ on all of [0, ∞), K∞, Assumption 2 with equality everywhere."""
    for c_b, c_V in ((1.0, 2.0), (3.0, 2.0), (2.0, 2.0)):
        m = Prop1Margin(c_b, c_V, eta=0.3, s0=0.5)
        s = np.geomspace(1e-6, 1e3, 301)
        lam = c_b / c_V
        np.testing.assert_allclose(m(s), 0.3 * (s / 0.5) ** lam, rtol=1e-13)
        assert m(0.0) == 0.0
        assert np.all(np.diff(m(s)) > 0)  # strictly increasing
        rep = check_assumption2(m, _lin(c_b), _lin(c_V))  # default grid incl. s = 0
        assert rep.satisfied, rep
    # φ'(0) = +∞ for λ < 1 (not Lipschitz) and 0 for λ > 1
    assert Prop1Margin(1.0, 2.0, 0.3, 0.5).derivative(0.0) == np.inf
    assert Prop1Margin(3.0, 2.0, 0.3, 0.5).derivative(0.0) == 0.0


def test_theorem2_minimality_linear_margin_dominates_minimal():
    """Theorem 2: any φ satisfying the inequality with φ(s0) ≥ η lies above the minimal y."""
    c_b, c_V, s0 = 1.0, 3.0, 0.5
    lin = LinearMargin(c_phi=0.8, c_b=c_b, c_V=c_V, s0=s0)
    c_r = 0.5 * lin.absorbed_residual_gain  # smaller residual: inequality holds strictly
    r = _lin(c_r)
    assert check_assumption2(lin, _lin(c_b), _lin(c_V), r).satisfied
    minimal = Prop1Margin(c_b, c_V, eta=lin.eta, s0=s0, c_r=c_r)
    s = np.geomspace(s0, 200.0, 200)
    assert np.all(lin(s) >= minimal(s) * (1 - 1e-12))
    assert lin(s0) == pytest.approx(minimal(s0))
    assert np.all(lin(s[1:]) > minimal(s[1:]))  # strictly above since the inequality is strict


# --------------------------------------------------------------------------------------------
# Appendix E: linear margins
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("c_b, c_V", [(2.0, 2.0), (3.0, 2.0)])
def test_linear_margin_requires_c_V_greater_than_c_b(c_b, c_V):
    with pytest.raises(ValueError, match="c_V > c_b"):
        LinearMargin(c_phi=1.0, c_b=c_b, c_V=c_V)


def test_linear_margin_absorbed_residual_and_assumption2():
    c_phi, c_b, c_V = 0.7, 1.5, 4.0
    m = LinearMargin(c_phi, c_b, c_V, s0=2.0)
    c_r = c_phi * (c_V - c_b)
    assert m.absorbed_residual_gain == pytest.approx(c_r, rel=1e-15)
    assert m.eta == pytest.approx(c_phi * 2.0)
    s = np.geomspace(1e-3, 1e3, 50)
    np.testing.assert_allclose(m(s), c_phi * s)
    np.testing.assert_allclose(m.derivative(s), c_phi)
    a_b, a_V = _lin(c_b), _lin(c_V)
    ok = check_assumption2(m, a_b, a_V, _lin(c_r))
    assert ok.satisfied and abs(ok.worst_violation) < 1e-9
    bigger = 1.01 * c_r
    bad = check_assumption2(m, a_b, a_V, _lin(bigger))
    assert not bad.satisfied
    # independent reproduction on the default grid: violation = 0.01 c_r s, scale max(1, |rhs|)
    grid = np.concatenate([[0.0], np.geomspace(1e-6, 1e3, 2001)])
    viol = (bigger - c_r) * grid
    scale = np.maximum(1.0, c_b * c_phi * grid + bigger * grid)
    # the relative violation is flat once |rhs| ≥ 1, so s_worst is any maximizer: check that
    # the reported point is one, and that the reported numbers are the values there
    rel = viol / scale
    j = np.flatnonzero(grid == bad.s_worst)
    assert j.size == 1
    assert rel[j[0]] == pytest.approx(rel.max(), rel=1e-9)
    assert bad.worst_relative_violation == pytest.approx(rel.max(), rel=1e-9)
    assert bad.worst_violation == pytest.approx(viol[j[0]], rel=1e-9)
    assert rel.max() == pytest.approx(0.01 * c_r / (c_b * c_phi + bigger), rel=1e-9)


# --------------------------------------------------------------------------------------------
# check_assumption2 on deliberately too-small margins
# --------------------------------------------------------------------------------------------


class _ScaledMargin(Margin):
    """k × another margin (φ and φ' scaled)."""

    def __init__(self, base, k):
        self.base, self.k, self.s0, self.eta = base, k, base.s0, k * base.eta

    def __call__(self, s):
        return self.k * self.base(s)

    def derivative(self, s):
        return self.k * self.base.derivative(s)


def test_check_assumption2_detects_too_small_exponent():
    """φ = η (s/s0)^λ' with λ' = λ/2 < λ: φ'α_V = c_b/2·φ < α_b(φ) for every s > 0."""
    c_b, c_V = 3.0, 2.0
    bad = Prop1Margin(0.5 * c_b, c_V, eta=0.3, s0=0.5)  # exponent λ/2
    s = np.linspace(0.0, 20.0, 401)
    rep = check_assumption2(bad, _lin(c_b), _lin(c_V), s=s)
    assert not rep.satisfied
    phi = 0.3 * (s / 0.5) ** (0.5 * c_b / c_V)
    viol = c_b * phi - (0.5 * c_b / c_V) * phi / np.where(s > 0, s, 1) * c_V * s
    scale = np.maximum(1.0, c_b * phi)
    rel = viol / scale
    j = np.flatnonzero(s == rep.s_worst)
    assert j.size == 1
    assert rel[j[0]] == pytest.approx(rel.max(), rel=1e-9)  # flat maximum once c_b φ ≥ 1
    assert rep.worst_violation == pytest.approx(viol[j[0]], rel=1e-9)
    assert rep.worst_relative_violation == pytest.approx(0.5, rel=1e-9)  # (c_b − c_b/2)/c_b
    assert check_assumption2(Prop1Margin(c_b, c_V, 0.3, 0.5), _lin(c_b), _lin(c_V), s=s).satisfied


def test_check_assumption2_detects_half_of_minimal_with_residual():
    """With r > 0, ½·(minimal φ) violates by ½ r(s) on [s0, s_max] (the r ≡ 0 equation is
    homogeneous, so scaling alone would not violate it)."""
    c_b, c_V, c_r, eta, s0 = 1.0, 2.0, 0.4, 0.3, 1.0
    minimal = Prop1Margin(c_b, c_V, eta, s0, c_r=c_r)
    half = _ScaledMargin(minimal, 0.5)
    s = np.geomspace(s0, 100.0, 300)
    a_b, a_V, r = _lin(c_b), _lin(c_V), _lin(c_r)
    assert check_assumption2(minimal, a_b, a_V, r, s=s).satisfied
    rep = check_assumption2(half, a_b, a_V, r, s=s)
    assert not rep.satisfied
    phi_min, _ = _my_closed_form(s, c_b, c_V, eta, s0, c_r)
    viol = 0.5 * c_r * s
    scale = np.maximum(1.0, c_b * 0.5 * phi_min + c_r * s)
    k = np.argmax(viol / scale)
    assert rep.s_worst == pytest.approx(s[k])
    assert rep.worst_violation == pytest.approx(viol[k], rel=1e-6)


def test_check_assumption2_locates_violation_of_prop1_chord_below_s0():
    """Prop1Margin with c_r > 0 continues φ below s0 by the chord η s/s0, which satisfies
    Assumption 2 there iff η (c_V − c_b)/s0 ≥ c_r. Violate that: the worst point is just below
    s0 (the violation (c_r − η(c_V−c_b)/s0)·s grows with s, and above s0 equality holds)."""
    c_b, c_V, eta, s0, c_r = 1.0, 2.0, 0.1, 0.5, 0.5
    assert eta * (c_V - c_b) / s0 < c_r
    m = Prop1Margin(c_b, c_V, eta, s0, c_r=c_r)
    s = np.linspace(0.0, 2.0, 401)  # contains s0 = 0.5 exactly, step 0.005
    rep = check_assumption2(m, _lin(c_b), _lin(c_V), _lin(c_r), s=s)
    assert not rep.satisfied
    assert rep.s_worst == pytest.approx(s0 - 0.005)
    assert rep.worst_violation == pytest.approx(
        (c_r - eta * (c_V - c_b) / s0) * rep.s_worst, rel=1e-9
    )
    # with η large enough the chord is fine and the whole [0, ∞) grid passes
    ok = Prop1Margin(c_b, c_V, eta=0.3, s0=s0, c_r=c_r)
    assert 0.3 * (c_V - c_b) / s0 >= c_r
    assert check_assumption2(ok, _lin(c_b), _lin(c_V), _lin(c_r)).satisfied


# --------------------------------------------------------------------------------------------
# nonlinear class-K example (Theorem 2 / eq. 12)
# --------------------------------------------------------------------------------------------


def _alpha_b_nl(s):
    s = np.asarray(s, dtype=float)
    return s + s**3 / (1 + s**2)


def test_nonlinear_class_K_ode_and_picard_agree_and_satisfy_assumption2():
    a_V, r = _lin(2.0), _lin(0.1)
    s0, eta, s_max = 1.0, 0.5, 100.0
    # α_b is class K∞: α_b(0) = 0 and strictly increasing
    t = np.linspace(0, 50, 1001)
    assert _alpha_b_nl(0.0) == 0.0 and np.all(np.diff(_alpha_b_nl(t)) > 0)
    ode = ComparisonOdeMargin(_alpha_b_nl, a_V, r, s0=s0, eta=eta, s_max=s_max)
    pic = PicardMargin(_alpha_b_nl, a_V, r, s0=s0, eta=eta, s_max=s_max)
    assert 1 < pic.iterations < 500
    s = np.concatenate([np.geomspace(s0, s_max, 211), np.linspace(s0, s_max, 97)])
    assert _rel(ode(s), pic(s)) < RTOL
    assert _rel(ode.derivative(s), pic.derivative(s)) < RTOL
    for m in (ode, pic):
        rep = check_assumption2(m, _alpha_b_nl, a_V, r, s=s, rtol=1e-7)
        assert rep.satisfied, rep
        assert np.all(np.diff(m(np.sort(s))) >= 0)
    # the tabulated φ' really is the derivative of the tabulated φ (central differences)
    sm = np.geomspace(1.1, 90.0, 25)
    h = 1e-5 * sm
    fd = (ode(sm + h) - ode(sm - h)) / (2 * h)
    assert _rel(ode.derivative(sm), fd) < 1e-6
    # a margin for a smaller residual violates Assumption 2 with this r
    small = ComparisonOdeMargin(_alpha_b_nl, a_V, _lin(0.05), s0=s0, eta=eta, s_max=s_max)
    assert not check_assumption2(small, _alpha_b_nl, a_V, r, s=s).satisfied


def test_tabulated_margin_continuations():
    ode = ComparisonOdeMargin(_lin(1.0), _lin(2.0), None, s0=1.0, eta=0.5, s_max=10.0)
    # below s0: chord η s/s0
    np.testing.assert_allclose(ode(np.array([0.0, 0.25, 0.5])), [0.0, 0.125, 0.25])
    np.testing.assert_allclose(ode.derivative(np.array([0.0, 0.5])), [0.5, 0.5])
    # above s_max: linear with slope φ'(s_max)
    slope = float(ode.derivative(10.0))
    assert float(ode(12.0)) == pytest.approx(float(ode(10.0)) + 2 * slope, rel=1e-12)
    assert float(ode.derivative(12.0)) == pytest.approx(slope)


# --------------------------------------------------------------------------------------------
# bad inputs
# --------------------------------------------------------------------------------------------


def test_margin_bad_arguments():
    for kw in (dict(c_b=0.0), dict(c_V=-1.0), dict(eta=0.0), dict(s0=-1.0)):
        args = dict(c_b=1.0, c_V=2.0, eta=0.3, s0=0.5) | kw
        with pytest.raises(ValueError, match="must be > 0"):
            Prop1Margin(**args)
    with pytest.raises(ValueError, match="c_r"):
        Prop1Margin(1.0, 2.0, 0.3, 0.5, c_r=-0.1)
    with pytest.raises(ValueError, match=">= 0"):
        Prop1Margin(1.0, 2.0, 0.3, 0.5)(np.array([1.0, -1e-3]))
    with pytest.raises(ValueError, match=">= 0"):
        LinearMargin(1.0, 1.0, 2.0).derivative(-1.0)
    with pytest.raises(ValueError, match="s_max"):
        ComparisonOdeMargin(_lin(1.0), _lin(2.0), s0=1.0, eta=0.5, s_max=1.0)
    with pytest.raises(TypeError, match="callable"):
        PicardMargin(1.0, _lin(2.0), s0=1.0, eta=0.5, s_max=3.0)
    with pytest.raises(ValueError, match="eta"):
        PicardMargin(_lin(1.0), _lin(2.0), s0=1.0, eta=0.0, s_max=3.0)


def test_picard_reports_non_convergence():
    with pytest.raises(RuntimeError, match="no convergence"):
        PicardMargin(_lin(3.0), _lin(1.0), s0=1.0, eta=0.5, s_max=100.0, max_iterations=5)


@pytest.mark.parametrize("eps", [1e-10, 1e-11, 3e-12])
def test_prop1_linear_residual_accurate_near_lambda_one(eps):
    # BUG (margins.py:115 and :127-129, Prop1Margin._closed / _closed_derivative): for
    # 0 < |λ − 1| just above lambda_tol (1e-12) the λ ≠ 1 formula
    # c_r/(c_V(1−λ))·(s − s^λ s0^{1−λ}) suffers catastrophic cancellation (relative error
    # ~1e-16/|1−λ|: 2e-5 at |1−λ| = 2e-12). Fix: evaluate it as
    # (c_r/c_V)·s·expm1((λ−1)L)/(λ−1) with L = log(s/s0) (and derivative
    # (c_r/c_V)·(expm1((λ−1)L)/(λ−1) + (s/s0)^{λ−1})), which tends to the λ = 1 case.
    c_V, c_r, eta, s0 = 2.0, 0.4, 0.3, 0.5
    m = Prop1Margin(c_V * (1 + eps), c_V, eta, s0, c_r=c_r)
    assert not m.logarithmic
    s = np.geomspace(s0, 50.0, 31)
    lam = 1 + eps
    L = np.log(s / s0)
    ref = eta * (s / s0) ** lam + c_r / c_V * s * np.expm1((lam - 1) * L) / (lam - 1)
    dref = eta * lam / s0 * (s / s0) ** (lam - 1) + c_r / c_V * (
        np.expm1((lam - 1) * L) / (lam - 1) + (s / s0) ** (lam - 1)
    )
    assert _rel(m(s), ref) < RTOL
    assert _rel(m.derivative(s), dref) < RTOL
