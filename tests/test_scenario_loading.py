"""Tests of ``tcbf_drake.scenario`` (scenario YAML files) and of the ``tcbf-drake fly`` command
line on bad input: the schema of the spec is accepted as written, optional sections override
the defaults, every bad scenario raises ``ScenarioError`` naming the field and the value, an
unreachable goal raises ``PlanningError``, and the CLI turns each of these into exit code 2
with a one-line message on stderr."""

import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from tcbf_drake import __version__
from tcbf_drake.builder import plan_nominal
from tcbf_drake.cli import main
from tcbf_drake.core.instances import TransferGains
from tcbf_drake.factories import make_transfer
from tcbf_drake.nominal.planner import PlanningError
from tcbf_drake.resources import scenarios_dir
from tcbf_drake.safety.filter import FilterConfig
from tcbf_drake.scenario import Scenario, ScenarioError, load_scenario

#: The schema exactly as written in the spec (comments included).
SPEC = """\
name: forest_demo
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}   # metres, world frame, z up
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [5.0, 5.0, 2.0], radius: 1.0}       # physical radius, metres
duration: 20.0     # optional, seconds
seed: 0            # optional, planner seed
"""

SHIPPED = (
    "forest_demo",
    "forest_b",
    "forest_c",
    "forest_d",
    "forest_e",
    "head_on",
    "overhang",
    "narrow_passage",
    "climb_over",
    "straight_forest_10",
    "straight_forest_20",
    "straight_forest_30",
    "straight_forest_40",
    "straight_forest_tight",
    "straight_passage",
    "straight_sphere_below",
    "straight_offset_head_on",
    "straight_wall",
    "shapes_poles",
    "shapes_capsules",
    "shapes_low_ceiling",
    "shapes_ellipsoid",
    "shapes_doorway",
    "shapes_meshes",
    "model_hall",
    "moving_crossing",
    "moving_door",
    "moving_head_on",
)


def write(tmp_path, text, name="scenario.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def enclosed_goal_yaml(goal=(7.0, 5.0, 2.0), shell=1.5, n=40, radius=0.5) -> str:
    """A goal enclosed by a shell of ``n`` spheres (Fibonacci lattice, radius ``shell``).

    Inflated radius 0.5 + 0.25 (body) + 0.3 (planner margin) = 1.05 m < 1.5 m, so the goal
    itself is valid; neighbouring centres are ≈0.84 m apart, far less than 2 × 1.05 m, so the
    inflated spheres overlap into a closed shell and RRT* cannot reach the goal.
    """
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    pts = np.asarray(goal) + shell * np.stack(
        [np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1
    )
    obstacles = "\n".join(
        f"  - {{center: [{p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}], radius: {radius}}}" for p in pts
    )
    return (
        "name: enclosed_goal\n"
        "bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}\n"
        "start: [1.0, 5.0, 2.0]\n"
        f"goal: [{goal[0]}, {goal[1]}, {goal[2]}]\n"
        f"obstacles:\n{obstacles}\n"
        "planner: {time_budget: 0.5, max_iterations: 300}\n"
    )


# --------------------------------------------------------------------------------------------
# good scenarios
# --------------------------------------------------------------------------------------------


def test_spec_schema_accepted_as_written(tmp_path):
    s = load_scenario(write(tmp_path, SPEC))
    assert isinstance(s, Scenario)
    assert s.name == "forest_demo"
    assert list(s.bounds.lower) == [0, 0, 0] and list(s.bounds.upper) == [10, 10, 4]
    assert list(s.start) == [1.0, 5.0, 2.0] and list(s.goal) == [9.0, 5.0, 2.0]
    assert len(s.obstacles) == 1
    assert list(s.obstacles[0].center) == [5.0, 5.0, 2.0] and s.obstacles[0].radius == 1.0
    np.testing.assert_array_equal(s.centers, [[5.0, 5.0, 2.0]])
    np.testing.assert_array_equal(s.radii, [1.0])
    assert s.duration == 20.0 and s.seed == 0
    # defaults of the optional sections
    assert s.gains.transfer() == TransferGains()
    assert s.filter.config() == FilterConfig()
    assert s.planner.algorithm == "rrt_star"
    params = s.vehicle_params()
    assert params.mass == pytest.approx(0.5)  # the Hummingbird file
    np.testing.assert_allclose(s.inflated_radii(params), [1.0 + 0.25 + 0.1])


def test_optional_keys_may_be_omitted(tmp_path):
    text = SPEC.replace("duration: 20.0     # optional, seconds\n", "").replace(
        "seed: 0            # optional, planner seed\n", ""
    )
    s = load_scenario(write(tmp_path, text))
    assert s.duration is None and s.seed == 0


def test_no_obstacles_is_valid(tmp_path):
    text = SPEC.split("obstacles:")[0] + "obstacles: []\n"
    s = load_scenario(write(tmp_path, text))
    assert s.centers.shape == (0, 3) and s.radii.shape == (0,)


def test_optional_sections_override_defaults(tmp_path):
    text = SPEC + (
        "vehicle: {mass: 0.6, body_radius: 0.2}\n"
        "gains: {Kp: 5.0, Kv: 3.0, k_b1: 2.0, k_b2: 2.5, eta: 0.4, k_p: 6.0, k_R: 200.0}\n"
        "filter: {rate: 250.0, solver: osqp, margin: 0.2, slack_penalty: 1.0e5}\n"
        "planner: {algorithm: straight, time_budget: 1.0, max_iterations: 100, margin: 0.2,"
        " v_max: 1.0, a_max: 1.0}\n"
    )
    s = load_scenario(write(tmp_path, text))
    params = s.vehicle_params()
    assert params.mass == pytest.approx(0.6) and params.body_radius == pytest.approx(0.2)
    assert params.arm_length == pytest.approx(0.17)  # not overridden: from the vehicle file
    g = s.gains.transfer()
    assert (g.Kp, g.Kv, g.k_b1, g.k_b2, g.eta) == (5.0, 3.0, 2.0, 2.5, 0.4)
    assert g.Q == TransferGains.Q and g.s0 == TransferGains.s0
    se3 = s.gains.se3()
    assert (se3.k_p, se3.k_R) == (6.0, 200.0)
    cfg = s.filter.config()
    assert (cfg.rate, cfg.solver, cfg.slack_penalty) == (250.0, "osqp", 1.0e5)
    np.testing.assert_allclose(s.inflated_radii(params), [1.0 + 0.2 + 0.2])
    np.testing.assert_allclose(s.planner_radii(params), [1.0 + 0.2 + 0.2])
    assert s.planner.algorithm == "straight"
    pc = s.planner.planner()
    assert (pc.time_budget, pc.max_iterations) == (1.0, 100)
    ms = s.planner.minsnap()
    assert (ms.v_max, ms.a_max) == (1.0, 1.0)
    # the overrides reach the transfer built from the scenario
    transfer = make_transfer(s, params)
    assert transfer.barrier.k_b1 == 2.0 and transfer.barrier.k_b2 == 2.5
    np.testing.assert_allclose(transfer.barrier.radii, [1.4])
    # straight planner: the nominal path is the segment start → goal
    plan = plan_nominal(s)
    np.testing.assert_allclose(plan.waypoints, [s.start, s.goal])


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load(name):
    assert (scenarios_dir() / f"{name}.yaml").is_file()
    s = load_scenario(name)
    assert s.name == name
    assert load_scenario(scenarios_dir() / f"{name}.yaml").name == name
    assert load_scenario(f"package://tcbf_drake/scenarios/{name}.yaml").name == name


def test_every_shipped_file_is_covered():
    assert sorted(p.stem for p in scenarios_dir().glob("*.yaml")) == sorted(SHIPPED)


def test_to_yaml_round_trip(tmp_path):
    s = load_scenario("forest_b")
    again = load_scenario(write(tmp_path, s.to_yaml()))
    assert again == s


# --------------------------------------------------------------------------------------------
# bad scenarios: ScenarioError naming the field and the value
# --------------------------------------------------------------------------------------------

START = "start: [1.0, 5.0, 2.0]"
GOAL = "goal: [9.0, 5.0, 2.0]"
CENTER = "center: [5.0, 5.0, 2.0]"

#: id -> (scenario text, regex the message must match: field and value)
BAD = {
    "malformed_yaml": (SPEC + "seed: [1, 2\n", r"malformed YAML"),
    "malformed_yaml_indent": ("name: x\n  bounds: : [\n", r"malformed YAML"),
    "unknown_top_level_key": (SPEC + "colour: red\n", r"colour"),
    "unknown_key_in_filter": (SPEC + "filter: {rate: 500.0, sovler: osqp}\n", r"sovler"),
    "unknown_key_in_planner": (SPEC + "planner: {algoritm: straight}\n", r"algoritm"),
    "unknown_key_in_vehicle": (SPEC + "vehicle: {mass: 0.5, wings: 2}\n", r"wings"),
    "unknown_key_in_gains": (SPEC + "gains: {kp: 4.0}\n", r"'kp'"),
    "unknown_key_in_obstacle": (
        SPEC.replace("radius: 1.0}", "radius: 1.0, colour: red}"),
        r"colour",
    ),
    "start_length_2": (SPEC.replace(START, "start: [1.0, 5.0]"), r"start.*\[1\.0, 5\.0\]"),
    "goal_length_4": (
        SPEC.replace(GOAL, "goal: [9.0, 5.0, 2.0, 0.0]"),
        r"goal.*\[9\.0, 5\.0, 2\.0, 0\.0\]",
    ),
    "center_length_4": (
        SPEC.replace(CENTER, "center: [5.0, 5.0, 2.0, 1.0]"),
        r"obstacles\[0\]\.center.*\[5\.0, 5\.0, 2\.0, 1\.0\]",
    ),
    "zero_radius": (SPEC.replace("radius: 1.0", "radius: 0.0"), r"obstacles\[0\]\.radius.*0\.0"),
    "negative_radius": (
        SPEC.replace("radius: 1.0", "radius: -1.0"),
        r"obstacles\[0\]\.radius.*-1\.0",
    ),
    "start_inside_obstacle": (
        SPEC.replace(START, "start: [5.0, 5.0, 0.8]"),
        r"start.*\[5\.0, 5\.0, 0\.8\].*inside.*obstacles\[0\]",
    ),
    # 1.4 m from the centre: outside the physical + body radius (1.25 m), inside the
    # planner-inflated radius 1.0 + 0.25 + 0.3 = 1.55 m
    "goal_inside_inflated_obstacle": (
        SPEC.replace(GOAL, "goal: [6.4, 5.0, 2.0]"),
        r"goal.*\[6\.4, 5\.0, 2\.0\].*inside.*obstacles\[0\]",
    ),
    "start_outside_bounds": (
        SPEC.replace(START, "start: [-1.0, 5.0, 2.0]"),
        r"start.*\[-1\.0, 5\.0, 2\.0\].*outside",
    ),
    "goal_outside_bounds": (
        SPEC.replace(GOAL, "goal: [9.0, 5.0, 4.5]"),
        r"goal.*\[9\.0, 5\.0, 4\.5\].*outside",
    ),
    "missing_goal": (SPEC.replace(GOAL + "\n", ""), r"missing required.*goal"),
    "missing_obstacles": (SPEC.split("obstacles:")[0], r"missing required.*obstacles"),
    "missing_name": (SPEC.replace("name: forest_demo\n", ""), r"missing required.*name"),
    "bad_solver": (SPEC + "filter: {solver: gurobi}\n", r"filter\.solver.*gurobi"),
    "bad_planner_algorithm": (SPEC + "planner: {algorithm: prm}\n", r"planner\.algorithm.*prm"),
    "negative_duration": (SPEC.replace("duration: 20.0", "duration: -1.0"), r"duration.*-1\.0"),
    "bounds_inverted": (
        SPEC.replace("upper: [10, 10, 4]", "upper: [10, 10, -4]"),
        r"bounds.*-4",
    ),
    "zero_rate": (SPEC + "filter: {rate: 0.0}\n", r"filter\.rate.*0\.0"),
    "empty_file": ("", r"mapping"),
    # issue 28: no silent failure
    "seed_2_to_the_64": (SPEC + "seed: 18446744073709551616\n", r"seed"),
    "negative_seed": (SPEC + "seed: -1\n", r"seed: must be an integer in \[0, 2\^63\)"),
    "nan_planner_range": (SPEC + "planner: {range: .nan}\n", r"planner\.range.*nan"),
    "negative_infinite_planner_range": (SPEC + "planner: {range: -.inf}\n", r"planner\.range"),
    "top_level_list": ("- 1\n- 2\n", r"mapping.*list"),
    "bad_vehicle_mass": (SPEC + "vehicle: {mass: -0.5}\n", r"vehicle.*mass.*-0\.5"),
    # issue 17: a scenario must not be able to switch the filter off or run forever
    "infinite_rate": (SPEC + "filter: {rate: .inf}\n", r"filter\.rate.*\(0, 5000\] Hz.*inf"),
    "rate_above_5khz": (SPEC + "filter: {rate: 1.0e7}\n", r"filter\.rate.*10000000"),
    "nan_margin": (SPEC + "filter: {margin: .nan}\n", r"filter\.margin.*nan"),
    "nan_slack_penalty": (SPEC + "filter: {slack_penalty: .nan}\n", r"filter\.slack_penalty"),
    "nan_gain": (SPEC + "gains: {k_b1: .nan}\n", r"gains\.k_b1.*nan"),
    "zero_gain": (SPEC + "gains: {k_R: 0.0}\n", r"gains\.k_R.*0\.0"),
    "negative_gain": (SPEC + "gains: {Kp: -4.0}\n", r"gains\.Kp.*-4\.0"),
    "infinite_gain": (SPEC + "gains: {k_v: .inf}\n", r"gains\.k_v.*inf"),
    "huge_duration": (SPEC.replace("duration: 20.0", "duration: 1.0e9"), r"duration.*3600"),
    "infinite_time_budget": (
        SPEC + "planner: {time_budget: .inf}\n",
        r"planner\.time_budget.*inf",
    ),
    "zero_iterations": (SPEC + "planner: {max_iterations: 0}\n", r"planner\.max_iterations.*0"),
    "nan_planner_margin": (SPEC + "planner: {margin: .nan}\n", r"planner\.margin.*nan"),
    # found by the fuzzer (benchmarks/fuzz.py): accepted, then failed to build
    "tiny_tilt": (SPEC + "filter: {max_tilt_deg: 1.0e-308}\n", r"filter\.max_tilt_deg.*\[1, 89\]"),
    "tiny_gain": (SPEC + "gains: {Kp: 1.0e-308}\n", r"gains\.Kp.*\[1e-06, 1e\+06\]"),
    "tiny_a_max": (SPEC + "planner: {a_max: 1.0e-308}\n", r"planner\.a_max.*\[0.001, 1000\]"),
    "zero_floor_acceleration": (
        SPEC + "filter: {formulation: acceleration, rotor_floor: 0.0}\n",
        r"filter\.rotor_floor / filter\.max_tilt_deg",
    ),
    "name_escapes_the_output_folder": (
        SPEC.replace("name: forest_demo", "name: ../../x"),
        r"name:.*'\.\./\.\./x'",
    ),
    "absolute_name": (SPEC.replace("name: forest_demo", "name: /tmp/x"), r"name:.*'/tmp/x'"),
    "hidden_name": (SPEC.replace("name: forest_demo", "name: .x"), r"name:.*'\.x'"),
    "long_name_is_cut_in_the_message": (
        SPEC.replace("name: forest_demo", "name: " + "a" * 5000),
        r"name:.*\(5002 chars\)",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_raises_scenario_error(tmp_path, case):
    text, pattern = BAD[case]
    with pytest.raises(ScenarioError, match=pattern):
        load_scenario(write(tmp_path, text))


#: wrong *types*: the message must still name the field (the docstring's contract)
BAD_TYPES = {
    "radius_not_a_number": (
        SPEC.replace("radius: 1.0", "radius: big"),
        r"radius.*big",
    ),
    "start_not_a_list": (SPEC.replace(START, "start: here"), r"start.*here"),
    "seed_not_an_int": (SPEC.replace("seed: 0 ", "seed: abc "), r"seed.*abc"),
}


@pytest.mark.parametrize("case", sorted(BAD_TYPES))
def test_wrong_type_names_the_field(tmp_path, case):
    """``ScenarioError`` must name the field for wrong value types too (module docstring:
    "Every error is a ScenarioError naming the field and the value"). Currently the message
    is the bare conversion error, e.g. ``could not convert string to float: 'h'`` for
    ``start: here`` — neither the field nor the value as written."""
    text, pattern = BAD_TYPES[case]
    with pytest.raises(ScenarioError, match=pattern):
        load_scenario(write(tmp_path, text))


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_missing_file_lists_shipped_scenarios(tmp_path):
    with pytest.raises(ScenarioError, match=r"not found.*forest_demo"):
        load_scenario(tmp_path / "nope.yaml")
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario("no_such_scenario")


def test_enclosed_goal_raises_planning_error(tmp_path):
    s = load_scenario(write(tmp_path, enclosed_goal_yaml()))  # valid as a file ...
    with pytest.raises(PlanningError, match=r"no collision-free path.*\[7\.0, 5\.0, 2\.0\]"):
        plan_nominal(s)  # ... but the goal is unreachable


# --------------------------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------------------------

#: id -> (scenario text, regex on stderr naming the field)
CLI_BAD = {
    "unknown_key": (SPEC + "colour: red\n", r"colour"),
    "start_length_2": (SPEC.replace(START, "start: [1.0, 5.0]"), r"start.*\[1\.0, 5\.0\]"),
    "zero_radius": (SPEC.replace("radius: 1.0", "radius: 0.0"), r"obstacles\[0\]\.radius"),
    "bad_solver": (SPEC + "filter: {solver: gurobi}\n", r"filter\.solver.*gurobi"),
    "start_inside_obstacle": (
        SPEC.replace(START, "start: [5.0, 5.0, 0.8]"),
        r"start.*inside.*obstacles\[0\]",
    ),
    "missing_key": (SPEC.replace(GOAL + "\n", ""), r"missing required.*goal"),
    "malformed_yaml": (SPEC + "seed: [1, 2\n", r"malformed YAML"),
    "no_path_found": (enclosed_goal_yaml(), r"no collision-free path.*\[7\.0, 5\.0, 2\.0\]"),
}


@pytest.mark.parametrize("case", sorted(CLI_BAD))
def test_cli_bad_scenario_exit_code_2(tmp_path, capsys, case):
    text, pattern = CLI_BAD[case]
    path = write(tmp_path, text)
    out = tmp_path / "out"
    code = main(["fly", "--scenario", str(path), "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2
    assert re.search(pattern, captured.err), captured.err
    # the error is the last line (progress lines, on stderr too, may precede it)
    assert captured.err.strip().splitlines()[-1].startswith("tcbf-drake fly: error:")
    assert "Traceback" not in captured.err
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("value", ["-1", "inf", "nan", "1e9"])
def test_cli_bad_duration(capsys, tmp_path, value):
    code = main(["fly", "--scenario", "overhang", "--out", str(tmp_path), "--duration", value])
    assert code == 2
    shown = re.escape(str(float(value)))
    assert re.search(rf"--duration.*\(0, 3600\].*{shown}", capsys.readouterr().err)


def test_yaml_alias_bomb_is_refused_before_it_expands(tmp_path):
    """A 1 KB alias "bomb" (nine levels of nine aliases) is refused at once, with a short
    message, instead of expanding to ~10⁹ elements."""
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 10):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    path = write(tmp_path, SPEC + "\n".join(lines) + "\n")
    assert path.stat().st_size < 1500
    t = time.perf_counter()
    with pytest.raises(ScenarioError, match=r"YAML aliases are not accepted.*\*a0.*line") as info:
        load_scenario(path)
    assert time.perf_counter() - t < 5.0 and len(str(info.value)) < 400


def test_oversized_scenario_file_is_refused(tmp_path):
    path = write(tmp_path, SPEC + "# " + "x" * 1_100_000 + "\n")
    with pytest.raises(ScenarioError, match=r"at most 1000000 bytes"):
        load_scenario(path)


@pytest.mark.parametrize(
    "vehicle, pattern",
    [
        ("vehicle: {arm_length: 1.0e308}", r"'arm_length'.*\[0.001, 10\].*1e\+308"),
        ("vehicle: {mass: 1.0e-308}", r"'mass'.*\[0.001, 1000\].*1e-308"),
        ("vehicle: {rotor_speed_max: 1.0e308}", r"'rotor_speed_max'.*\[1, 100000\]"),
        ("vehicle: {file: package://tcbf_drake/nope.yaml}", r"vehicle:.*nope\.yaml"),
        ("vehicle: {file: BAD}", r"vehicle: malformed YAML"),
        ("vehicle: {file: TAG}", r"vehicle: malformed YAML"),
        ("vehicle: {file: LONG}", r"vehicle:.*File name too long.*chars\)"),
    ],
)
def test_bad_vehicle_is_exit_2_not_a_traceback(tmp_path, capsys, vehicle, pattern):
    """Issue 17: vehicle files that cannot be read or parsed and numbers that overflow are bad
    input (exit code 2, a one-line message), not tracebacks."""
    (tmp_path / "bad.yaml").write_text("mass: [1\n")
    (tmp_path / "tag.yaml").write_text("mass: !!python/object:os.system x\n")
    vehicle = (
        vehicle.replace("BAD", str(tmp_path / "bad.yaml"))
        .replace("TAG", str(tmp_path / "tag.yaml"))
        .replace("LONG", str(tmp_path / ("a" * 300 + ".yaml")))
    )
    path = write(tmp_path, SPEC + vehicle + "\n")
    with pytest.raises(ScenarioError, match=pattern):
        load_scenario(path)
    code = main(["fly", "--scenario", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and len(err) < 600
    assert not (tmp_path / "out").exists()


def test_cli_out_that_is_a_file_or_unwritable_is_exit_2_before_flying(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("x")
    code = main(["fly", "--scenario", "head_on", "--out", str(target), "--duration", "0.1"])
    err = capsys.readouterr().err
    assert code == 2 and "exists and is not a folder" in err and "Traceback" not in err
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    out = locked
    try:
        if os.access(locked, os.W_OK):  # running as root: permissions do not stop writes, but
            out = Path("/sys/tcbf_drake_out_test")  # a read-only file system does (sysfs)
            try:
                out.mkdir()
            except OSError:
                pass
            else:
                out.rmdir()
                pytest.skip("this user can write to a read-only folder and to /sys")
        code = main(["fly", "--scenario", "head_on", "--out", str(out / "o")])
        err = capsys.readouterr().err
        assert code == 2 and "cannot write to" in err
    finally:
        locked.chmod(0o700)


def test_long_value_is_cut_in_messages():
    from tcbf_drake.messages import show

    assert show("x" * 10) == repr("x" * 10)
    cut = show("x" * 10_000)
    assert len(cut) <= 200 and cut.endswith("(10002 chars)")


def test_cli_missing_scenario_file(capsys, tmp_path):
    code = main(["fly", "--scenario", str(tmp_path / "nope.yaml"), "--out", str(tmp_path)])
    assert code == 2
    assert "not found" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--help"], ["fly", "--help"]])
def test_cli_help(capsys, argv):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "usage: tcbf-drake" in out
    if argv[0] == "fly":
        for option in ("--scenario", "--out", "--no-filter", "--duration", "--controller"):
            assert option in out
        flat = " ".join(out.split())
        for name in ("forest_demo", "head_on", "straight_wall"):  # the shipped scenarios
            assert name in flat


def test_cli_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.startswith(f"tcbf-drake {__version__} (Drake ")


def test_cli_without_command_is_a_usage_error(capsys):
    assert main([]) == 2
    assert "fly" in capsys.readouterr().err


def test_cli_unknown_option_is_usage_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["fly", "--bogus"])
    assert info.value.code == 2
    assert "--bogus" in capsys.readouterr().err


def test_sections_are_the_config_classes(tmp_path):
    """One definition per field: each library config's fields are its section's YAML keys,
    with the same defaults, and a value in the file reaches the config object."""
    import dataclasses

    from tcbf_drake.core.instances import TransferGains
    from tcbf_drake.nominal.minsnap import MinimumSnapConfig
    from tcbf_drake.nominal.planner import PlannerConfig
    from tcbf_drake.nominal.se3 import SE3Gains
    from tcbf_drake.safety.filter import FilterConfig
    from tcbf_drake.scenario import FilterSection, GainsSection, PlannerSection

    for section, configs in (
        (GainsSection, (TransferGains, SE3Gains)),
        (FilterSection, (FilterConfig,)),
        (PlannerSection, (PlannerConfig, MinimumSnapConfig)),
    ):
        keys = {f.name: f.default for f in dataclasses.fields(section)}
        for config in configs:
            for f in dataclasses.fields(config):
                assert keys[f.name] == f.default, (section.__name__, f.name)
    text = (
        "name: cfg\nbounds: {lower: [0, 0, 0], upper: [10, 10, 4]}\nstart: [1, 5, 2]\n"
        "goal: [9, 5, 2]\nobstacles: []\nfilter: {residual_tol: 1.0e-7, prune_rows: false}\n"
        "planner: {goal_bias: 0.2, simplify: false}\ngains: {k_Omega: 30.0}\n"
    )
    s = load_scenario(write(tmp_path, text))
    assert s.filter.config().residual_tol == 1e-7 and s.filter.config().prune_rows is False
    assert s.planner.planner().goal_bias == 0.2 and s.planner.planner().simplify is False
    assert s.gains.se3().k_Omega == 30.0
    bad = text.replace("goal_bias: 0.2", "goal_bias: 1.5")
    with pytest.raises(ScenarioError, match="planner.goal_bias"):
        load_scenario(write(tmp_path, bad))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["fly", "--scenario", ""], r"scenario: expected a path or a shipped name, got an empty"),
        (["fly", "--disturbance", "monitor=maybe"], r"disturbances\.monitor: cannot parse 'maybe'"),
        (["fly", "--disturbance", "wind=3"], r"'wind' is a section"),
        (
            ["certify", "--formulation", "braking", "--samples", "1000000000"],
            r"samples must be an integer >= 1 and at most 10000000, got 1000000000",
        ),
    ],
)
def test_inputs_that_used_to_pass_silently_are_refused(tmp_path, capsys, argv, message):
    """Issue 28, item 6: an empty scenario name flew the default, ``maybe`` read as false, a
    section name as a key and 10⁹ certify samples gave tracebacks; now exit 2, one line."""
    if argv[0] == "fly":
        argv = [*argv, "--out", str(tmp_path / "o"), "--duration", "0.1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and "Traceback" not in err and len(err) < 500
    assert not (tmp_path / "o").exists()
