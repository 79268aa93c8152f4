"""The single-integrator → unicycle example (:mod:`tcbf_drake.examples.unicycle`): the
plant, the go-to-goal controller and the generic ``TcbfFilter`` wired as a Drake diagram. The
plant against the closed-form motion, and a filtered flight at an obstacle on the straight
line: the nominal flight enters it, the filtered one keeps the transferred barrier."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from tcbf_drake.core.instances import unicycle_instance
from tcbf_drake.examples.unicycle import MakeUnicycleDiagram, UnicyclePlant

CENTER, RHO = np.array([2.0, 0.05]), 0.5
START, GOAL = np.array([0.0, 0.0, 0.0]), np.array([4.0, 0.0])


def test_the_plant_drives_the_closed_form_arc():
    """Constant (v, ω): the unicycle runs the circle of radius v/ω, θ = ω t."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(UnicyclePlant())
    u = builder.AddSystem(ConstantVectorSource([0.8, 0.5]))
    builder.Connect(u.get_output_port(), plant.get_u_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.get_mutable_integrator().set_target_accuracy(1e-10)
    sim.AdvanceTo(2.0)
    x = plant.GetOutputPort("state").Eval(plant.GetMyContextFromRoot(sim.get_context()))
    t, v, w = 2.0, 0.8, 0.5
    expect = [v / w * np.sin(w * t), v / w * (1 - np.cos(w * t)), w * t]
    np.testing.assert_allclose(x, expect, atol=1e-6)


def _fly(use_filter):
    transfer = unicycle_instance(CENTER[None, :], np.array([RHO]))
    uni = MakeUnicycleDiagram(transfer, GOAL, use_filter=use_filter)
    sim = Simulator(uni.diagram)
    uni.plant.GetMyContextFromRoot(sim.get_mutable_context()).SetContinuousState(START)
    sim.AdvanceTo(8.0)
    log = uni.loggers["state"].FindLog(sim.get_context())
    return uni, sim, log.data()


@pytest.mark.slow
def test_the_filtered_unicycle_keeps_out_of_the_obstacle():
    _, _, nominal = _fly(False)
    uni, sim, x = _fly(True)
    d_nominal = np.linalg.norm(nominal[0:2].T - CENTER, axis=1).min()
    d = np.linalg.norm(x[0:2].T - CENTER, axis=1).min()
    assert d_nominal < RHO - 0.2  # the straight line runs through it
    assert d > RHO - 1e-3  # the filtered flight stays outside (the point and the body)
    b2 = uni.loggers["min_b2"].FindLog(sim.get_context()).data()[0]
    assert np.all(np.isfinite(b2)) and b2.min() >= -1e-6  # the transferred barrier is kept
    status = uni.loggers["status"].FindLog(sim.get_context()).data()[0]
    assert np.all(np.isfinite(status))
    # the filter alone stops in front of the obstacle (the deadlock notebook 04 resolves with a
    # tangential term in the nominal controller), at rest
    assert x[0, -1] < CENTER[0] - RHO and np.linalg.norm(x[0:2, -1] - x[0:2, -20]) < 1e-2
