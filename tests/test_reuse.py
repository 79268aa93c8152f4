"""Diagram reuse in :func:`tcbf_drake.simulate.fly`: an equal flight flies the diagram built
before in a fresh context, and the flight is the same to the bit (with the default filter's
memory, the seeded disturbances and the sensor noise); a changed scenario, a meshcat or a
controller factory builds a new diagram."""

import dataclasses

import numpy as np
import pytest

from tcbf_drake import simulate
from tcbf_drake.scenario import load_scenario, set_param, validate_scenario
from tcbf_drake.simulate import fly

pytestmark = pytest.mark.slow

T = 6.0  # [s]: head_on's filter has engaged by then


def same_flight(a, b):
    assert a.logs.keys() == b.logs.keys()
    for key in a.logs.keys():
        np.testing.assert_array_equal(a.logs[key], b.logs[key], err_msg=key)
        np.testing.assert_array_equal(a.logs.t(key), b.logs.t(key), err_msg=key)
    ma, mb = (dataclasses.asdict(m.metrics) for m in (a, b))
    for key in ("wall_time", "real_time_factor"):
        ma.pop(key, None), mb.pop(key, None)
    assert ma == mb


def disturbed():
    sc = load_scenario("head_on")
    for key, value in (
        ("disturbances.wind.mean", "0,2,0"),
        ("disturbances.wind.gust_sigma", "2"),
        ("disturbances.sensor_noise.velocity", "0.05"),
        ("disturbances.delay_ticks", "3"),
    ):
        set_param(sc, key, value)
    validate_scenario(sc)
    return sc


@pytest.mark.parametrize("make", [lambda: load_scenario("head_on"), disturbed])
def test_an_equal_flight_reuses_the_diagram_and_is_the_same(make):
    fresh, nav0 = fly(make(), duration=T, reuse=False)
    first, nav1 = fly(make(), duration=T)
    again, nav2 = fly(make(), duration=T)  # a new but equal scenario object
    assert nav2 is nav1 and nav1 is not nav0
    assert fresh.metrics.intervention_fraction > 0  # the filter (and its memory) took part
    same_flight(fresh, first)
    same_flight(first, again)


def test_what_is_not_reused():
    sc = load_scenario("head_on")
    _, nav1 = fly(sc, duration=T)
    sc.gains.k_b1 = 2.0  # changed in place: a new key
    _, nav2 = fly(sc, duration=T)
    assert nav2 is not nav1
    _, nav3 = fly(sc, duration=T, controller=lambda params, scenario: _lqr(params))
    assert nav3 is not nav2
    assert fly(sc, duration=T, use_filter=False).nav is not nav2
    assert len(simulate._REUSED) <= simulate.REUSE_CAPACITY


def _lqr(params):
    from tcbf_drake.nominal.lqr import LqrController

    return LqrController(params)
