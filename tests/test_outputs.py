"""Output folders that never claim more than they hold (:mod:`tcbf_drake.outputs`, and
``tcbf-drake fly`` over it): atomic files, a lock per folder, no symlink followed, and a disk
full or a Ctrl-C while the outputs are written ends with one line, a non-zero exit and a
metrics.json that says ``"complete": false``."""

import errno
import json
import os

import numpy as np
import pytest
from pd_controller import CascadedPd

from tcbf_drake import outputs
from tcbf_drake.cli import main

FLY = ["fly", "--scenario", "head_on", "--duration", "0.3"]


# --- write_atomic -----------------------------------------------------------------------------


def test_write_atomic_writes_and_replaces(tmp_path):
    p = tmp_path / "a.txt"
    outputs.write_atomic(p, "one")
    outputs.write_atomic(p, b"two")
    assert p.read_text() == "two"
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]  # no temporary left


def test_write_atomic_replaces_a_planted_symlink_without_following_it(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "out").mkdir()
    link = tmp_path / "out" / "metrics.json"
    link.symlink_to(victim)
    outputs.write_atomic(link, "{}")
    assert victim.read_text() == "precious"
    assert not link.is_symlink() and link.read_text() == "{}"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    p = tmp_path / "a.txt"
    outputs.write_atomic(p, "old")

    def full(fd, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(outputs.os, "write", full)
    with pytest.raises(OSError) as e:
        outputs.write_atomic(p, "new" * 1000)
    assert e.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]


# --- FolderLock -------------------------------------------------------------------------------


def test_the_lock_is_exclusive_and_released(tmp_path):
    with outputs.FolderLock(tmp_path):
        with pytest.raises(outputs.OutputError, match="being written by another"):
            outputs.FolderLock(tmp_path).acquire()
    outputs.FolderLock(tmp_path).acquire().release()  # free again
    assert outputs.contents(tmp_path) == []


def test_a_symlinked_lock_file_is_refused(tmp_path):
    (tmp_path / "elsewhere").write_text("")
    (tmp_path / outputs.LOCK_NAME).symlink_to(tmp_path / "elsewhere")
    with pytest.raises(outputs.OutputError, match="symlink"):
        outputs.FolderLock(tmp_path).acquire()


# --- tcbf-drake fly ---------------------------------------------------------------------------


def _metrics(out):
    return json.loads((out / "metrics.json").read_text())


def test_a_second_fly_on_a_folder_in_use_exits_2_and_touches_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "theirs.txt").write_text("the other run's file")
    with outputs.FolderLock(out):  # another run is writing there
        code = main([*FLY, "--out", str(out), "--overwrite"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and "being written by another" in err
    assert len(err.strip().splitlines()) == 1
    assert (out / "theirs.txt").read_text() == "the other run's file"


def test_overwrite_refuses_a_symlinked_out(tmp_path, capsys):
    target = tmp_path / "target"
    target.mkdir()
    (target / "keep.txt").write_text("mine")
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)
    code = main([*FLY, "--out", str(link), "--overwrite"])
    err = capsys.readouterr().err
    assert code == 2 and "symlink" in err and "Traceback" not in err
    assert (target / "keep.txt").read_text() == "mine"


@pytest.fixture
def planted(tmp_path, monkeypatch):
    """While the flight's outputs are written, symlinks are planted at the names still to be
    written, pointing at files outside the folder."""
    from tcbf_drake import flight

    out = tmp_path / "out"
    victims = {}
    real = flight.write_signals

    def plant_then_write(path, runs):
        for name in ("metrics.json", "replay.html", "inputs.png"):
            v = tmp_path / f"victim_{name}"
            v.write_text("precious")
            victims[name] = v
            target = out / name
            if target.exists() or target.is_symlink():
                target.unlink()
            target.symlink_to(v)
        real(path, runs)

    monkeypatch.setattr(flight, "write_signals", plant_then_write)
    return out, victims


def test_fly_never_follows_a_symlink_planted_in_its_folder(planted, capsys):
    out, victims = planted
    assert main([*FLY, "--out", str(out)]) == 0
    for name, victim in victims.items():
        assert victim.read_text() == "precious", name
        assert not (out / name).is_symlink(), name
    assert _metrics(out)["complete"] is True


@pytest.mark.parametrize(
    "fault, code, words",
    [
        (OSError(errno.ENOSPC, "No space left on device"), 1, "No space left on device"),
        (KeyboardInterrupt(), 130, "interrupted while writing"),
    ],
    ids=["disk_full", "sigint"],
)
def test_a_fault_while_writing_ends_in_one_line_and_an_incomplete_folder(
    tmp_path, monkeypatch, capsys, fault, code, words
):
    from tcbf_drake import flight

    def broken(*args, **kwargs):
        raise fault

    monkeypatch.setattr(flight, "write_signals", broken)
    out = tmp_path / "out"
    assert main([*FLY, "--out", str(out)]) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err and words in err
    assert len([ln for ln in err.splitlines() if "error" in ln or "interrupted" in ln]) == 1
    doc = _metrics(out)
    assert doc["complete"] is False and doc["outputs_missing"]
    assert "signals.npz" in doc["outputs_missing"]
    assert not [p for p in os.listdir(out) if p.endswith(".tmp")]


def test_a_complete_folder_lists_nothing_missing(tmp_path):
    out = tmp_path / "out"
    assert main([*FLY, "--out", str(out)]) == 0
    doc = _metrics(out)
    assert doc["complete"] is True and doc["outputs_missing"] == []
    assert {"signals.npz", "replay.html", "inputs.png"} <= set(os.listdir(out))


# --- a filter that did not filter is not a success ----------------------------------------------


class _AbsurdThrust(CascadedPd):
    """A broken nominal controller (README's contract: ports ``state``, ``reference``,
    ``u_nom``) that asks for 10⁶ N on every tick: the filter replaces it by a safe input and
    reports every tick as a fallback."""

    def compute(self, x, r):
        return np.array([1e6, 0.0, 0.0, 0.0])


def test_a_filter_that_fell_back_on_most_ticks_exits_3_and_says_why(tmp_path, capsys):
    from tcbf_drake import builder, flight

    builder.register_controller("absurd_thrust", lambda params, scenario: _AbsurdThrust(params))
    try:
        out = tmp_path / "out"
        code = main([*FLY, "--controller", "absurd_thrust", "--out", str(out)])
    finally:
        builder.CONTROLLERS.pop("absurd_thrust")
    err = capsys.readouterr().err
    assert code == flight.EXIT_FILTER_FELL_BACK == 3
    assert "the filter fell back on" in err and "Traceback" not in err
    doc = _metrics(out)
    assert doc["complete"] is True  # the outputs are whole; the exit code carries the failure
    assert doc["filtered"]["qp_failures"] > 0.5 * 150  # most of the 0.3 s at 500 Hz
