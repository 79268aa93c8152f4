"""The formulation registry (:mod:`tcbf_drake.safety.registry`): a toy formulation defined only
here flies through the public registry (scenario validation, the builder, the filter, the
metrics) without touching the package; names and factories are checked with typed errors."""

import numpy as np
import pytest

from tcbf_drake import factories
from tcbf_drake.quadrotor.plant import rotor_polytope
from tcbf_drake.safety import registry
from tcbf_drake.safety.protocol import Formulation, FormulationDefaults
from tcbf_drake.safety.registry import (
    BUILTIN_FORMULATIONS,
    formulation_factory,
    formulation_names,
    register_formulation,
)
from tcbf_drake.scenario import ScenarioError, load_scenario, validate_scenario
from tcbf_drake.simulate import fly

#: [m] the toy's lowest height of the vehicle's centre.
Z_MIN = 1.0


class HeightGuard(FormulationDefaults):
    """A toy formulation (the protocol's required members; its abilities are the defaults'):
    one row on ``u2 = (f, M)`` that keeps ``z ≥ Z_MIN`` (the exponential
    CBF ``ψ1 = ż + k1 (z − Z_MIN)`` of relative degree 2: ``(R₃₃/m) f ≥ g − (k1 + k2) ż −
    k1 k2 (z − Z_MIN)``), over the rotor box; the QP's solution is applied as it is."""

    name = "height_guard"
    num_x2, num_u2, num_decision, num_rows = 18, 4, 4, 1
    nominal_input_size = 0  # no a_nom port

    def __init__(self, params, k1=1.5, k2=3.0):
        self._m, self._g, self._k1, self._k2 = params.mass, params.gravity, k1, k2
        self.G, self.h, self.vertices = rotor_polytope(params, 0.0)

    def rows(self, x2):
        h, hd = x2[2] - Z_MIN, x2[5]
        A = np.array([[x2[14] / self._m, 0.0, 0.0, 0.0]])
        b = np.array([self._g - (self._k1 + self._k2) * hd - self._k1 * self._k2 * h])
        return A, b, np.array([hd + self._k1 * h])

    def nominal(self, x2, u_nom, a_nom=None):
        return u_nom

    def realise(self, x2, u_nom, w_nom, w):
        return w, 0.0

    def error_of(self, x2, u2, w):
        return 0.0


DESCEND = """
name: descend
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 2.5]
goal: [5.0, 5.0, 0.5]
obstacles: []
duration: 6.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
filter: {formulation: height_guard}
"""


@pytest.fixture
def toy():
    """``height_guard`` registered for the test, and removed after it."""
    register_formulation("height_guard", lambda scenario, params, transfer: HeightGuard(params))
    yield
    del registry._FACTORIES["height_guard"]


def test_a_toy_formulation_flies_through_the_registry(toy, tmp_path):
    assert "height_guard" in formulation_names()
    path = tmp_path / "descend.yaml"
    path.write_text(DESCEND)
    scenario = load_scenario(path)  # validated: the registered name is accepted
    assert scenario.filter.formulation == "height_guard"
    result, nav = fly(scenario, controller="lqr")
    z = result.logs["state"][2]
    assert z.min() >= Z_MIN - 1e-3  # the toy's row held (the goal is 0.5 m below it)
    assert z[-1] < Z_MIN + 0.05  # and the vehicle went down to it
    assert result.metrics.qp_failures == 0 and result.metrics.intervention_fraction > 0
    # without the toy's row the same flight goes below Z_MIN
    plain, _ = fly(scenario, controller="lqr", use_filter=False)
    assert plain.logs["state"][2].min() < Z_MIN - 0.2


def test_an_unregistered_name_is_refused_where_it_is_read(tmp_path):
    path = tmp_path / "descend.yaml"
    path.write_text(DESCEND)
    with pytest.raises(ScenarioError, match=r"unknown formulation 'height_guard'; valid names"):
        load_scenario(path)
    with pytest.raises(ValueError, match=r"unknown formulation 'nope'; valid names are \["):
        formulation_factory("nope")


def test_registration_errors_are_typed():
    with pytest.raises(ValueError, match="lower-case letters"):
        register_formulation("Bad Name", lambda *a: None)
    with pytest.raises(TypeError, match="factory must be callable"):
        register_formulation("fine_name", 3)
    with pytest.raises(ValueError, match="'braking' is already registered"):
        register_formulation("braking", lambda *a: None)
    assert "fine_name" not in formulation_names()


def test_the_shipped_formulations_are_registered_by_the_factories():
    assert formulation_names()[:4] == BUILTIN_FORMULATIONS
    scenario = load_scenario("head_on")
    params = scenario.vehicle_params()
    transfer = factories.make_transfer(scenario, params)
    for name in BUILTIN_FORMULATIONS:
        scenario.filter.formulation = name
        validate_scenario(scenario)
        assert factories.make_formulation(scenario, params, transfer).name == name


def test_the_protocol_is_checked_when_the_filter_is_built():
    """Every formulation has the protocol's members; one that lacks some is a TypeError that
    names them, not an AttributeError in the middle of a flight."""
    from tcbf_drake.safety.filter import TcbfFilter

    params = load_scenario("head_on").vehicle_params()
    guard = HeightGuard(params)
    assert isinstance(guard, Formulation) and TcbfFilter(guard).formulation is guard

    class Bare:  # the required members only, no defaults
        name, num_x2, num_u2, num_decision, num_rows, nominal_input_size = "bare", 18, 4, 4, 1, 0
        G = h = vertices = None
        rows, nominal, realise, error_of = (HeightGuard.rows, HeightGuard.nominal,
                                            HeightGuard.realise, HeightGuard.error_of)  # fmt: skip

    with pytest.raises(TypeError, match=r"lacks \['transfer', 'time_varying'.*FormulationDefaults"):
        TcbfFilter(Bare())
    scenario = load_scenario("head_on")
    for name in BUILTIN_FORMULATIONS:
        scenario.filter.formulation = name
        transfer = factories.make_transfer(scenario, params)
        form = factories.make_formulation(scenario, params, transfer)
        assert isinstance(form, Formulation), name
