"""The figures of ``tcbf-drake fly`` (``tcbf_drake.figures``): what each one draws, read back
from its matplotlib artists, against the flights' logs."""

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from tcbf_drake import figures  # noqa: E402
from tcbf_drake.flight import fly_both  # noqa: E402
from tcbf_drake.scenario import load_scenario  # noqa: E402
from tcbf_drake.viz import STATUS_NAMES, tick_status  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def flown():
    scenario = load_scenario("head_on")
    nominal, filtered, nav = fly_both(scenario, duration=8.0)
    return scenario, nav, {"nominal": nominal, "filtered": filtered}


def brute_spans(t, s, which):
    dt = t[-1] - t[-2]
    spans, start = [], None
    for k in range(len(t)):
        if s[k] == which and start is None:
            start = t[k]
        if s[k] != which and start is not None:
            spans.append((start, t[k]))
            start = None
    if start is not None:
        spans.append((start, t[-1] + dt))
    return spans


def test_status_spans_against_a_loop():
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(2, 40))
        t = np.cumsum(rng.uniform(0.001, 0.01, n))
        s = rng.integers(0, 4, n)
        for which in range(4):
            got, want = figures.status_spans(t, s, which), brute_spans(t, s, which)
            assert len(got) == len(want)
            np.testing.assert_allclose(np.reshape(got, (-1, 2)), np.reshape(want, (-1, 2)))
    assert figures.status_spans([], [], 1) == []


def _spans(ax):
    return [p for p in ax.patches if isinstance(p, (Polygon, Rectangle)) and p.get_alpha()]


def test_figure2_has_both_flights_a_symlog_axis_and_the_status_shaded(flown):
    scenario, nav, runs = flown
    fig = figures.figure_barriers(scenario, nav, runs)
    ax_b, ax_c = fig.axes
    assert ax_b.get_yscale() == "symlog"
    lines = {ln.get_label(): ln for ln in ax_b.get_lines()}
    for name in ("nominal", "filtered"):
        line = lines[f"{name} flight: min_i b2,i"]
        logs = runs[name].logs
        expected = nav.transfer.values(logs["state"].T).min(axis=1)
        np.testing.assert_allclose(line.get_ydata(), expected)
    assert min(lines["nominal flight: min_i b2,i"].get_ydata()) < 0  # the nominal flight hits
    # the default (braking) formulation keeps its braking-distance barrier, not the paper's b2
    # (which asks for more braking than the bounded input has, and may dip below 0 while safe)
    assert scenario.filter.formulation == "braking"
    kept = lines["filtered: barrier the braking formulation keeps (b1(Π(x2)))"]
    np.testing.assert_allclose(kept.get_ydata(), runs["filtered"].logs["min_b2"][0])
    assert min(kept.get_ydata()) > 0
    t, s = tick_status(runs["filtered"].logs)
    expected = sum(len(figures.status_spans(t, s, STATUS_NAMES.index(k))) for k in figures.SHADES)
    assert expected > 0
    assert len(_spans(ax_b)) == len(_spans(ax_c)) == expected
    clear = {ln.get_label() for ln in ax_c.get_lines()}
    assert {"nominal: true clearance", "filtered: true clearance"} <= clear
    assert "[m]" in ax_c.get_ylabel() and "[m²/s]" in ax_b.get_ylabel()


def test_views_draw_obstacles_and_shells_as_circles(flown):
    scenario, nav, runs = flown
    fig = figures.figure_views(scenario, nav, runs)
    assert len(fig.axes) == 2
    rho = scenario.inflated_radii(nav.params)
    for ax, (i, j) in zip(fig.axes, [(0, 1), (0, 2)], strict=True):
        circles = [p for p in ax.patches if isinstance(p, Circle)]
        radii = sorted(c.get_radius() for c in circles)
        assert radii == pytest.approx(sorted([*scenario.radii, *rho]))
        for c in circles:
            assert c.center == pytest.approx((scenario.centers[0][i], scenario.centers[0][j]))
        labels = [ln.get_label() for ln in ax.get_lines()]
        assert {"RRT* path", "nominal flight", "filtered flight", "minimum snap"} <= set(labels)
        minsnap = next(ln for ln in ax.get_lines() if ln.get_label() == "minimum snap")
        flights = [ln for ln in ax.get_lines() if ln.get_label().endswith("flight")]
        assert all(minsnap.get_zorder() > ln.get_zorder() for ln in flights)  # drawn on top


def test_inputs_have_units_and_the_status_shaded(flown):
    scenario, nav, runs = flown
    fig = figures.figure_inputs(scenario, nav, runs)
    assert [ax.get_ylabel() for ax in fig.axes] == list(figures.INPUT_LABELS)
    assert all("[" in label and "]" in label for label in figures.INPUT_LABELS)
    assert fig.axes[-1].get_xlabel() == "t [s]"
    assert all(len(_spans(ax)) > 0 for ax in fig.axes)


def test_save_figures_writes_every_figure(flown, tmp_path):
    scenario, nav, runs = flown
    files = figures.save_figures(tmp_path, scenario, nav, runs)
    assert [f.name for f in files] == list(figures.FIGURES)
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 10_000
