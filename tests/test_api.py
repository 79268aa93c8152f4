"""The composable Python API: README's snippet runs as written; the navigation diagram's
exported ports work from a user's builder; controller instances, factories and broken
contracts; typed metrics and logs."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from tcbf_drake.builder import EXPORTED_OUTPUTS, MakeNavigationDiagram, plan_nominal
from tcbf_drake.metrics import FlightLogs, FlightMetrics
from tcbf_drake.nominal.se3 import SE3Controller
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.scenario import load_scenario
from tcbf_drake.simulate import fly, simulate

README = Path(__file__).resolve().parents[1] / "README.md"
PYTHON_GUIDE = Path(__file__).resolve().parents[1] / "docs" / "python.md"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("head_on")


@pytest.fixture(scope="module")
def plan(scenario):
    return plan_nominal(scenario)


def readme_snippet(path: Path = README) -> str:
    text = path.read_text()
    m = re.search(r"<!-- python-snippet -->\s*```python\n(.*?)```", text, flags=re.S)
    assert m, f"{path.name} lost its <!-- python-snippet --> block"
    return m.group(1)


def test_the_python_guide_shows_the_snippet_readme_runs():
    """docs/python.md shows the same first example as README (the one run below)."""
    assert readme_snippet(PYTHON_GUIDE) == readme_snippet(README)


@pytest.mark.slow
def test_readme_snippet_runs_as_written(capsys):
    namespace = {}
    exec(compile(readme_snippet(), "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert re.search(r"collided=(True|False), min clearance -?\d+\.\d{3} m", out), out
    m = namespace["result"].metrics
    assert isinstance(m, FlightMetrics) and m.sim_time == pytest.approx(6.0)
    assert namespace["diagram"].HasSubsystemNamed("wind")


@pytest.mark.slow
def test_the_disturbance_port_moves_the_vehicle(scenario, plan):
    """A constant +y force through the exported port: the vehicle drifts to +y (the controller
    corrects it, but not at once), compared with the same flight without wind."""
    ys = {}
    for force in (0.0, 0.8):
        builder = DiagramBuilder()
        nav = MakeNavigationDiagram(scenario, builder=builder, plan=plan)
        wind = builder.AddSystem(ConstantVectorSource([0.0, force, 0.0, 0.0, 0.0, 0.0]))
        builder.Connect(wind.get_output_port(), nav.disturbance_input)
        result = simulate(nav, 2.0, diagram=builder.Build())
        ys[force] = result.logs["state"][1] - scenario.start[1]
    assert np.max(np.abs(ys[0.0])) < 1e-6
    assert np.max(ys[0.8]) > 1e-3


@pytest.mark.slow
def test_exported_outputs_match_the_logs(scenario, plan):
    from pydrake.systems.primitives import LogVectorOutput

    builder = DiagramBuilder()
    nav = MakeNavigationDiagram(scenario, builder=builder, plan=plan)
    for name in EXPORTED_OUTPUTS:
        assert nav.output(name) is not None, name
    sink = LogVectorOutput(nav.output("u_applied"), builder, 1.0 / scenario.filter.rate)
    status = LogVectorOutput(nav.output("filter_status"), builder, 1.0 / scenario.filter.rate)
    diagram = builder.Build()
    result = simulate(nav, 1.0, diagram=diagram)
    # simulate() made its own context; compare the user's sink on a second run of the same root
    from tcbf_drake.simconfig import FLIGHT_SIMULATOR_CONFIG, make_simulator

    sim = make_simulator(diagram, FLIGHT_SIMULATOR_CONFIG)
    ctx = sim.get_mutable_context()
    nav.plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(nav.initial_state())
    sim.AdvanceTo(1.0)
    # the same signals (to rounding: BLAS threads differ between the two runs)
    np.testing.assert_allclose(sink.FindLog(ctx).data(), result.logs["u_applied"], atol=1e-9)
    np.testing.assert_array_equal(status.FindLog(ctx).data(), result.logs["status"])
    with pytest.raises(KeyError, match="no output port 'wind'"):
        nav.output("wind")


def test_simulate_needs_the_root_when_added_into_a_builder(scenario, plan):
    builder = DiagramBuilder()
    nav = MakeNavigationDiagram(scenario, builder=builder, plan=plan)
    with pytest.raises(ValueError, match="pass the built diagram"):
        simulate(nav, 1.0)
    with pytest.raises(ValueError, match="duration must be a finite number > 0"):
        simulate(nav, float("nan"), diagram=builder.Build())


def test_controller_instance_is_used_once_and_a_factory_any_number_of_times(scenario, plan):
    params = scenario.vehicle_params()
    ctrl = SE3Controller(params, scenario.gains.se3())
    nav = MakeNavigationDiagram(scenario, controller=ctrl, plan=plan)
    assert nav.controller is ctrl
    with pytest.raises(TypeError, match="already part of a navigation diagram.*factory"):
        MakeNavigationDiagram(scenario, controller=ctrl, plan=plan)
    made = []

    def factory(p, s):
        made.append(SE3Controller(p, s.gains.se3()))
        return made[-1]

    a = MakeNavigationDiagram(scenario, controller=factory, plan=plan)
    b = MakeNavigationDiagram(scenario, controller=factory, plan=plan)
    assert a.controller is made[0] and b.controller is made[1] and made[0] is not made[1]
    with pytest.raises(TypeError, match="must return a Drake system, got int"):
        MakeNavigationDiagram(scenario, controller=lambda p, s: 3, plan=plan)
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        MakeNavigationDiagram(scenario, controller="pid", plan=plan)


def test_a_controller_class_is_refused_at_build_time(scenario, plan):
    """Passing the class instead of an instance used to build and crash mid-simulation
    (``'float' * 'Scenario'``): refused with a message that says what to pass (issue 27)."""
    with pytest.raises(TypeError, match=r"got the class SE3Controller.*instance SE3Controller"):
        MakeNavigationDiagram(scenario, controller=SE3Controller, plan=plan)


class WrongSize(LeafSystem):
    """A controller whose u_nom has 3 entries instead of 4."""

    def __init__(self, n_out=3, n_state=18):
        super().__init__()
        self.set_name("my_controller")
        self._x = self.DeclareVectorInputPort("state", n_state)
        self._r = self.DeclareVectorInputPort("reference", 17)
        self._u = self.DeclareVectorOutputPort("u_nom", n_out, lambda c, o: o.SetZero())

    def get_state_input_port(self):
        return self._x

    def get_reference_input_port(self):
        return self._r

    def get_u_nom_output_port(self):
        return self._u


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_out": 3}, r"'my_controller': output port 'u_nom' must have size 4 .*got 3"),
        ({"n_state": 12}, r"'my_controller': input port 'state' must have size 18, got 12"),
    ],
)
def test_a_broken_controller_contract_names_the_system_and_port(scenario, plan, kwargs, message):
    with pytest.raises(TypeError, match=message):
        MakeNavigationDiagram(scenario, controller=WrongSize(**kwargs), plan=plan)


def test_flight_metrics_are_typed_and_strict_json():
    names = FlightMetrics.names()
    values = {n: (False if n in ("collided", "reached_goal") else 1.0) for n in names}
    values.update({"safe": True, "unsafe_reason": ""})
    values.update(
        {
            "out_of_bounds": False,
            "below_ground": False,
            "filtered": True,
            "qp_failures": 0,
            "slack_ticks": 0,
            "active_rows_max": 0,
            "min_clearance_true": math.inf,
            "min_b2": math.nan,
        }
    )
    m = FlightMetrics(**values)
    with pytest.raises(AttributeError):
        m.collided = True  # frozen
    record, notes = m.to_json()
    assert record["min_clearance_true"] is None and record["min_b2"] is None
    assert notes == [
        "min_clearance_true was inf (written as null)",
        "min_b2 was nan (written as null)",
    ]
    assert list(record) == list(names)
    for name in names:  # every field is documented with its unit or meaning
        assert f"{name}:" in FlightMetrics.__doc__, name


@pytest.mark.slow
def test_fly_returns_typed_logs_with_units(scenario, plan):
    result, nav = fly(scenario, plan=plan, duration=1.0)
    logs = result.logs
    assert isinstance(logs, FlightLogs) and logs.filtered
    assert logs["state"].shape[0] == qs.NUM_STATES
    assert logs["state_t"] is logs.t("state")
    assert "status" in logs and "nonsense" not in logs
    assert "state" in logs.keys() and list(logs) == logs.keys() and len(logs) == len(logs.keys())
    assert dict(logs.items())["state"] is logs["state"]
    units = logs.units()
    assert units["u_applied"] == "N, N m" and units["state"].startswith("m")


def test_fly_returns_one_typed_flight_that_also_unpacks(scenario, plan):
    from tcbf_drake.simulate import Flight, FlightResult

    flight = fly(scenario, plan=plan, duration=0.3)
    assert isinstance(flight, Flight) and isinstance(flight.result, FlightResult)
    assert flight.metrics is flight.result.metrics and flight.logs is flight.result.logs
    assert flight.complete and flight.label == "filtered"
    assert flight.nav.filter is not None
    result, nav = flight  # the pair, as before
    assert result is flight.result and nav is flight.nav
    assert flight.metrics.sim_time == pytest.approx(0.3)


def test_the_summary_table_has_units_and_the_safety_rows():
    """Issue 27: the summary says the unit of every number, and shows ``safe``,
    ``out_of_bounds``, ``slack_ticks`` and ``reached_goal``."""
    from tcbf_drake.metrics import SUMMARY_UNITS, summary_table

    m = FlightMetrics(**{k: 0.0 for k in FlightMetrics.names()})
    lines = summary_table({"filtered": m}).splitlines()
    assert lines[0].split()[:2] == ["metric", "unit"]
    rows = {line.split()[0]: line for line in lines[1:]}
    for name in ("safe", "out_of_bounds", "slack_ticks", "reached_goal"):
        assert name in rows
    for name, unit in SUMMARY_UNITS.items():
        assert rows[name].split()[1] == unit, name
    assert rows["min_clearance_true"].split()[1] == "m"


def test_the_notes_say_when_a_certified_quantity_goes_negative():
    """Issue 27: a filtered flight that left its certified set, or whose ``min_b2`` is the
    paper's barrier that the formulation does not keep, is not printed without a word."""
    from tcbf_drake.metrics import flight_notes

    base = {k: 0.0 for k in FlightMetrics.names()}
    base.update(safe=True, unsafe_reason="", min_kept_barrier=0.02, min_b2=0.5,
                min_clearance_inflated=0.03)  # fmt: skip
    assert flight_notes(FlightMetrics(**base), "braking") == []
    kept = flight_notes(FlightMetrics(**{**base, "min_kept_barrier": -0.04}), "braking")
    assert len(kept) == 1 and "went negative" in kept[0] and "-0.04" in kept[0]
    b2 = flight_notes(FlightMetrics(**{**base, "min_b2": -0.63}), "braking")
    assert len(b2) == 1 and "does not keep" in b2[0]
    assert flight_notes(FlightMetrics(**{**base, "min_b2": -0.63}), "paper") == []  # it keeps b2
    margin = flight_notes(FlightMetrics(**{**base, "min_clearance_inflated": -0.01}), "braking")
    assert len(margin) == 1 and "0.010 m" in margin[0]
    unsafe = flight_notes(FlightMetrics(**{**base, "safe": False, "unsafe_reason": "ground"}), "x")
    assert unsafe == ["UNSAFE: the filtered flight was not safe (ground)"]
    nan = flight_notes(FlightMetrics(**{**base, "min_kept_barrier": float("nan")}), "braking")
    assert nan == []  # no filter: nothing kept, nothing to say
