"""One safe YAML path (issue 28): size caps, a nesting limit in linear time and alias refusal,
before any parser builds anything, for scenario files and the vehicle files they name."""

import dataclasses

import pytest

import tcbf_drake.quadrotor.params as params_module
from tcbf_drake.quadrotor.params import MAX_VEHICLE_BYTES, load_vehicle
from tcbf_drake.resources import default_vehicle_file, scenarios_dir
from tcbf_drake.scenario import ScenarioError, load_scenario
from tcbf_drake.yamlcheck import MAX_DEPTH, UnsafeYamlError, check_yaml_file, nesting_depth


def _scenario_naming(tmp_path, vehicle_file):
    text = (scenarios_dir() / "head_on.yaml").read_text()
    path = tmp_path / "s.yaml"
    path.write_text(text + f"\nvehicle: {{file: {vehicle_file}}}\n")
    return load_scenario(path)


@pytest.mark.parametrize(
    "text, depth",
    [
        ("a: 1\n", 1),
        ("a:\n  b:\n    c: [1, {d: 2}]\n", 5),
        ("- - - x\n", 4),
        ("a: '[[[[[['\n", 1),  # inside quotes: text, not nesting
        ('a: "[[[[\\"[["\n', 1),
        ("a: 1  # [[[[[[\n", 1),  # a comment
        ("a: [[[\n  ]]]\n", 4),  # a flow collection over two lines
    ],
)
def test_nesting_depth_of_small_documents(text, depth):
    assert nesting_depth(text)[0] == depth


def test_every_shipped_scenario_is_well_inside_the_limit():
    for path in scenarios_dir().glob("*.yaml"):
        assert nesting_depth(path.read_text())[0] <= 8, path.name
    assert nesting_depth(default_vehicle_file().read_text())[0] <= 4


def test_deep_flow_nesting_is_refused_without_tokenizing(tmp_path, monkeypatch):
    """160 KB of ``[[[…`` took PyYAML's tokenizer 268 s (quadratic in the depth): refused by
    the linear pass, and the tokenizer is never called."""
    import yaml

    path = tmp_path / "deep.yaml"
    path.write_text("a: " + "[" * 80_000 + "]" * 80_000)

    def no_scan(*a, **k):
        raise AssertionError("yaml.scan must not run on a file that is too deep")

    monkeypatch.setattr(yaml, "scan", no_scan)
    with pytest.raises(UnsafeYamlError, match=rf"at most {MAX_DEPTH} levels.*line 1") as info:
        check_yaml_file(path, max_bytes=10**6)
    assert len(str(info.value)) < 300
    with pytest.raises(ScenarioError, match="nests at most"):
        load_scenario(path)


def test_a_nesting_at_the_limit_is_accepted(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("a: " + "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1) + "\n")
    assert check_yaml_file(path, max_bytes=10**6).startswith("a: [")
    path.write_text("a: " + "[" * MAX_DEPTH + "]" * MAX_DEPTH + "\n")
    with pytest.raises(UnsafeYamlError):
        check_yaml_file(path, max_bytes=10**6)


def test_a_vehicle_file_alias_bomb_is_refused(tmp_path):
    """The 1.6 KB vehicle file with 10⁸ leaves (82 s and 1.6 GB before): exit-2 error at once."""
    lines = [default_vehicle_file().read_text(), "bomb0: &b0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 8):
        lines.append(f"bomb{i}: &b{i} [" + ", ".join([f"*b{i - 1}"] * 10) + "]")
    vehicle = tmp_path / "bomb.yaml"
    vehicle.write_text("\n".join(lines) + "\n")
    with pytest.raises(ScenarioError, match=r"vehicle.*aliases are not accepted in a vehicle"):
        _scenario_naming(tmp_path, vehicle)  # the loader validates the vehicle


def test_an_oversized_vehicle_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    vehicle = tmp_path / "big.yaml"
    vehicle.write_text(default_vehicle_file().read_text() + "#" * (MAX_VEHICLE_BYTES + 1))
    read = []
    monkeypatch.setattr(params_module, "yaml_load", lambda **k: read.append(k))
    with pytest.raises(ScenarioError, match=rf"vehicle file is at most {MAX_VEHICLE_BYTES}"):
        _scenario_naming(tmp_path, vehicle)
    assert not read


def test_a_vehicle_file_is_parsed_once_per_content(tmp_path, monkeypatch):
    vehicle = tmp_path / "v.yaml"
    vehicle.write_text(default_vehicle_file().read_text())
    calls = []
    real = params_module.yaml_load
    monkeypatch.setattr(params_module, "yaml_load", lambda **k: calls.append(k) or real(**k))
    first = load_vehicle(vehicle)
    for _ in range(5):
        again = load_vehicle(vehicle)
    assert len(calls) == 1 and again == first
    again.inertia[0][0] = 1.0  # a caller's change does not leak into the cache
    assert load_vehicle(vehicle).inertia[0][0] == first.inertia[0][0]
    vehicle.write_text(default_vehicle_file().read_text().replace("0.500", "0.600"))
    assert load_vehicle(vehicle).mass == 0.6 and len(calls) == 2  # a new content: re-read
    assert dataclasses.asdict(load_vehicle(vehicle))["mass"] == 0.6
