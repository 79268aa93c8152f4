"""Tests of ``tcbf_drake.safety.witness_block.WitnessMapBlock``: every output port equals the
corresponding field of ``TransferredBarrier.evaluate(x)``; for the paper's instance (Sec. 4.1)
``Π(x2) = (p, v)`` and ``V(Π(x2), x2) = 0``; all outputs share one cached evaluation."""

import numpy as np
import pytest

from tcbf_drake.core.instances import unicycle_instance
from tcbf_drake.factories import make_transfer
from tcbf_drake.quadrotor.state import QuadrotorState
from tcbf_drake.safety.witness_block import WitnessMapBlock
from tcbf_drake.scenario import load_scenario

VECTOR_PORTS = ("x1_bar", "V", "grad_x2_V", "D_pi", "b2", "V_b2")


@pytest.fixture(scope="module")
def transfer():
    scenario = load_scenario("forest_demo")
    return make_transfer(scenario, scenario.vehicle_params())


def random_states(n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        p = rng.uniform([0, 0, 0], [10, 10, 4])
        out.append(QuadrotorState.pack(p, rng.normal(size=3), R, rng.normal(size=3)))
    return out


def eval_ports(block, x):
    ctx = block.CreateDefaultContext()
    block.get_state_input_port().FixValue(ctx, x)
    out = {name: block.GetOutputPort(name).Eval(ctx) for name in VECTOR_PORTS}
    out["evaluation"] = block.get_evaluation_output_port().Eval(ctx)
    return out


def test_ports(transfer):
    block = WitnessMapBlock(transfer)
    assert block.num_input_ports() == 1
    assert block.get_input_port(0).get_name() == "state"
    assert block.get_state_input_port().size() == 18
    sizes = {"x1_bar": 6, "V": 1, "grad_x2_V": 18, "D_pi": 6 * 18, "b2": 12, "V_b2": 13,
             "V_min_b2": 2}  # fmt: skip
    for name, size in sizes.items():
        port = getattr(block, f"get_{name}_output_port")()
        assert port.get_name() == name
        assert port.size() == size
    assert block.get_evaluation_output_port().get_name() == "evaluation"
    assert block.num_output_ports() == 8


def test_outputs_equal_transfer_evaluate(transfer):
    block = WitnessMapBlock(transfer)
    for x in random_states(10, seed=1):
        ev = transfer.evaluate(x)
        out = eval_ports(block, x)
        np.testing.assert_allclose(out["x1_bar"], ev.x1_bar, rtol=0, atol=1e-14)
        np.testing.assert_allclose(out["V"], [ev.V_bar], rtol=0, atol=1e-14)
        np.testing.assert_allclose(out["grad_x2_V"], ev.grad_x2_V, rtol=0, atol=1e-14)
        np.testing.assert_allclose(out["D_pi"], ev.D_pi.reshape(-1), rtol=0, atol=1e-14)
        np.testing.assert_allclose(out["D_pi"].reshape(6, 18), ev.D_pi, rtol=0, atol=1e-14)
        np.testing.assert_allclose(out["b2"], ev.b2, rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(out["b2"], transfer.value(x), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out["V_b2"], [ev.V_bar, *ev.b2], rtol=1e-12, atol=1e-12)
        full = out["evaluation"]
        for field in ("x1_bar", "D_pi", "grad_x1_V", "grad_x2_V", "b1", "grad_b1", "grad_b2"):
            np.testing.assert_allclose(getattr(full, field), getattr(ev, field), atol=1e-14)
        assert full.V_bar == ev.V_bar and full.phi == ev.phi


def test_paper_instance_witness_is_position_velocity(transfer):
    """Sec. 4.1: Π(x2) = (p2, v2), hence z = 0 and V(Π(x2), x2) = 0, ∇V = 0, DΠ = [I6 0]."""
    block = WitnessMapBlock(transfer)
    centers = load_scenario("forest_demo").centers
    params = load_scenario("forest_demo").vehicle_params()
    rho = load_scenario("forest_demo").inflated_radii(params)
    k1 = transfer.barrier.k_b1
    for x in random_states(10, seed=2):
        out = eval_ports(block, x)
        np.testing.assert_array_equal(out["x1_bar"], x[:6])
        assert out["V"][0] == 0.0
        np.testing.assert_allclose(out["grad_x2_V"], 0.0, atol=1e-14)
        D = out["D_pi"].reshape(6, 18)
        np.testing.assert_array_equal(D[:, :6], np.eye(6))
        np.testing.assert_array_equal(D[:, 6:], 0.0)
        # b2 = b1(p, v) = 2(p − c)·v + k_b1(‖p − c‖² − ρ²), written out independently
        d = x[:3] - centers
        b1 = 2 * d @ x[3:6] + k1 * (np.sum(d * d, axis=1) - rho**2)
        np.testing.assert_allclose(out["b2"], b1, rtol=1e-12, atol=1e-10)


def test_unicycle_pair():
    centers = np.array([[2.0, 0.0], [-1.0, 1.5]])
    transfer = unicycle_instance(centers, [0.5, 0.6], lookahead=0.2)
    block = WitnessMapBlock(transfer)
    assert block.get_x1_bar_output_port().size() == 2
    assert block.get_D_pi_output_port().size() == 6
    x = np.array([0.3, -0.4, 0.7])
    out = eval_ports(block, x)
    q = x[:2] + 0.2 * np.array([np.cos(x[2]), np.sin(x[2])])  # the look-ahead point
    np.testing.assert_allclose(out["x1_bar"], q, atol=1e-14)
    assert out["V"][0] == pytest.approx(0.0, abs=1e-14)
    ev = transfer.evaluate(x)
    np.testing.assert_allclose(out["D_pi"], ev.D_pi.reshape(-1), atol=1e-14)
    np.testing.assert_allclose(out["b2"], ev.b2, atol=1e-12)


class _CountingTransfer:
    """Proxy that counts ``evaluate`` calls (everything else forwarded)."""

    def __init__(self, inner):
        self._inner = inner
        self.calls = 0

    def evaluate(self, x):
        self.calls += 1
        return self._inner.evaluate(x)

    def __getattr__(self, name):
        return getattr(self._inner, name)


def test_outputs_share_one_cached_evaluation(transfer):
    counting = _CountingTransfer(transfer)
    block = WitnessMapBlock(counting)
    ctx = block.CreateDefaultContext()
    xs = random_states(2, seed=3)
    block.get_state_input_port().FixValue(ctx, xs[0])
    for name in VECTOR_PORTS:
        block.GetOutputPort(name).Eval(ctx)
    block.get_evaluation_output_port().Eval(ctx)
    assert counting.calls == 1
    block.get_state_input_port().FixValue(ctx, xs[1])  # new state: exactly one re-evaluation
    out = {name: block.GetOutputPort(name).Eval(ctx) for name in VECTOR_PORTS}
    assert counting.calls == 2
    np.testing.assert_allclose(out["b2"], transfer.value(xs[1]), rtol=1e-12, atol=1e-12)
