"""End-to-end ``tcbf-drake fly`` (``tcbf_drake.cli.main``): exit code 0, metrics.json with the
documented shape and types, replay.html, signals.npz and the PNG plots; also ``--no-filter``."""

import json
import math

import numpy as np
import pytest

from tcbf_drake.cli import main

pytestmark = pytest.mark.slow

#: RUN record of metrics.json: key -> type
RUN_KEYS = {
    "collided": bool,
    "min_clearance_true": float,
    "min_clearance_inflated": float,
    "min_b2": float,
    "reached_goal": bool,
    "final_goal_error": float,
    "max_intervention": float,
    "intervention_fraction": float,
    "qp_failures": int,
    "slack_max": float,
    "rotor_saturation_fraction": float,
    "so3_error_max": float,
    "sim_time": float,
    "wall_time": float,
    "real_time_factor": float,
}
PLOTS = ("figure2_barriers_clearance.png", "views_top_side.png", "paths_3d.png", "inputs.png")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _strict_json(text):
    """json.loads that rejects NaN/Infinity (not JSON)."""

    def reject(token):
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(text, parse_constant=reject)


def check_run(run, duration):
    for key, typ in RUN_KEYS.items():
        assert key in run, key
        value = run[key]
        if typ is float:  # json writes 0.0 as 0.0, but accept ints for integral floats
            assert isinstance(value, (float, int)) and not isinstance(value, bool), (key, value)
            assert math.isfinite(value), (key, value)
        else:
            assert type(value) is typ, (key, value, type(value))
    assert run["sim_time"] == pytest.approx(duration, abs=1e-9)
    assert run["wall_time"] > 0
    assert run["real_time_factor"] == pytest.approx(run["sim_time"] / run["wall_time"], rel=1e-9)
    for key in ("intervention_fraction", "rotor_saturation_fraction"):
        assert 0.0 <= run[key] <= 1.0
    assert run["qp_failures"] >= 0 and run["slack_max"] >= 0 and run["max_intervention"] >= 0
    assert run["min_clearance_inflated"] < run["min_clearance_true"]
    assert run["so3_error_max"] < 1e-6


def check_outputs(out):
    html = (out / "replay.html").read_text()
    assert len(html) > 50_000  # the meshcat viewer is embedded
    assert "meshcat" in html.lower()
    for name in PLOTS:
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 10_000, name


@pytest.fixture(scope="module")
def fly_overhang(tmp_path_factory):
    out = tmp_path_factory.mktemp("overhang")
    code = main(["fly", "--scenario", "overhang", "--out", str(out), "--duration", "6"])
    return code, out


def test_fly_returns_zero(fly_overhang):
    code, _ = fly_overhang
    assert code == 0


def test_metrics_json_shape(fly_overhang):
    _, out = fly_overhang
    metrics = _strict_json((out / "metrics.json").read_text())
    assert isinstance(metrics["scenario"], str) and metrics["scenario"] == "overhang"
    assert {"scenario", "nominal", "filtered"} <= set(metrics)
    for label in ("nominal", "filtered"):
        check_run(metrics[label], duration=6.0)
    # the documented content of the two runs
    nominal, filtered = metrics["nominal"], metrics["filtered"]
    assert nominal["collided"] is True and nominal["min_clearance_true"] < 0
    assert nominal["max_intervention"] == 0.0 and nominal["intervention_fraction"] == 0.0
    assert nominal["qp_failures"] == 0 and nominal["slack_max"] == 0.0
    assert filtered["collided"] is False and filtered["min_clearance_true"] > 0
    assert filtered["qp_failures"] == 0
    assert filtered["max_intervention"] > 0 and 0 < filtered["intervention_fraction"] < 1


def test_signals_npz(fly_overhang):
    _, out = fly_overhang
    with np.load(out / "signals.npz") as z:
        keys = set(z.files)
        for label in ("nominal", "filtered"):
            for sig in ("state", "u_nom", "u_applied", "saturated"):
                assert f"{label}/{sig}" in keys and f"{label}/{sig}_t" in keys
            state, t = z[f"{label}/state"], z[f"{label}/state_t"]
            assert state.shape == (18, len(t))
            assert t[0] == 0.0 and t[-1] == pytest.approx(6.0)
            assert np.all(np.isfinite(state))
        for sig in ("status", "slack", "b2", "min_b2", "active_rows", "intervention"):
            assert f"filtered/{sig}" in keys
        assert "nominal/status" not in keys
        # the kept barriers: the one obstacle, the floor and (keep_inside) the box's 5 faces
        assert z["filtered/b2"].shape[0] == 1 + 6


def test_replay_and_plots(fly_overhang, capsys):
    _, out = fly_overhang
    check_outputs(out)


def test_fly_no_filter(tmp_path, capsys):
    code = main(
        ["fly", "--scenario", "overhang", "--out", str(tmp_path), "--duration", "3", "--no-filter"]
    )
    assert code == 0
    metrics = _strict_json((tmp_path / "metrics.json").read_text())
    assert metrics["scenario"] == "overhang"
    assert "nominal" in metrics and "filtered" not in metrics
    check_run(metrics["nominal"], duration=3.0)
    with np.load(tmp_path / "signals.npz") as z:
        assert "nominal/state" in z.files
        assert not any(k.startswith("filtered/") for k in z.files)
    check_outputs(tmp_path)
    stdout = capsys.readouterr().out
    assert "min_clearance_true" in stdout and "wrote" in stdout
