"""The replay (one recording, both flights) and the scene, checked in Python: which scene-tree
paths exist, and what the recording animates, against the flights' logs.

The recording is checked through a stand-in for ``MeshcatAnimation`` that keeps every call
(:class:`RecordingAnimation`); ``test_browser.py`` checks what a browser then shows.
"""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.geometry import MeshcatAnimation

from tcbf_drake import metrics, viz
from tcbf_drake.flight import fly_both
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.scenario import load_scenario

pytestmark = pytest.mark.slow
DURATION = 8.0


class RecordingAnimation:
    """Duck-types ``MeshcatAnimation`` (frame, SetTransform, SetProperty) and keeps the calls."""

    def __init__(self, fps=30.0):
        self._ref = MeshcatAnimation(fps)
        self.transforms = {}  # path -> {frame: RigidTransform}
        self.properties = {}  # (path, property) -> {frame: value}

    def frame(self, t):
        return self._ref.frame(t)

    def SetTransform(self, frame, path, X):
        self.transforms.setdefault(path, {})[frame] = X

    def SetProperty(self, frame, path, prop, value):
        self.properties.setdefault((path, prop), {})[frame] = value


@pytest.fixture(scope="module")
def flown():
    """head_on (the nominal flight runs into the obstacle), flown with a meshcat."""
    scenario = load_scenario("head_on")
    meshcat = viz.start_meshcat()
    nominal, filtered, nav = fly_both(scenario, duration=DURATION, meshcat=meshcat)
    runs = {"nominal": nominal, "filtered": filtered}
    html = viz.publish_replay(meshcat, scenario, nav, runs, "test")
    return scenario, meshcat, nav, runs, html


def test_scene_tree_reads_as_a_legend(flown):
    scenario, meshcat, nav, runs, _ = flown
    for key in (
        "obstacles",
        "shells",
        "start",
        "goal",
        "bounds",
        "rrt",
        "minsnap",
        "filtered_trail",
        "nominal_trail",
        "nominal_vehicle",
        "filtered_body",
        "collision",
        "commanded",
        "realised",
    ):
        assert meshcat.HasPath(viz.LEGEND[key]), key
    assert meshcat.HasPath(f"{viz.LEGEND['shells']}/0")
    assert meshcat.HasPath(f"/drake/{viz.VEHICLE_PREFIX['filtered']}")  # Drake's visualizer
    # the paper's exact witness map: Π(x2) is the vehicle's own (p, v), so it is not drawn
    assert not meshcat.HasPath(viz.LEGEND["abstract"])


def test_nominal_vehicle_follows_the_nominal_flight(flown):
    scenario, meshcat, nav, runs, _ = flown
    anim = RecordingAnimation()
    drawn = viz.animate_flights(meshcat, anim, scenario, nav, runs)
    poses = anim.transforms[viz.LEGEND["nominal_vehicle"]]
    assert drawn["nominal_vehicle"] == len(poses) >= DURATION * 30 - 1
    logs = runs["nominal"].logs
    t, X = logs["state_t"], logs["state"]
    for frame, pose in list(poses.items())[:: max(len(poses) // 25, 1)]:
        i = np.flatnonzero(np.array([anim.frame(x) for x in t]) == frame)[-1]
        np.testing.assert_allclose(pose.translation(), X[qs.P, i], atol=1e-12)
        np.testing.assert_allclose(pose.rotation().matrix(), X[qs.R, i].reshape(3, 3), atol=1e-9)
    # the two vehicles part: the filtered one goes around the obstacle
    gap = np.linalg.norm(
        runs["filtered"].logs["state"][qs.P] - runs["nominal"].logs["state"][qs.P], axis=0
    )
    assert gap.max() > 0.5


def test_collision_marker_when_and_where_the_nominal_flight_hits(flown):
    scenario, meshcat, nav, runs, _ = flown
    hit = viz.first_collision(scenario, nav.params, runs["nominal"].logs)
    assert hit is not None
    t_hit, p_hit = hit
    dist = np.linalg.norm(p_hit - scenario.centers[0])
    assert dist - scenario.radii[0] - nav.params.body_radius < 0
    assert viz.first_collision(scenario, nav.params, runs["filtered"].logs) is None
    anim = RecordingAnimation()
    viz.animate_flights(meshcat, anim, scenario, nav, runs)
    vis = anim.properties[(viz.LEGEND["collision"], "visible")]
    assert vis == {0: False, anim.frame(t_hit): True}


def test_trail_grows_with_time_and_carries_the_status(flown):
    scenario, meshcat, nav, runs, _ = flown
    anim = RecordingAnimation()
    drawn = viz.animate_flights(meshcat, anim, scenario, nav, runs)
    style = viz.ReplayStyle()
    n = drawn[viz.LEGEND["filtered_trail"].rsplit("/", 1)[-1]]
    assert n == pytest.approx(DURATION / style.trail_period + 1, abs=1)
    shown = sorted(
        max(v for v in frames if frames[v])
        for (path, prop), frames in anim.properties.items()
        if path.startswith(viz.LEGEND["filtered_trail"] + "/") and prop == "visible"
    )
    assert shown[0] <= 1 and shown[-1] >= anim.frame(DURATION - 2 * style.trail_period)
    t, s = metrics.tick_status(runs["filtered"].logs)
    assert {0, 1} <= set(s)  # the filter passed u_nom through and acted on this flight


def test_tick_status_codes():
    logs = {
        "status_t": np.arange(5) * 0.002,
        "status": np.array([[0.0, 0.0, 1.0, 2.0, 0.0]]),
        "intervention": np.array([[0.0, 0.3, 0.2, 0.1, 1e-12]]),
    }
    t, s = metrics.tick_status(logs)
    assert s.tolist() == [0, 1, 2, 3, 0]
    assert [metrics.STATUS_NAMES[k] for k in s] == [
        "nominal",
        "active",
        "slack",
        "fallback",
        "nominal",
    ]


def test_thrust_vectors_against_the_logs(flown):
    scenario, meshcat, nav, runs, _ = flown
    assert scenario.filter.formulation == "braking"  # the default: its decision is a [m/s²]
    logs = runs["filtered"].logs
    t, commanded, realised = viz.thrust_vectors(scenario, nav, logs)
    f = logs["u_applied"][0, : len(t)]
    np.testing.assert_allclose(np.linalg.norm(realised, axis=1), np.abs(f), rtol=1e-6)  # R drifts
    p = nav.params
    a = commanded / p.mass - np.array([0, 0, p.gravity])
    np.testing.assert_allclose(a, logs["qp_solution"][:, : len(t)].T, atol=1e-12)
    # the arrows are scaled to the thrust: length = arrow_scale · |f|
    anim = RecordingAnimation()
    viz.animate_flights(meshcat, anim, scenario, nav, runs)
    scales = anim.properties[(viz.LEGEND["realised"], "scale")]
    lengths = np.array([v[2] for v in scales.values()])
    assert np.all(lengths > 0) and np.ptp(lengths) > 0
    hover = p.mass * p.gravity * viz.ReplayStyle().arrow_scale
    assert np.median(lengths) == pytest.approx(hover, rel=0.1)
    # the acceleration formulation's decision is an acceleration too: the same arrows
    accel = dataclasses.replace(scenario, filter=dataclasses.replace(scenario.filter))
    accel.filter.formulation = "acceleration"
    same = zip(viz.thrust_vectors(accel, nav, logs), (t, commanded, realised), strict=True)
    for mine, theirs in same:
        np.testing.assert_array_equal(mine, theirs)
    # the paper's formulation decides u2 directly: no thrust-vector arrows
    paper = dataclasses.replace(scenario, filter=dataclasses.replace(scenario.filter))
    paper.filter.formulation = "paper"
    assert viz.thrust_vectors(paper, nav, logs) is None


def test_abstract_state_drawn_where_it_differs(flown):
    scenario, meshcat, nav, runs, _ = flown

    class ShiftedWitness:  # a witness map that is not the identity on p
        def __init__(self, witness):
            self.witness = witness

        def __call__(self, x2):
            x1 = np.array(self.witness(x2), dtype=float)
            x1[:3] += [0.0, 0.0, 0.4]
            return x1

    nav2 = dataclasses.replace(
        nav, transfer=SimpleNamespace(witness=ShiftedWitness(nav.transfer.witness))
    )
    anim = RecordingAnimation()
    drawn = viz.animate_flights(meshcat, anim, scenario, nav2, runs)
    assert drawn["abstract"] > 0
    poses = anim.transforms[viz.LEGEND["abstract"]]
    frame, pose = next(iter(poses.items()))
    assert pose.translation()[2] == pytest.approx(
        runs["filtered"].logs["state"][2, 0] + 0.4, abs=1e-9
    )
    meshcat.Delete(viz.LEGEND["abstract"])


def test_replay_html_is_titled_and_seekable(flown):
    *_, html = flown
    assert "<title>test</title>" in html
    assert 'get("t")' in html and "a.seek(t)" in html
    assert html.rfind("a.seek(t)") < html.rfind("</body>")


def test_the_legend_is_on_the_page(flown):
    """The replay carries the legend as an overlay (not only the scene tree's names): one line
    per entry, each with the swatches of the colours the scene draws with."""
    import html as html_lib
    import re

    *_, html = flown
    assert html.count('id="tcbf-legend"') == 1
    box = html[html.index('id="tcbf-legend"') : html.rfind("</body>")]
    assert "pointer-events:none" in box and "position:fixed" in box
    for label, colours in viz.OVERLAY_LEGEND:
        line = re.search(
            r"<div>((?:<span[^>]*></span>)+) " + re.escape(html_lib.escape(label)), box
        )
        assert line is not None, label
        swatches = re.findall(r"background:(rgb\([0-9,]+\))", line.group(1))
        assert swatches == [viz._css(c) for c in colours], label
    # the colours are the scene's: the nominal vehicle orange, the collision magenta
    assert viz._css(viz.ORANGE) == "rgb(255,128,0)" and viz._css(viz.MAGENTA) == "rgb(255,0,255)"
    assert len(viz.OVERLAY_LEGEND) >= 9


def test_a_pin_stands_above_each_vehicle(flown):
    """Each flight's pin follows its logged position (translation only) and its head stands
    ``pin_height`` above it: 0.3 m above the tallest obstacle at the start's height."""
    scenario, meshcat, nav, runs, _ = flown
    top = max(o.center[2] + o.radius for o in scenario.obstacles)
    assert viz.pin_height(scenario) == pytest.approx(top + 0.3 - scenario.start[2])
    anim = RecordingAnimation()
    drawn = viz.animate_flights(meshcat, anim, scenario, nav, runs)
    for label in ("filtered", "nominal"):
        path = viz.LEGEND[f"{label}_pin"]
        assert drawn[f"{label}_pin"] > 100
        assert meshcat.HasPath(f"{path}/head") and meshcat.HasPath(f"{path}/stem")
        logs = runs[label].logs
        frames = anim.transforms[path]
        ks, idx = viz._frame_indices(anim, logs["state_t"])  # the sample of each frame
        assert sorted(frames) == sorted(int(k) for k in ks)
        for k, i in list(zip(ks, idx, strict=True))[:: max(1, len(ks) // 7)]:
            np.testing.assert_array_equal(frames[int(k)].translation(), logs["state"][0:3, i])
        # and the last frame holds the pin at (within 5 cm of) where the flight ended
        assert np.linalg.norm(frames[max(frames)].translation() - logs["state"][0:3, -1]) < 0.05
