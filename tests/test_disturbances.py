"""Disturbances and faults as inputs (``tcbf_drake.disturbances``, the ``disturbances:``
scenario section, ``--disturbance``): each system against a closed form or its statistics,
the builder's wiring, the certificate's bound and the monitor's flag."""

import copy
import json
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from tcbf_drake.builder import MakeNavigationDiagram
from tcbf_drake.cli import main
from tcbf_drake.disturbances import (
    TAU,
    DisturbanceMonitor,
    RotorEfficiency,
    SensorNoise,
    WindDrag,
    WrenchSum,
    noise_allowance,
)
from tcbf_drake.factories import make_formulation, make_transfer
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.state import QuadrotorState
from tcbf_drake.scenario import ScenarioError, load_scenario, set_param, validate_scenario
from tcbf_drake.simulate import fly


@pytest.fixture(scope="module")
def base():
    return load_scenario("head_on")


def hover_state(v=(0.0, 0.0, 0.0)):
    x = QuadrotorState.hover([1.0, 2.0, 3.0], yaw=0.3).copy()
    x[qs.V] = v
    return x


def test_wind_drag_is_quadratic_in_the_airspeed():
    wind = WindDrag(0.04, mean=[3.0, -1.0, 0.5])
    ctx = wind.CreateDefaultContext()
    v = np.array([1.0, 0.5, -0.2])
    wind.get_input_port(0).FixValue(ctx, hover_state(v))
    rel = np.array([3.0, -1.0, 0.5]) - v
    expected = 0.04 * np.linalg.norm(rel) * rel
    np.testing.assert_allclose(wind.GetOutputPort("wrench").Eval(ctx), [*expected, 0, 0, 0])


def gust_samples(seed, sigma=2.0, length=1.0, airspeed=10.0, period=0.01, T=400.0):
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(hover_state()))
    wind = b.AddSystem(WindDrag(0.0, [0, 0, 0], sigma, length, airspeed, period, seed=seed))
    b.Connect(src.get_output_port(), wind.get_input_port(0))
    log = LogVectorOutput(wind.GetOutputPort("wind"), b, period)
    sim = Simulator(b.Build())
    sim.AdvanceTo(T)
    return log.FindLog(sim.get_context()).data()


def test_gust_has_the_dryden_variance_and_correlation_time():
    sigma, length, airspeed, period = 2.0, 1.0, 10.0, 0.01
    g = gust_samples(3, sigma, length, airspeed, period)
    std = g.std(axis=1)
    np.testing.assert_allclose(std, sigma, rtol=0.06)
    lag1 = [np.corrcoef(row[:-1], row[1:])[0, 1] for row in g]
    np.testing.assert_allclose(lag1, math.exp(-airspeed / length * period), atol=0.01)
    np.testing.assert_array_equal(gust_samples(3, T=5.0), gust_samples(3, T=5.0))  # seeded
    assert not np.array_equal(gust_samples(3, T=5.0), gust_samples(4, T=5.0))


def test_rotor_efficiency_scales_one_rotor_from_its_onset():
    fault = RotorEfficiency(rotor=2, factor=0.6, onset=1.0)
    ctx = fault.CreateDefaultContext()
    w2 = np.array([1.0, 2.0, 3.0, 4.0])
    fault.get_input_port(0).FixValue(ctx, w2)
    np.testing.assert_array_equal(fault.get_output_port(0).Eval(ctx), w2)
    ctx.SetTime(1.0)
    np.testing.assert_array_equal(fault.get_output_port(0).Eval(ctx), [1.0, 1.2, 3.0, 4.0])


def test_sensor_noise_statistics_and_a_rotation_stays_a_rotation():
    b = DiagramBuilder()
    x = hover_state([0.5, 0.0, 0.0])
    src = b.AddSystem(ConstantVectorSource(x))
    noise = b.AddSystem(SensorNoise(0.01, 0.05, 1.0, 0.1, period=0.002, seed=1))
    b.Connect(src.get_output_port(), noise.get_input_port(0))
    log = LogVectorOutput(noise.GetOutputPort("measured_state"), b, 0.002)
    sim = Simulator(b.Build())
    sim.AdvanceTo(8.0)
    X = log.FindLog(sim.get_context()).data()[:, 1:]
    np.testing.assert_allclose((X[qs.P].T - x[qs.P]).std(axis=0), 0.01, rtol=0.08)
    np.testing.assert_allclose((X[qs.V].T - x[qs.V]).std(axis=0), 0.05, rtol=0.08)
    np.testing.assert_allclose((X[qs.W].T - x[qs.W]).std(axis=0), 0.1, rtol=0.08)
    R0 = x[qs.R].reshape(3, 3)
    angles = []
    for col in X.T:
        R = col[qs.R].reshape(3, 3)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        angles.append(math.degrees(math.acos(np.clip((np.trace(R0.T @ R) - 1) / 2, -1, 1))))
    # the angle of a rotation with 3 i.i.d. N(0, σ²) axis components: RMS σ√3
    assert np.sqrt(np.mean(np.square(angles))) == pytest.approx(math.sqrt(3), rel=0.08)


def test_wrench_sum_adds_its_inputs_and_an_optional_external_one():
    s = WrenchSum(2)
    ctx = s.CreateDefaultContext()
    s.get_input_port(0).FixValue(ctx, np.arange(6.0))
    s.get_input_port(1).FixValue(ctx, np.ones(6))
    np.testing.assert_array_equal(s.GetOutputPort("wrench").Eval(ctx), np.arange(6.0) + 1)
    s.get_external_input_port().FixValue(ctx, np.full(6, 2.0))
    np.testing.assert_array_equal(s.GetOutputPort("wrench").Eval(ctx), np.arange(6.0) + 3)


@pytest.mark.parametrize(
    "formulation, force, bound",
    [
        # 1 N on 0.5 kg: d = 2 m/s²; told bound 2 (+ floor 0.5 > 2)
        ("acceleration", 1.0, 2.0),
        # the default; its rows must stay feasible on their own (a_brake + ε + bound inside the
        # thrust-vector set's ball, 4.91 m/s² here), so a smaller force: 0.4 N, d = 0.8 m/s²,
        # told bound 0.6 (+ floor 0.5 > 0.8)
        ("braking", 0.4, 0.6),
    ],
)
def test_monitor_estimates_a_constant_force_and_flags_it(base, formulation, force, bound):
    """``force`` N along +y on 0.5 kg: d = force/m (closed form); flagged above the floor of 0.5,
    not once the certificate is told the bound."""
    sc = copy.deepcopy(base)
    sc.filter.formulation = formulation
    sc.disturbances.external_force = [0.0, force, 0.0]
    result, nav = fly(validate_scenario(sc), duration=2.0)
    assert nav.formulation.name == formulation
    d = result.logs["disturbance_estimate"]
    mass = nav.params.mass
    assert force / mass > sc.disturbances.monitor_floor  # flagged without a bound
    np.testing.assert_allclose(d[:, -1], [0.0, force / mass, 0.0], atol=2e-3)
    assert result.metrics.max_disturbance_estimate == pytest.approx(force / mass, abs=5e-3)
    assert result.metrics.certificate_violated_ticks > 0.9 * 2.0 * sc.filter.rate
    # told about it (bound + floor > d): no flag, and the rows are tightened by it
    sc.disturbances.bound = bound
    assert bound + sc.disturbances.monitor_floor > force / mass
    result, nav = fly(validate_scenario(sc), duration=2.0)
    assert result.metrics.certificate_violated_ticks == 0
    eps = sc.filter.epsilon if formulation == "acceleration" else sc.filter.braking.epsilon
    assert nav.formulation.epsilon == pytest.approx(eps + bound)


def test_no_disturbances_build_the_diagram_of_before(base):
    nav = MakeNavigationDiagram(base)
    names = {s.get_name() for s in nav.diagram.GetSystems()}
    assert not names & {"wind", "sensor_noise", "rotor_fault", "control_delay", "wrench_sum"}
    assert "disturbance_monitor" not in names
    assert not base.disturbances.active()


def test_every_fault_is_wired_and_the_metrics_use_the_true_state(base):
    sc = copy.deepcopy(base)
    d = sc.disturbances
    d.wind.mean, d.wind.gust_sigma = [0.0, 2.0, 0.0], 1.0
    d.external_torque = [0.0, 0.0, 0.01]
    d.rotor_efficiency.factor, d.rotor_efficiency.onset = 0.9, 0.5
    d.sensor_noise.position = 0.02
    d.delay_ticks = 3
    nav = MakeNavigationDiagram(validate_scenario(sc))
    names = {s.get_name() for s in nav.diagram.GetSystems()}
    assert {"wind", "external_wrench", "wrench_sum", "rotor_fault", "sensor_noise"} <= names
    assert {"control_delay", "disturbance_monitor"} <= names
    result, _ = fly(sc, duration=1.5)
    p = result.logs["state"][qs.P]
    # the logged (true) position is smooth; 2 cm of measurement noise would not be
    assert np.max(np.abs(np.diff(p, n=2, axis=1))) < 1e-4
    assert result.logs["wind"].shape[0] == 3


def test_disturbance_section_validation(base):
    cases = {
        ("wind", "gust_sigma", -1.0): "disturbances.wind.gust_sigma",
        ("rotor_efficiency", "rotor", 5): "disturbances.rotor_efficiency.rotor",
        ("rotor_efficiency", "factor", 1.5): "disturbances.rotor_efficiency.factor",
        ("sensor_noise", "velocity", math.nan): "disturbances.sensor_noise.velocity",
        (None, "delay_ticks", 101): "disturbances.delay_ticks",
        (None, "external_force", (0.0, 1e4, 0.0)): "disturbances.external_force",
        (None, "bound", math.inf): "disturbances.bound",
    }
    for (section, key, value), field in cases.items():
        sc = copy.deepcopy(base)
        obj = sc.disturbances if section is None else getattr(sc.disturbances, section)
        setattr(obj, key, list(value) if isinstance(value, tuple) else value)
        with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
            validate_scenario(sc)
    sc = copy.deepcopy(base)
    sc.disturbances.bound, sc.filter.formulation = 1.0, "paper"
    with pytest.raises(ScenarioError, match="only the acceleration and braking formulations"):
        validate_scenario(sc)
    # braking (the default): a_brake + ε + bound must fit the thrust-vector set's ball
    sc = copy.deepcopy(base)
    assert sc.filter.formulation == "braking"
    sc.disturbances.bound = 3.0
    with pytest.raises(ScenarioError, match=r"a_brake \+ epsilon \+ disturbances\.bound"):
        validate_scenario(sc)


def test_set_param_parses_lists_for_the_cli_and_the_campaign(base):
    sc = copy.deepcopy(base)
    set_param(sc, "disturbances.external_force", "0,1.5,0")
    set_param(sc, "disturbances.wind.mean", "1:2:3")
    set_param(sc, "disturbances.wind.gust_sigma", "4")
    assert sc.disturbances.external_force == [0.0, 1.5, 0.0]
    assert sc.disturbances.wind.mean == [1.0, 2.0, 3.0]
    assert sc.disturbances.wind.gust_sigma == 4.0
    with pytest.raises(ScenarioError, match="cannot parse"):
        set_param(sc, "disturbances.external_force", "1,2")


def test_cli_disturbance_option(tmp_path, capsys):
    out = tmp_path / "o"
    args = ["fly", "--scenario", "head_on", "--duration", "1", "--out", str(out)]
    # 0.5 N on 0.5 kg: d = 1 m/s², below bound + floor = 0.8 + 0.5 (a bound the default braking
    # formulation takes: a_brake + ε + bound inside its thrust-vector set's ball)
    extra = ["--disturbance", "external_force=0,0.5,0", "--disturbance", "bound=0.8"]
    assert main([*args, *extra]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert "external_force: [0.0, 0.5, 0.0]" in doc["provenance"]["scenario_yaml"]
    assert doc["filtered"]["max_disturbance_estimate"] == pytest.approx(1.0, abs=0.05)
    assert doc["filtered"]["certificate_violated_ticks"] == 0
    capsys.readouterr()
    assert main([*args, "--overwrite", "--disturbance", "wind.bogus=1"]) == 2
    assert "unknown field 'bogus'" in capsys.readouterr().err
    assert main([*args, "--overwrite", "--disturbance", "nokey"]) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err


@pytest.mark.parametrize("formulation", ["braking", "acceleration"])
def test_make_formulation_tightens_by_the_bound(base, formulation):
    sc = copy.deepcopy(base)
    sc.filter.formulation = formulation
    sc.disturbances.bound = 0.7
    params = sc.vehicle_params()
    form = make_formulation(sc, params, make_transfer(sc, params))
    assert form.name == formulation
    # each formulation's own ε (they differ here, so the check tells them apart)
    eps = {"braking": sc.filter.braking.epsilon, "acceleration": sc.filter.epsilon}
    assert eps["braking"] != eps["acceleration"]
    assert form.epsilon == pytest.approx(eps[formulation] + 0.7)


def test_monitor_is_quiet_without_disturbance():
    """Hover with the exact hover thrust: d̂ stays 0 and nothing is flagged."""
    from tcbf_drake.quadrotor.plant import QuadrotorPlant

    sc = load_scenario("head_on")
    params = sc.vehicle_params()
    b = DiagramBuilder()
    plant = b.AddSystem(QuadrotorPlant(params))
    w2 = b.AddSystem(ConstantVectorSource(np.full(4, params.hover_omega2)))
    mon = b.AddSystem(DisturbanceMonitor(params.mass, params.gravity, params.k_f, 0.01, 0.002))
    b.Connect(w2.get_output_port(), plant.get_rotor_speeds_squared_input_port())
    b.Connect(plant.get_state_output_port(), mon.get_input_port(0))
    b.Connect(w2.get_output_port(), mon.get_input_port(1))
    est = LogVectorOutput(mon.GetOutputPort("disturbance_estimate"), b, 0.002)
    sim = Simulator(b.Build())
    plant.GetMyMutableContextFromRoot(sim.get_mutable_context()).SetContinuousState(hover_state())
    sim.AdvanceTo(1.0)
    assert np.max(np.abs(est.FindLog(sim.get_context()).data())) < 1e-9


def test_noise_allowance_is_five_sigma_of_the_estimate_under_velocity_noise():
    """The monitor on a hovering vehicle seen through velocity noise σ_v: the estimate's
    standard deviation per axis is the closed form (a/T)√(2/(2 − a)) σ_v."""
    sc = load_scenario("head_on")
    params = sc.vehicle_params()
    T, sigma_v = 0.002, 0.05
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(hover_state()))
    noise = b.AddSystem(SensorNoise(0.0, sigma_v, 0.0, 0.0, period=T, seed=2))
    w2 = b.AddSystem(ConstantVectorSource(np.full(4, params.hover_omega2)))
    mon = b.AddSystem(DisturbanceMonitor(params.mass, params.gravity, params.k_f, 0.0, T))
    b.Connect(src.get_output_port(), noise.get_input_port(0))
    b.Connect(noise.GetOutputPort("measured_state"), mon.get_input_port(0))
    b.Connect(w2.get_output_port(), mon.get_input_port(1))
    log = LogVectorOutput(mon.GetOutputPort("disturbance_estimate"), b, T)
    sim = Simulator(b.Build())
    sim.AdvanceTo(40.0)
    d = log.FindLog(sim.get_context()).data()[:, 500:]
    a = 1.0 - math.exp(-T / TAU)
    expected = (a / T) * math.sqrt(2.0 / (2.0 - a)) * sigma_v
    np.testing.assert_allclose(d.std(axis=1), expected, rtol=0.1)
    assert noise_allowance(sigma_v, T) == pytest.approx(5 * math.sqrt(3) * expected)
