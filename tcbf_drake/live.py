"""Live mode: meshcat sliders for the CBF gains (the paper's ``k_b1``, ``k_b2``; the default
braking formulation's ``a_brake``, ``k_brake``), the margin and the formulation; moving one
re-flies the filtered flight and republishes the replay (``tcbf-drake fly --serve``, and the
quick-start notebook)::

    session = LiveSession(meshcat, scenario)
    session.start()                 # plan, fly nominal and filtered, publish, add the sliders
    while True:                     # what ``--serve`` does until Ctrl-C
        session.poll()              # re-flies once a moved slider has settled
        time.sleep(0.1)

Meshcat reports a slider's value, not its release, so "released" is read as *unchanged for
``settle`` seconds* (default 0.4 s) after a change. The nominal plan and the nominal flight do
not depend on these parameters and are kept; only the filtered flight is flown again. A
combination the scenario validation refuses is reported (``last_error``) and not flown. The
server binds to localhost only (:func:`tcbf_drake.viz.start_meshcat`).
"""

from __future__ import annotations

import contextlib
import copy
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from tcbf_drake.safety.formulations import FORMULATIONS
from tcbf_drake.scenario import Scenario, ScenarioError, validate_scenario


@dataclass(frozen=True)
class Slider:
    """A meshcat slider bound to a scenario field ``section.field``."""

    name: str
    section: str
    field: str
    lo: float
    hi: float
    step: float


#: The sliders of the live mode, in the order they appear in meshcat's controls panel.
SLIDERS = (
    Slider("k_b1 [1/s] (gains)", "gains", "k_b1", 0.1, 6.0, 0.05),
    Slider("k_b2 [1/s] (gains)", "gains", "k_b2", 0.1, 12.0, 0.1),
    Slider("margin [m] (filter, rho_i)", "filter", "margin", 0.0, 0.5, 0.01),
    Slider("mu [1/s^3] (backstep)", "filter", "mu", 0.1, 20.0, 0.1),
    Slider("a_brake [m/s^2] (braking)", "filter.braking", "a_brake", 0.5, 3.9, 0.1),
    Slider("k_brake [1/s] (braking)", "filter.braking", "k_brake", 0.2, 10.0, 0.1),
    Slider(
        "formulation (" + ", ".join(f"{i} {n}" for i, n in enumerate(FORMULATIONS)) + ")",
        "filter",
        "formulation",
        0,
        len(FORMULATIONS) - 1,
        1,
    ),
)


def _section(scenario: Scenario, s: Slider):
    obj = scenario
    for part in s.section.split("."):  # "filter.braking": a nested section
        obj = getattr(obj, part)
    return obj


def _get(scenario: Scenario, s: Slider) -> float:
    value = getattr(_section(scenario, s), s.field)
    return float(FORMULATIONS.index(value)) if s.field == "formulation" else float(value)


def _set(scenario: Scenario, s: Slider, value: float) -> None:
    if s.field == "formulation":
        value = FORMULATIONS[int(round(min(max(value, s.lo), s.hi)))]
    setattr(_section(scenario, s), s.field, value)


class LiveSession:
    """Fly ``scenario`` and re-fly its filtered flight whenever a slider settles.

    Args:
        meshcat: a ``pydrake.geometry.Meshcat`` (localhost).
        scenario: the validated scenario to start from (not modified).
        controller: nominal controller name or instance (as :func:`tcbf_drake.simulate.fly`).
        duration: simulated time [s] (default: the scenario's).
        settle: [s] a slider must stay unchanged before its value is flown.
        report: called with one line after each flight (default: print to stderr).
        sliders: the :class:`Slider` s to offer (default :data:`SLIDERS`).
    """

    def __init__(
        self,
        meshcat,
        scenario: Scenario,
        *,
        controller="se3",
        duration: float | None = None,
        settle: float = 0.4,
        report: Callable[[str], None] | None = None,
        sliders: tuple[Slider, ...] = SLIDERS,
    ):
        self.meshcat = meshcat
        self.scenario = copy.deepcopy(scenario)
        self.controller = controller
        self.duration = duration
        self.settle = float(settle)
        self.sliders = tuple(sliders)
        self.report = report or (lambda line: print(line, file=sys.stderr, flush=True))
        self.runs: dict = {}
        self.nav = None
        self.plan = None
        self.flights = 0  # filtered flights flown (the first included)
        self.last_error: str | None = None
        self.html: str | None = None
        self._pending: dict | None = None
        self._flown: dict = {}
        self._changed_at = 0.0

    # -- public ---------------------------------------------------------------------------------
    def start(self, plan=None, nominal=None) -> None:
        """Plan (or reuse ``plan``), fly the nominal flight (or reuse ``nominal``, a
        ``FlightResult`` on that plan), fly the filtered one, publish, add the sliders."""
        from tcbf_drake.builder import plan_nominal
        from tcbf_drake.simulate import fly

        self.plan = plan or plan_nominal(self.scenario)
        if nominal is None:
            nominal, _ = fly(
                self.scenario,
                use_filter=False,
                controller=self.controller,
                plan=self.plan,
                duration=self.duration,
            )
        self.runs = {"nominal": nominal}
        self._fly_filtered(self.scenario)
        self._add_sliders()

    def adopt(self, plan, runs: dict, nav) -> None:
        """Start from flights already flown and published (``tcbf-drake fly`` hands over its
        ``plan``, ``runs`` with both flights and the filtered flight's ``nav``), then add
        the sliders: nothing is flown again until a slider moves."""
        if "nominal" not in runs or "filtered" not in runs:
            raise ValueError(
                f"LiveSession.adopt: runs must hold 'nominal' and 'filtered', got {sorted(runs)}"
            )
        self.plan, self.runs, self.nav = plan, dict(runs), nav
        self.flights = 1
        self._add_sliders()

    def _add_sliders(self) -> None:
        for s in self.sliders:
            if s.name in self.meshcat.GetSliderNames():
                self.meshcat.DeleteSlider(s.name)
            self.meshcat.AddSlider(s.name, s.lo, s.hi, s.step, _get(self.scenario, s))
        self._flown = self.values()  # what the sliders show for the flown scenario

    def values(self) -> dict[str, float]:
        """The sliders' current values, by slider name."""
        return {s.name: float(self.meshcat.GetSliderValue(s.name)) for s in self.sliders}

    def poll(self, now: float | None = None) -> bool:
        """Read the sliders; re-fly if they changed and have been still for ``settle`` s.
        Returns ``True`` when a flight was flown. ``now``: a monotonic time [s] (tests)."""
        now = time.monotonic() if now is None else float(now)
        values = self.values()
        if values == self._flown:
            self._pending = None
            return False
        if values != self._pending:
            self._pending, self._changed_at = values, now
            return False
        if now - self._changed_at < self.settle:
            return False
        self._pending = None
        candidate = copy.deepcopy(self.scenario)
        for s in self.sliders:  # only the sliders that moved (a clamped slider keeps its field)
            if values[s.name] != self._flown[s.name]:
                _set(candidate, s, values[s.name])
        try:
            validate_scenario(candidate)
        except ScenarioError as e:
            self.last_error = str(e)
            self.report(f"[tcbf-drake live] not flown: {e}")
            for name, value in self._flown.items():  # the sliders back on the flown values
                self.meshcat.SetSliderValue(name, value)
            return False
        self._fly_filtered(candidate)
        self._flown = values
        return True

    def serve(self, period: float = 0.1) -> None:
        """Poll every ``period`` s until Ctrl-C (``KeyboardInterrupt`` ends it cleanly)."""
        with contextlib.suppress(KeyboardInterrupt):
            while True:
                self.poll()
                time.sleep(period)

    # -- internals ------------------------------------------------------------------------------
    def _fly_filtered(self, scenario: Scenario) -> None:
        from tcbf_drake import viz
        from tcbf_drake.simulate import fly

        self.meshcat.DeleteRecording()
        filtered, nav = fly(
            scenario,
            use_filter=True,
            controller=self.controller,
            plan=self.plan,
            duration=self.duration,
            meshcat=self.meshcat,
            record=True,
        )
        self.scenario, self.nav = scenario, nav
        self.runs = {"nominal": self.runs["nominal"], "filtered": filtered}
        title = f"tcbf-drake live: {scenario.name} ({scenario.filter.formulation} formulation)"
        self.html = viz.publish_replay(self.meshcat, scenario, nav, self.runs, title)
        self.flights += 1
        self.last_error = None
        m = filtered.metrics
        g, f = scenario.gains, scenario.filter
        self.report(
            f"[tcbf-drake live] flight {self.flights}: {f.formulation}, k_b1={g.k_b1:g}, "
            f"k_b2={g.k_b2:g}, margin={f.margin:g} m, mu={f.mu:g} -> collided={m.collided}, "
            f"min true clearance {m.min_clearance_true:.3f} m, "
            f"max intervention {m.max_intervention:.3g}"
        )
