"""CLI conventions of ``tcbf-drake``: results on stdout and progress on stderr, the meshcat URL
only with ``--serve``, exit codes (2 for a missing command or a non-empty ``--out``, 130 for
Ctrl-C), ``--overwrite``, ``--version``, strict metrics.json with provenance, and signals.npz
with names and units."""

import json

import numpy as np
import pytest

from tcbf_drake import flight
from tcbf_drake.cli import main

pytestmark = pytest.mark.slow


def strict_json(text):
    def reject(token):
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(text, parse_constant=reject)


def fly_args(out, *extra, duration="1.5"):
    return ["fly", "--scenario", "head_on", "--duration", duration, "--out", str(out), *extra]


def test_missing_command_exits_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert "a command is required" in err and "usage:" in err


def test_version_names_drake(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("tcbf-drake ") and "Drake 1." in out and "OMPL" in out


def test_results_on_stdout_progress_on_stderr_no_meshcat_url(tmp_path, capfd):
    out = tmp_path / "o"
    assert main(fly_args(out)) == 0
    cap = capfd.readouterr()
    assert "min_clearance_true" in cap.out and f"wrote {out}/" in cap.out
    assert "[tcbf-drake]" not in cap.out  # no progress in the results
    assert "planning" in cap.err and "flying filtered" in cap.err
    assert "1.50 / 1.50 s simulated" in cap.err  # the simulator's monitor reached the end
    assert "Meshcat listening" not in cap.err + cap.out and "http://" not in cap.err + cap.out
    doc = strict_json((out / "metrics.json").read_text())
    # the only non-finite value: the nominal flight has no filter, so no kept barrier
    assert doc["complete"] is True
    assert doc["notes"] == ["nominal.min_kept_barrier was nan (written as null)"]
    prov = doc["provenance"]
    assert prov["drake"].startswith("1.") and prov["numpy"] == np.__version__
    assert prov["ompl"] and prov["tcbf_drake"] and isinstance(prov["seed"], int)
    assert prov["formulation"] == doc["formulation"] == "braking"  # the default
    assert "name: head_on" in prov["scenario_yaml"]
    assert doc["filtered"]["complete"] is True and doc["nominal"]["complete"] is True
    with np.load(out / "signals.npz") as z:
        table = json.loads(str(z["signals.json"]))
        assert table["u_applied"][0] == "N, N m" and "state" in table
        assert z["filtered/state"].shape[0] == 18


def test_a_non_empty_out_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "stale.txt").write_text("from an earlier run")
    (out / "sub").mkdir()
    (out / "sub" / "old.png").write_text("x")
    assert main(fly_args(out, duration="0.5")) == 2
    err = capsys.readouterr().err
    assert "exists and is not empty" in err and "--overwrite" in err
    assert (out / "stale.txt").exists()  # nothing touched
    assert main(fly_args(out, "--overwrite", duration="0.5")) == 0
    assert not (out / "stale.txt").exists() and not (out / "sub").exists()
    assert (out / "metrics.json").exists()


def test_overwrite_refuses_the_working_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("mine")
    assert main(fly_args(tmp_path, "--overwrite", duration="0.5")) == 2
    assert "refusing to clear" in capsys.readouterr().err
    assert (tmp_path / "keep.txt").read_text() == "mine"


def test_ctrl_c_writes_what_was_flown_and_exits_130(tmp_path, monkeypatch, capsys):
    """A KeyboardInterrupt 1 s into the filtered flight (raised from the progress monitor,
    where a real Ctrl-C lands too: in Python code run by the simulator)."""
    real = flight.Progress.flight
    state = {"filtered": False}
    real_call = flight.Progress.__call__

    def call(self, message):
        state["filtered"] = state["filtered"] or "filtered" in message
        real_call(self, message)

    def tick(self, t, duration):
        if state["filtered"] and t > 1.0:
            raise KeyboardInterrupt
        real(self, t, duration)

    monkeypatch.setattr(flight.Progress, "__call__", call)
    monkeypatch.setattr(flight.Progress, "flight", tick)
    out = tmp_path / "o"
    assert main(fly_args(out, duration="3")) == flight.EXIT_INTERRUPTED
    cap = capsys.readouterr()
    assert "INCOMPLETE" in cap.out and "interrupted" in cap.err
    doc = strict_json((out / "metrics.json").read_text())
    assert doc["complete"] is False
    assert doc["nominal"]["complete"] is True and doc["nominal"]["sim_time"] == pytest.approx(3.0)
    assert doc["filtered"]["complete"] is False
    assert 1.0 <= doc["filtered"]["sim_time"] < 1.1
    assert (out / "replay.html").exists() and (out / "signals.npz").exists()


def test_ctrl_c_in_the_nominal_flight_says_there_is_no_replay(tmp_path, monkeypatch, capsys):
    """Interrupted before the filtered flight: the line after the summary names the files that
    were written, and says there is no replay (it used to list replay.html, never written)."""
    real = flight.Progress.flight

    def tick(self, t, duration):
        if t > 0.5:
            raise KeyboardInterrupt
        real(self, t, duration)

    monkeypatch.setattr(flight.Progress, "flight", tick)
    out = tmp_path / "o"
    assert main(fly_args(out, duration="3")) == flight.EXIT_INTERRUPTED
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("wrote "))
    assert "no replay" in line and "replay.html" not in line and "INCOMPLETE" in line
    assert not (out / "replay.html").exists() and (out / "signals.npz").exists()
    doc = strict_json((out / "metrics.json").read_text())
    assert doc["complete"] is False and "filtered" not in doc
    written = line[line.index("(") + 1 :].split(")")[0].split(", ")
    for name in written:
        if name.endswith((".json", ".npz", ".png", ".html")):
            assert (out / name).is_file(), name
