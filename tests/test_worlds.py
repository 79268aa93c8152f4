"""The shipped straight-line worlds: reproducible from their generator, valid, and with a
nominal segment that really runs through obstacles."""

import numpy as np
import pytest

from tcbf_drake import worlds
from tcbf_drake.resources import scenarios_dir
from tcbf_drake.scenario import load_scenario


@pytest.mark.parametrize("name", sorted(worlds.SHIPPED))
def test_shipped_file_is_the_generator_output(name):
    assert (scenarios_dir() / f"{name}.yaml").read_text() == worlds.scenario_text(name)


@pytest.mark.parametrize("name", sorted(worlds.SHIPPED))
def test_straight_nominal_runs_through_obstacles(name):
    s = load_scenario(name)
    assert s.planner.algorithm == "straight"
    assert s.filter.formulation == "braking"  # not pinned by the file: the default
    start, goal = np.asarray(s.start), np.asarray(s.goal)
    u = (goal - start) / np.linalg.norm(goal - start)
    d = s.centers - start
    t = np.clip(d @ u, 0, np.linalg.norm(goal - start))
    dist = np.linalg.norm(d - t[:, None] * u, axis=1)
    body = s.vehicle_params().body_radius
    assert np.sum(dist < s.radii + body) >= 1


def test_forest_sizes_and_spacing():
    for n in (10, 20, 30, 40):
        s = load_scenario(f"straight_forest_{n}")
        assert len(s.obstacles) == n
        pad = s.vehicle_params().body_radius + s.filter.margin
        rho = s.radii + pad
        c = s.centers
        gaps = np.linalg.norm(c[:, None] - c[None], axis=2) - rho[:, None] - rho[None]
        np.fill_diagonal(gaps, np.inf)
        assert gaps.min() >= 0.1 - 1e-9  # inflated shells stand apart


def test_generator_is_seeded_and_fails_loudly(tmp_path):
    a = worlds.straight_forest("a", 3, 10)
    b = worlds.straight_forest("a", 3, 10)
    assert a.to_yaml() == b.to_yaml()
    with pytest.raises(ValueError, match="placed"):
        worlds.straight_forest("x", 0, 200, tube=0.5)
    assert worlds.main([str(tmp_path)]) == 0
    assert len(list(tmp_path.glob("straight_*.yaml"))) == len(worlds.SHIPPED)
