"""Every error a command prints is one line of at most ``MESSAGE_LIMIT`` characters, however
long the value it quotes (issue 28): a 900 KB string where a list is expected, a 100 KB
option value, a count in exponent form, a velocity out of range, a lost scheduler."""

import pytest

from tcbf_drake.cli import main
from tcbf_drake.messages import MESSAGE_LIMIT

HUGE = "x" * 900_000

SCENARIO = """\
name: long_values
bounds: {{lower: [0, 0, 0], upper: [10, 10, 4]}}
start: {start}
goal: [9.0, 5.0, 2.0]
obstacles:
  - {{center: [5.0, 5.0, 2.0], radius: 1.0, velocity: {velocity}}}
"""


def _error(capsys, argv):
    code = main(argv) if argv[0] != "certify" else _exit_code(argv)
    err = capsys.readouterr().err.strip()
    return code, err


def _exit_code(argv):
    try:
        return main(argv)
    except SystemExit as e:  # argparse's own errors
        return e.code


def _scenario(tmp_path, start="[1.0, 5.0, 2.0]", velocity="[0, 0, 0]"):
    path = tmp_path / "long_values.yaml"
    path.write_text(SCENARIO.format(start=start, velocity=velocity))
    return str(path)


def _one_short_line(err):
    lines = [x for x in err.splitlines() if "error:" in x]
    assert len(lines) == 1, err[:500]
    assert len(lines[0]) <= MESSAGE_LIMIT + 120, len(lines[0])
    return lines[0]


def test_a_900_kb_string_is_cut_in_the_message(tmp_path, capsys):
    code, err = _error(capsys, ["fly", "--scenario", _scenario(tmp_path, start=HUGE),
                                "--out", str(tmp_path / "o")])  # fmt: skip
    assert code == 2
    line = _one_short_line(err)
    assert "start: expected a list" in line and "(900002 chars)" in line  # the repr, cut


@pytest.mark.parametrize("spec", [f"bound={'9' * 100_000}", f"{'k' * 100_000}=1"])
def test_a_long_disturbance_option_is_cut(tmp_path, capsys, spec):
    code, err = _error(capsys, ["fly", "--scenario", "head_on", "--disturbance", spec,
                                "--out", str(tmp_path / "o")])  # fmt: skip
    assert code == 2
    _one_short_line(err)


def test_a_long_campaign_parameter_is_cut(tmp_path, capsys):
    param = f"gains.k_b1={'z' * 100_000}"
    code, err = _error(capsys, ["campaign", "--worlds", "1", "--param", param,
                                "--out", str(tmp_path / "c")])  # fmt: skip
    assert code == 2
    assert "cannot parse" in _one_short_line(err)


def test_a_count_in_exponent_form_is_range_checked_in_one_line(capsys):
    code, err = _error(capsys, ["certify", "--scenario", "head_on", "--formulation", "braking",
                                "--samples", "1e9"])  # fmt: skip
    assert code == 2
    line = _one_short_line(err)
    assert "usage:" not in err and "10000000" in line  # the limit, not "invalid int value"
    code, err = _error(capsys, ["certify", "--scenario", "head_on", "--formulation", "braking",
                                "--samples", "2.5"])  # fmt: skip
    assert code == 2 and "usage:" not in err and "see tcbf-drake certify --help" in err


def test_a_velocity_out_of_range_is_named_in_m_per_s(tmp_path, capsys):
    code, err = _error(capsys, ["fly", "--scenario", _scenario(tmp_path, velocity="[0, 1e160, 0]"),
                                "--out", str(tmp_path / "o")])  # fmt: skip
    assert code == 2
    assert "velocity: every entry must be within ±1000 m/s" in _one_short_line(err)


def test_a_lost_scheduler_is_said_before_any_world_is_written(tmp_path):
    from tcbf_drake.campaign import execution as E

    out = tmp_path / "c"
    with pytest.raises(E.CampaignError, match="cannot connect"):
        E.run_campaign(3, 1, out, scheduler="tcp://127.0.0.1:1", progress=lambda *a: None)
    assert not (out / "worlds").exists()
