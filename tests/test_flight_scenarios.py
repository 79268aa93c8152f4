"""Closed-loop flights (Sec. 4.4) of the original shipped scenarios with ``flight.fly_both``
in the **paper's formulation** (``filter.formulation: paper``; the acceleration formulation,
now the default, is tested in ``test_flight_acceleration.py``): the
nominal flight collides, the filtered flight is collision-free, reaches the goal and never
falls back, the filter intervenes only when the nominal input violates a row (or the rotor
box) and only near obstacles, and logged ticks replay exactly to a certified QP optimum.

Run with ``-s`` to see the per-scenario numbers (slack ticks, slack_max, active rows,
intervention fraction, farthest intervention) that answer "how often does thrust alone
suffice": in the paper's instance only the thrust column of A(x2) is non-zero.

Log convention (Drake): a ``VectorLogSink`` publishes at t_k *before* the filter's discrete
update at t_k, so the filter outputs logged at index k were computed from the state logged at
index k − 1 (checked exactly by ``test_logged_ticks_replay_to_certified_optimum``).
"""

import numpy as np
import pytest
from scipy.optimize import nnls

from tcbf_drake.flight import GOAL_TOLERANCE, fly_both
from tcbf_drake.safety.filter import FilterConfig, TcbfFilter, rotor_polytope
from tcbf_drake.scenario import load_scenario

pytestmark = pytest.mark.slow

SCENARIOS = (
    "forest_demo",
    "forest_b",
    "forest_c",
    "forest_d",
    "forest_e",
    "head_on",
    "overhang",
    "narrow_passage",
    "climb_over",
)

#: Known, reported limitations of the paper's instance (thrust along the body axis is the only
#: input that enters A(x2)): kept as they are, not tuned. Numbers measured with the default
#: configuration (active-set solver, rotor floor 0.25, SE(3) thrust cone):
#: forest_c — the filter needs slack for 1285 ticks (slack_max 12.6): spheres above and below
#:   the path make the thrust rows conflict; the filtered flight hits a sphere (true clearance
#:   −0.209 m, nominal −0.100 m).
#: (forest_d passes, narrowly: 473 slack ticks, slack_max 11.8, tilt 56°, and it rises 0.2 m
#:  above the planning box's ceiling, which no barrier guards.)
#: forest_e — 799 slack ticks (slack_max 9.3); the filtered flight hits a sphere (−0.061 m,
#:   nominal −0.082 m).
KNOWN_LIMITATIONS = {
    "forest_c": "thrust-only rows conflict between spheres above and below: collides",
    "forest_e": "thrust-only rows conflict: collides",
}


def _marked(names, limited=KNOWN_LIMITATIONS):
    """Parametrize ``names``; a known limitation is a strict xfail (a fix would show up)."""
    return [
        pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=limited[n]))
        if n in limited
        else n
        for n in names
    ]


EPS = 1e-9  # the intervention threshold of the brief and of flight.INTERVENTION_EPS

_CACHE: dict = {}
SUMMARY: dict = {}


def flown(name):
    """(scenario, nominal, filtered, nav) for a shipped scenario, flown once per session;
    ``"name@solver"`` flies it with ``filter.solver`` overridden."""
    if name not in _CACHE:
        base, _, solver = name.partition("@")
        scenario = load_scenario(base)
        scenario.filter.formulation = "paper"  # this file tests the paper's formulation
        if solver:
            scenario.filter.solver = solver
        nominal, filtered, nav = fly_both(scenario)
        _CACHE[name] = (scenario, nominal, filtered, nav)
    return _CACHE[name]


# --------------------------------------------------------------------------------------------
# independent closed form of the rows (paper instance: V(Π(x2), x2) = 0, φ(0) = 0, r = 0)
# --------------------------------------------------------------------------------------------


def rows_closed_form(X, centers, rho, k1, k2, mass, g):
    """Rows ``A_f f ≥ b`` of the exponential CBF ``ḃ1 ≥ −k2 b1`` for every logged state.

    With d = p − c, ``b1 = 2 d·v + k1(‖d‖² − ρ²)`` and
    ``ḃ1 = 2‖v‖² + 2 d·(f/m R e3 − g e3) + 2 k1 d·v``, so ``A_f = 2 d·R e3 / m`` and
    ``b = −k2 b1 − 2‖v‖² − 2 k1 d·v + 2 g d_z``. Shapes (T, N)."""
    p, v, bz = X[0:3].T, X[3:6].T, X[[8, 11, 14]].T
    d = p[:, None, :] - centers[None]
    dv = np.einsum("tij,tj->ti", d, v)
    b1 = 2 * dv + k1 * (np.sum(d * d, axis=2) - rho[None] ** 2)
    A_f = 2 * np.einsum("tij,tj->ti", d, bz) / mass
    b = -k2 * b1 - 2 * np.sum(v * v, axis=1)[:, None] - 2 * k1 * dv + 2 * g * d[:, :, 2]
    return A_f, b


def activation_clearance(v, rho, k1, k2):
    """Largest clearance ‖p − c‖ − ρ at which a row can bind for a vehicle approaching the
    obstacle head-on at speed v without accelerating: the largest root d* of
    ``k1 k2 (d² − ρ²) − 2 (k1 + k2) v d + 2 v² = 0`` (ḧ + (k1+k2)ḣ + k1k2 h = 0 with
    ḣ = −2dv, ḧ = 2v²), minus ρ. Any other direction of approach gives a smaller value."""
    a, bq, c = k1 * k2, -2 * (k1 + k2) * v, 2 * v**2 - k1 * k2 * rho**2
    return (-bq + np.sqrt(bq**2 - 4 * a * c)) / (2 * a) - rho


def analysis(name):
    """Per-tick quantities of the filtered flight, aligned to the filter's ticks."""
    scenario, nominal, filtered, nav = flown(name)
    params = nav.params
    L = filtered.logs
    X = L["state"]
    # filter outputs at log index k were computed from the state at index k − 1 (k ≥ 1)
    Xs = np.concatenate([X[:, :1], X[:, :-1]], axis=1)
    rho = scenario.inflated_radii(params)
    gains = scenario.gains
    A_f, b = rows_closed_form(
        Xs, scenario.centers, rho, gains.k_b1, gains.k_b2, params.mass, params.gravity
    )
    u_nom = L["u_nom"]
    G, h, _ = rotor_polytope(params)
    s = np.linalg.norm(G, axis=1)
    box_viol = np.max((G / s[:, None]) @ u_nom - (h / s)[:, None], axis=0)
    row_viol = np.max(b - A_f * u_nom[0][:, None], axis=1)
    dist = np.linalg.norm(Xs[0:3].T[:, None, :] - scenario.centers[None], axis=2)
    clearance = np.min(dist - rho[None], axis=1)
    a_nom = (u_nom[0][:, None] / params.mass) * Xs[[8, 11, 14]].T - [0, 0, params.gravity]
    return {
        "scenario": scenario,
        "nominal": nominal,
        "filtered": filtered,
        "nav": nav,
        "intervention": L["intervention"][0],
        "status": L["status"][0],
        "row_viol": row_viol,
        "box_viol": box_viol,
        "row_scale": 1.0 + np.max(np.abs(b), axis=1),
        "clearance": clearance,
        "speed": np.linalg.norm(Xs[3:6], axis=0),
        "a_nom": np.linalg.norm(a_nom, axis=1),
        "rho": rho,
    }


def record(name, **values):
    SUMMARY.setdefault(name, {}).update(values)


# --------------------------------------------------------------------------------------------
# the flights
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SCENARIOS)
def test_nominal_flight_collides(name):
    _, nominal, _, _ = flown(name)
    m = nominal.metrics
    record(name, nominal_min_clearance=m.min_clearance_true)
    assert m.collided is True
    assert m.min_clearance_true < 0


@pytest.mark.parametrize("name", _marked(SCENARIOS))
def test_filtered_flight_safe_reaches_goal_no_fallback(name):
    scenario, _, filtered, nav = flown(name)
    m, L = filtered.metrics, filtered.logs
    # recompute from the logs, independently of compute_metrics
    p = L["state"][0:3].T
    dist = np.linalg.norm(p[:, None, :] - scenario.centers[None], axis=2)
    true_clear = float(np.min(dist - scenario.radii[None] - nav.params.body_radius))
    final_err = float(np.linalg.norm(p[-1] - np.asarray(scenario.goal)))
    status = L["status"][0]
    record(
        name,
        min_clearance_true=true_clear,
        min_clearance_inflated=m.min_clearance_inflated,
        min_b2=m.min_b2,
        final_goal_error=final_err,
    )
    assert m.min_clearance_true == pytest.approx(true_clear, abs=1e-12)
    assert m.qp_failures == int(np.sum(status >= 2))
    problems = []
    if not (true_clear > 0 and m.collided is False):
        k = int(np.argmin(np.min(dist - scenario.radii[None], axis=1)))
        problems.append(
            f"collided (true clearance {true_clear:.3f} m at t = {L['state_t'][k]:.2f} s)"
        )
    if not (final_err <= GOAL_TOLERANCE and m.reached_goal is True):
        problems.append(f"missed the goal by {final_err:.3f} m")
    if m.qp_failures != 0:
        ticks = L["status_t"][status >= 2]
        problems.append(f"{m.qp_failures} fallback tick(s) (status 2) at t = {ticks[:5]}")
    assert not problems, f"{name}: " + "; ".join(problems)
    assert np.all(np.isin(status, [0.0, 1.0]))


@pytest.mark.parametrize("name", SCENARIOS)
def test_filter_intervenes_exactly_when_required(name):
    """Minimal invasiveness tick by tick: the filter changes u_nom iff u_nom violates a row
    (closed form written here) or the rotor box; otherwise u_safe = u_nom."""
    a = analysis(name)
    intervened = a["intervention"] > EPS
    infeasible = (a["row_viol"] > 1e-9 * a["row_scale"]) | (a["box_viol"] > 1e-9)
    clearly_infeasible = (a["row_viol"] > 1e-6 * a["row_scale"]) | (a["box_viol"] > 1e-6)
    spurious = np.where(intervened & ~infeasible)[0]
    missed = np.where(clearly_infeasible & ~intervened)[0]
    box_only = intervened & (a["row_viol"] <= 1e-9 * a["row_scale"])
    record(name, box_only_interventions=int(np.sum(box_only)))
    assert len(spurious) == 0, f"intervened with a feasible u_nom at ticks {spurious[:10]}"
    assert len(missed) == 0, f"left an infeasible u_nom unfiltered at ticks {missed[:10]}"


@pytest.mark.parametrize("name", SCENARIOS)
def test_filter_intervenes_only_near_obstacles(name):
    """Every intervention happens within D of an inflated obstacle, D = the head-on
    activation clearance (see :func:`activation_clearance`) at the scenario's planned top
    speed ``planner.v_max`` — the farthest a row can bind for a vehicle flying its planned
    speed without accelerating towards the obstacle (D ≈ 1.8-2.0 m for the straight-line
    scenarios at 1.5 m/s, ≈ 2.6-2.8 m for the forests at 2 m/s)."""
    a = analysis(name)
    scenario = a["scenario"]
    g = scenario.gains
    D = float(np.max(activation_clearance(scenario.planner.v_max, a["rho"], g.k_b1, g.k_b2)))
    interv = a["intervention"] > EPS
    status = a["status"]
    k_far = int(np.argmax(np.where(interv, a["clearance"], -np.inf)))
    farthest = float(a["clearance"][k_far]) if interv.any() else float("nan")
    constrained = interv & (a["row_viol"] > 1e-9 * a["row_scale"])
    # zero commanded thrust means every rotor at 0, hence M = 0: no attitude control
    L = a["filtered"].logs
    zero_thrust = L["u_applied"][0] <= 1e-6
    record(
        name,
        zero_thrust_ticks=int(np.sum(zero_thrust)),
        max_M_nom_at_zero_thrust=float(
            np.max(np.linalg.norm(L["u_nom"][1:, zero_thrust], axis=0)) if zero_thrust.any() else 0
        ),
    )
    record(
        name,
        intervention_fraction=float(np.mean(interv)),
        farthest_intervention=farthest,
        speed_there=float(a["speed"][k_far]),
        a_nom_there=float(a["a_nom"][k_far]),
        D_allowed=D,
        slack_ticks=int(np.sum(status == 1)),
        slack_max=float(np.max(a["filtered"].logs["slack"])),
        active_rows_max=int(np.max(a["filtered"].logs["active_rows"])),
        constrained_ticks=int(np.sum(constrained)),
        thrust_sufficed=int(np.sum(constrained & (status == 0))),
        ticks=len(status),
    )
    assert interv.any(), "the filter never intervened (the nominal flight collides)"
    assert farthest < D, (
        f"{name}: intervened at {farthest:.3f} m from the nearest inflated obstacle "
        f"(allowed {D:.3f} m), t = {a['filtered'].logs['intervention_t'][k_far]:.3f} s, "
        f"speed {a['speed'][k_far]:.2f} m/s, |a_nom| {a['a_nom'][k_far]:.1f} m/s²"
    )


@pytest.mark.parametrize("name", SCENARIOS + ("forest_c@clarabel",))
def test_filtered_flight_stays_in_bounds_and_upright(name):
    """The scenario's bounds are the flight volume (z = bounds.lower[2] is the ground) and a
    quadrotor that flips over has lost control; neither is counted by ``compute_metrics``
    (``collided`` looks only at the spheres), so a flight can pass every metric while
    crashing through the floor. The filtered flight must stay inside the bounds (up to the
    body radius) with its body z axis pointing up.

    ``forest_c@clarabel`` (the same scenario with ``filter: {solver: clarabel}``) is the
    regression case: before the rotor floor of the filter's input set and the SE(3) thrust
    cone, it passed every metric of metrics.json but flipped over (~150°) and fell ~2.4 m
    below the ground (the slack stage cut the thrust to 0 N, which with the rotor box forces
    M = 0). ``metrics.json`` now also reports ``out_of_bounds`` and ``max_tilt_deg``."""
    scenario, _, filtered, nav = flown(name)
    X = filtered.logs["state"]
    lo, hi = np.asarray(scenario.bounds.lower), np.asarray(scenario.bounds.upper)
    excursion = float(max(np.max(lo[:, None] - X[0:3]), np.max(X[0:3] - hi[:, None])))
    tilt = float(np.degrees(np.arccos(np.clip(np.min(X[14]), -1, 1))))
    k_low = int(np.argmin(X[2]))
    record(name, bounds_excursion=excursion, max_tilt_deg=tilt)
    assert excursion <= nav.params.body_radius, (
        f"{name}: left the bounds by {excursion:.2f} m (lowest z = {X[2, k_low]:.2f} m at "
        f"t = {filtered.logs['state_t'][k_low]:.2f} s)"
    )
    assert tilt < 90.0, f"{name}: flipped over (max tilt {tilt:.0f}°)"


def kkt_certificate(u, u0, C, d, active_tol=1e-6):
    """Relative NNLS residual of 2(u − u0) = C_activeᵀ λ, λ ≥ 0 (0: u is the optimum)."""
    grad = 2 * (u - u0)
    scale = max(np.linalg.norm(grad), 1e-12)
    active = C @ u - d <= active_tol * (1 + np.abs(d))
    if not np.any(active):
        return float(np.linalg.norm(grad) / scale)
    return float(nnls(C[active].T, grad)[1] / scale)


@pytest.mark.parametrize("name", SCENARIOS)
def test_logged_ticks_replay_to_certified_optimum(name):
    """Recorded states: re-running a fresh filter on logged (state, u_nom) pairs reproduces
    the logged u_safe (to 1e-6: at multiples of 10 ms the plant's SO(3) projection event
    moves R by ~1e-9 between the logged sample and the filter's update), and at hard-stage
    ticks with an active row that u_safe
    satisfies every row (generic ``qp_rows``) and the rotor box to 1e-6 and is certified
    optimal by the KKT conditions."""
    scenario, _, filtered, nav = flown(name)
    L = filtered.logs
    X, u_nom, u_app, status = L["state"], L["u_nom"], L["u_applied"], L["status"][0]
    G, h, vertices = rotor_polytope(nav.params)
    cfg = nav.filter.config
    filt = TcbfFilter(nav.transfer, G, h, FilterConfig(**vars(cfg)), vertices)
    s = np.linalg.norm(G, axis=1)
    Gu, hu = G / s[:, None], h / s
    ticks = np.where((L["intervention"][0] > EPS) & (status == 0))[0]
    ticks = ticks[ticks >= 1]
    assert len(ticks) > 0
    for k in ticks[np.linspace(0, len(ticks) - 1, 25).astype(int)]:
        out = filt.filter(X[:, k - 1], u_nom[:, k])
        np.testing.assert_allclose(out["u_safe"], u_app[:, k], rtol=0, atol=1e-6)
        A, b, _ = nav.transfer.qp_rows(X[:, k - 1])  # generic chain-rule rows
        u = out["u_safe"]
        assert float(np.max(b - A @ u)) <= 1e-6 * (1 + np.max(np.abs(b))), k
        assert float(np.max(Gu @ u - hu)) <= 1e-6, k
        C, d = np.vstack([A, -Gu]), np.concatenate([b, -hu])
        assert kkt_certificate(u, u_nom[:, k], C, d) <= 1e-6, k


def test_summary_metrics_match_the_logs():
    """Prints the per-scenario table (``pytest -s``) and checks, for both flights of every
    scenario, the metrics the table and README quote against a recomputation from the logs:
    the true clearance (and the collision flag it implies), the goal error, the tilt, the
    intervention and the sim time."""
    problems = []
    for name in SCENARIOS:
        scenario, nominal, filtered, nav = flown(name)
        for run in (nominal, filtered):
            m, L = run.metrics, run.logs
            p = L["state"][0:3].T
            dist = np.linalg.norm(p[:, None, :] - scenario.centers[None], axis=2)
            clear = float(np.min(dist - scenario.radii[None] - nav.params.body_radius))
            err = float(np.linalg.norm(p[-1] - np.asarray(scenario.goal)))
            tilt = float(np.degrees(np.max(np.arccos(np.clip(L["state"][14], -1, 1)))))
            interv = float(np.max(np.linalg.norm(L["u_applied"] - L["u_nom"], axis=0)))
            checks = {
                "min_clearance_true": (m.min_clearance_true, clear),
                "final_goal_error": (m.final_goal_error, err),
                "max_tilt_deg": (m.max_tilt_deg, tilt),
                "max_intervention": (m.max_intervention, interv),
                "sim_time": (m.sim_time, float(L["state_t"][-1])),
            }
            for key, (got, want) in checks.items():
                if abs(got - want) > 1e-9 * (1 + abs(want)):
                    problems.append(f"{name}/{run.label}: {key} {got} != {want}")
            if m.collided != (clear < 0):
                problems.append(f"{name}/{run.label}: collided={m.collided} with clearance {clear}")
            if run.label == "nominal" and m.max_intervention != 0.0:
                problems.append(f"{name}/nominal: intervention {m.max_intervention}")
    for name in SCENARIOS:
        flown(name)
    keys = (
        "nominal_min_clearance",
        "min_clearance_true",
        "min_clearance_inflated",
        "min_b2",
        "final_goal_error",
        "slack_ticks",
        "slack_max",
        "active_rows_max",
        "intervention_fraction",
        "constrained_ticks",
        "thrust_sufficed",
        "farthest_intervention",
        "speed_there",
        "a_nom_there",
        "D_allowed",
        "box_only_interventions",
        "zero_thrust_ticks",
        "max_M_nom_at_zero_thrust",
        "bounds_excursion",
        "max_tilt_deg",
        "ticks",
    )
    lines = [f"{'':24s}" + "".join(f"{n:>15s}" for n in SCENARIOS)]
    for key in keys:
        row = f"{key:24s}"
        for n in SCENARIOS:
            v = SUMMARY.get(n, {}).get(key, float("nan"))
            row += f"{v:15d}" if isinstance(v, int) else f"{v:15.4g}"
        lines.append(row)
    print("\n" + "\n".join(lines))
    assert not problems, "\n".join(problems)
