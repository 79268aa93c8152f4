"""Shared fixtures: the default scenario (forest_demo), its vehicle and its transferred barrier.
A test module that needs another scenario defines its own ``scenario`` fixture."""

import pytest

from tcbf_drake.factories import make_transfer
from tcbf_drake.scenario import load_scenario


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("forest_demo")


@pytest.fixture(scope="module")
def params(scenario):
    return scenario.vehicle_params()


@pytest.fixture(scope="module")
def transfer(scenario, params):
    return make_transfer(scenario, params)
