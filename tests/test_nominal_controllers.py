"""The nominal-controller contract (``tcbf_drake.nominal.reference``) for every registered
controller of ``tcbf_drake.builder.CONTROLLERS``: ports, hover equilibrium, sane units and
signs of ``u_nom``, and rejection of systems that miss a port."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from tcbf_drake.builder import CONTROLLERS
from tcbf_drake.nominal.reference import check_controller_contract, hover_reference
from tcbf_drake.quadrotor import QuadrotorState, load_vehicle
from tcbf_drake.scenario import load_scenario

P0 = np.array([1.0, 2.0, 3.0])


@pytest.fixture(scope="module")
def params():
    return load_vehicle()


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("forest_demo")


@pytest.fixture(scope="module", params=sorted(CONTROLLERS))
def controller(request, params, scenario):
    return request.param, CONTROLLERS[request.param](params, scenario)


def u_nom(ctrl, x, r):
    ctx = ctrl.CreateDefaultContext()
    ctrl.get_state_input_port().FixValue(ctx, x)
    ctrl.get_reference_input_port().FixValue(ctx, r)
    return ctrl.get_u_nom_output_port().Eval(ctx).copy()


def test_registry_is_not_empty():
    assert {"se3", "lqr"} <= set(CONTROLLERS)


def test_contract_and_port_sizes(controller):
    _, ctrl = controller
    check_controller_contract(ctrl)
    assert ctrl.get_state_input_port().size() == 18
    assert ctrl.get_state_input_port().get_name() == "state"
    assert ctrl.get_reference_input_port().size() == 17
    assert ctrl.get_reference_input_port().get_name() == "reference"
    assert ctrl.get_u_nom_output_port().size() == 4
    assert ctrl.get_u_nom_output_port().get_name() == "u_nom"


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, np.pi])
def test_hover_gives_weight_and_no_moment(controller, params, yaw):
    _, ctrl = controller
    mg = params.mass * params.gravity
    u = u_nom(ctrl, QuadrotorState.hover(P0, yaw), hover_reference(P0, yaw))
    np.testing.assert_allclose(u, [mg, 0.0, 0.0, 0.0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5])
@pytest.mark.parametrize(
    "offset",
    [[0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [-0.03, 0.04, 0.0]],
    ids=["x", "y", "xy"],
)
def test_horizontal_error_tilts_towards_reference(controller, params, offset, yaw):
    """5 cm off the reference: f stays m g [N] (to first order), the moment [N m] is small
    (well below the rotors' k_f l ω²_max) and accelerates the body z axis towards the
    reference: d²(R e3)/dt² = R (α × e3), α = J⁻¹ M."""
    _, ctrl = controller
    mg = params.mass * params.gravity
    x = QuadrotorState.hover(P0 + np.array(offset), yaw)
    u = u_nom(ctrl, x, hover_reference(P0, yaw))
    assert u[0] == pytest.approx(mg, rel=1e-3)
    max_moment = params.k_f * params.arm_length * params.omega2_max
    assert 1e-4 < np.linalg.norm(u[1:3]) < 0.25 * max_moment
    alpha = np.linalg.solve(params.J, u[1:])
    R = x[6:15].reshape(3, 3)
    tilt = R @ np.cross(alpha, [0.0, 0.0, 1.0])
    want = -np.array(offset) / np.linalg.norm(offset)
    assert tilt @ want / np.linalg.norm(tilt) > 0.99


@pytest.mark.parametrize("dz", [-0.05, 0.05])
def test_vertical_error_changes_thrust_only(controller, params, dz):
    _, ctrl = controller
    mg = params.mass * params.gravity
    u = u_nom(ctrl, QuadrotorState.hover(P0 + [0.0, 0.0, dz]), hover_reference(P0))
    # below the reference -> more thrust; a few percent of m g for 5 cm
    assert np.sign(mg - u[0]) == np.sign(dz)
    assert 0.005 * mg < abs(u[0] - mg) < 0.2 * mg
    np.testing.assert_allclose(u[1:], 0.0, atol=1e-9)


def test_feedforward_acceleration_raises_thrust(controller, params):
    """Reference accelerating upwards at 1 m/s² from hover: f ≈ m (g + 1) [N]."""
    _, ctrl = controller
    r = hover_reference(P0)
    r[8] = 1.0
    u = u_nom(ctrl, QuadrotorState.hover(P0), r)
    assert u[0] == pytest.approx(params.mass * (params.gravity + 1.0), rel=1e-6)


# -- systems that break the contract ------------------------------------------------------


class _Partial(LeafSystem):
    def __init__(self, inputs, outputs, accessors=True):
        super().__init__()
        self._ports = {}
        for name, size in inputs.items():
            self._ports[name] = self.DeclareVectorInputPort(name, size)
        for name, size in outputs.items():
            self._ports[name] = self.DeclareVectorOutputPort(
                name, size, lambda context, out: out.SetFromVector(np.zeros(out.size()))
            )
        if accessors:
            self.get_state_input_port = lambda: self._ports.get("state")
            self.get_reference_input_port = lambda: self._ports.get("reference")
            self.get_u_nom_output_port = lambda: self._ports.get("u_nom")


@pytest.mark.parametrize(
    "inputs, outputs, accessors",
    [
        ({"state": 18}, {"u_nom": 4}, True),
        ({"reference": 17}, {"u_nom": 4}, True),
        ({"state": 18, "reference": 17}, {}, True),
        ({"state": 18, "reference": 17}, {"u": 4}, True),
        ({"state": 12, "reference": 17}, {"u_nom": 4}, True),
        ({"state": 18, "reference": 15}, {"u_nom": 4}, True),
        ({"state": 18, "reference": 17}, {"u_nom": 3}, True),
        ({"state": 18, "reference": 17}, {"u_nom": 4}, False),
    ],
    ids=[
        "no-reference",
        "no-state",
        "no-output",
        "misnamed-output",
        "state-size",
        "reference-size",
        "u_nom-size",
        "no-accessors",
    ],
)
def test_broken_systems_fail_the_contract(inputs, outputs, accessors):
    with pytest.raises(TypeError):
        check_controller_contract(_Partial(inputs, outputs, accessors))


def test_complete_stub_passes_the_contract():
    check_controller_contract(_Partial({"state": 18, "reference": 17}, {"u_nom": 4}))


def test_diagram_exporting_ports_without_accessors_fails(params, scenario):
    builder = DiagramBuilder()
    ctrl = builder.AddSystem(CONTROLLERS["se3"](params, scenario))
    builder.ExportInput(ctrl.get_state_input_port(), "state")
    builder.ExportInput(ctrl.get_reference_input_port(), "reference")
    builder.ExportOutput(ctrl.get_u_nom_output_port(), "u_nom")
    diagram = builder.Build()
    with pytest.raises(TypeError, match="accessor"):
        check_controller_contract(diagram)
