"""Live mode (``tcbf-drake fly --serve``): moving a meshcat slider re-flies the filtered flight
with the new value and republishes the replay. The sliders are driven through Meshcat's Python
API (``SetSliderValue``), as a browser would."""

import pytest

from tcbf_drake import viz
from tcbf_drake.live import SLIDERS, LiveSession, Slider
from tcbf_drake.scenario import load_scenario

pytestmark = pytest.mark.slow
DURATION = 4.0


def slider(field):
    return next(s for s in SLIDERS if s.field == field)


@pytest.fixture(scope="module")
def session():
    meshcat = viz.start_meshcat()
    lines = []
    s = LiveSession(meshcat, load_scenario("head_on"), duration=DURATION, report=lines.append)
    s.start()
    s.lines = lines
    return s


def test_start_flies_once_and_offers_the_sliders(session):
    assert session.flights == 1
    names = set(session.meshcat.GetSliderNames())
    assert {s.name for s in SLIDERS} <= names
    assert session.meshcat.GetSliderValue(slider("k_b1").name) == pytest.approx(1.5)
    assert session.meshcat.HasPath(viz.LEGEND["nominal_vehicle"])
    assert session.poll(now=0.0) is False  # nothing moved: nothing flown
    assert session.flights == 1


def test_a_settled_slider_refiles_with_its_value(session):
    before = session.runs["filtered"]
    nominal = session.runs["nominal"]
    diagram = session.nav.diagram
    name = slider("k_b1").name
    session.meshcat.SetSliderValue(name, 0.3)
    assert session.poll(now=10.0) is False  # just moved
    assert session.poll(now=10.1) is False  # not settled yet
    assert session.flights == 1
    assert session.poll(now=10.0 + session.settle + 0.01) is True
    assert session.flights == 2
    assert session.scenario.gains.k_b1 == pytest.approx(0.3)
    after = session.runs["filtered"]
    assert after is not before and session.runs["nominal"] is nominal  # nominal kept
    # a smaller k_b1 lets the vehicle come closer before the filter acts (a different flight)
    assert after.metrics.min_b2 != before.metrics.min_b2
    assert "flight 2" in session.lines[-1] and "k_b1=0.3" in session.lines[-1]
    # the gain is world data: the same diagram flew it, its transfer has the new gain
    assert session.nav.diagram is diagram and session.nav.transfer is not None
    assert session.nav.world is not None
    assert session.poll(now=20.0) is False  # unchanged since the flight


def test_the_formulation_slider_switches_the_formulation(session):
    session.meshcat.SetSliderValue(slider("formulation").name, 0)
    session.poll(now=30.0)
    assert session.poll(now=31.0) is True
    assert session.scenario.filter.formulation == "paper"
    assert session.nav.formulation.name == "paper"
    assert session.html is not None and "paper formulation" in session.html


def test_an_invalid_value_is_reported_and_not_flown():
    meshcat = viz.start_meshcat()
    lines = []
    bad = Slider("k_b1 from 0", "gains", "k_b1", 0.0, 2.0, 0.5)
    s = LiveSession(
        meshcat, load_scenario("head_on"), duration=1.0, report=lines.append, sliders=(bad,)
    )
    s.start()
    meshcat.SetSliderValue(bad.name, 0.0)
    s.poll(now=0.0)
    assert s.poll(now=5.0) is False
    assert s.flights == 1 and "gains.k_b1" in s.last_error
    assert meshcat.GetSliderValue(bad.name) == pytest.approx(1.5)  # put back
    assert "not flown" in lines[-1]


def test_adopt_needs_both_flights(session):
    with pytest.raises(ValueError, match="'nominal' and 'filtered'"):
        LiveSession(session.meshcat, session.scenario).adopt(None, {"nominal": 1}, None)


def test_fly_serve_hands_its_flights_to_the_live_session(tmp_path, monkeypatch, capsys):
    """``tcbf-drake fly --serve``: the session starts from the CLI's flights (nothing flown
    twice) and re-flies on a slider; ``serve`` is replaced by a slider move and two polls."""
    from tcbf_drake import live
    from tcbf_drake.cli import main

    seen = {}

    def serve(self, period=0.1):
        seen["flights_before"] = self.flights
        self.meshcat.SetSliderValue(slider("margin").name, 0.25)
        self.poll(now=0.0)
        seen["reflew"] = self.poll(now=1.0)
        seen["margin"] = self.scenario.filter.margin
        seen["flights_after"] = self.flights

    monkeypatch.setattr(live.LiveSession, "serve", serve)
    out = tmp_path / "o"
    args = ["fly", "--scenario", "head_on", "--duration", "2", "--out", str(out), "--serve"]
    assert main(args) == 0
    assert seen == {"flights_before": 1, "reflew": True, "margin": 0.25, "flights_after": 2}
    err = capsys.readouterr().err
    assert "localhost" in err and "move a slider" in err
