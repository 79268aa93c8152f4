"""Campaign inputs (issue 28): every option in a documented range (exit 2, one line, before any
cluster starts), world files that carry their seed and generator and are verified before
reuse, and no folder that merges two seeds."""

import pytest

from tcbf_drake.campaign import execution as E
from tcbf_drake.cli import main


@pytest.mark.parametrize(
    "args, message",
    [
        (["--duration", "-1"], r"--duration: must be in \(0, 3600\] s, got -1"),
        (["--duration", "inf"], r"--duration.*got inf"),
        (["--duration", "nan"], r"--duration.*got nan"),
        (["--duration", "3601"], r"--duration.*got 3601"),
        (["--workers", "-1"], r"--workers: must be in \[1, 1024\], got -1"),
        (["--seed", "-1"], r"--seed: must be an integer in \[0, 2\^63\), got -1"),
        (["--seed", str(2**64)], r"--seed.*18446744073709551616"),
        (["--worlds", "1000000000"], r"--worlds: must be in \[1, 100000\]"),
        (["--scheduler", "not an address"], r"--scheduler: expected an address like tcp://"),
        (["--param", "disturbances.wind=3"], r"'wind' is a section.*gust_sigma"),
    ],
)
def test_bad_campaign_options_exit_2_before_anything_runs(
    tmp_path, capsys, monkeypatch, args, message
):
    def no_cluster(*a, **k):
        raise AssertionError("no cluster may start on bad input")

    monkeypatch.setattr(E, "make_cluster_client", no_cluster)
    argv = ["campaign", "--worlds", "1", "--out", str(tmp_path / "c"), *args]
    if "--worlds" in args:
        argv = ["campaign", "--out", str(tmp_path / "c"), *args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) < 500
    import re

    assert re.search(message, err), err
    assert not (tmp_path / "c" / "worlds").exists()


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "results"
    f.write_text("not a folder")
    assert main(["campaign", "--worlds", "1", "--out", str(f)]) == 2
    assert "--out: expected a folder" in capsys.readouterr().err
    assert f.read_text() == "not a folder"


def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    argv = ["campaign", "--worlds", "1", "--out", str(tmp_path / "c")]
    assert main([*argv, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "cannot connect" in err and "tcp://127.0.0.1:9" in err


def test_world_files_carry_seed_and_generator_and_are_reused_only_when_identical(tmp_path):
    path = tmp_path / "world_0003.yaml"
    E.ensure_world(path, 1, 3)
    text = path.read_text()
    head = f"# tcbf-drake campaign world: seed 1, index 3, generator {E.GENERATOR_VERSION}"
    assert text.startswith(head)
    mtime = path.stat().st_mtime_ns
    E.ensure_world(path, 1, 3)  # identical: reused, not rewritten
    assert path.stat().st_mtime_ns == mtime and path.read_text() == text


def test_a_folder_of_another_seed_is_refused(tmp_path):
    out = tmp_path / "camp"
    (out / "worlds").mkdir(parents=True)
    E.ensure_world(out / "worlds" / "world_0000.yaml", 1, 0)
    with pytest.raises(E.CampaignError, match=r"--seed 1, not 2.*another --out"):
        E.run_campaign(1, 2, out, client=object())
    assert "seed 1," in (out / "worlds" / "world_0000.yaml").read_text()


def test_results_of_another_seed_are_refused(tmp_path):
    out = tmp_path / "camp"
    out.mkdir()
    row = E._row("1/0/{}/nominal", "world_0000", 1, {}, "nominal", error="x")
    (out / "results.csv").write_text(",".join(E.FIELDS) + "\r\n" + E._line(row))
    with pytest.raises(E.CampaignError, match=r"results.csv: holds flights of --seed 1, not 2"):
        E.run_campaign(1, 2, out, client=object())


@pytest.mark.parametrize("damage", ["torn", "edited", "old"])
def test_a_torn_or_stale_world_file_is_regenerated(tmp_path, capsys, damage):
    path = tmp_path / "world_0000.yaml"
    good = E.world_text(4, 0)
    bad = {
        "torn": good[: len(good) // 2],
        "edited": good.replace("radius: ", "radius: 9", 1),
        "old": good.split("\n", 1)[1],  # the body without the header (an older campaign)
    }[damage]
    path.write_text(bad)
    E.ensure_world(path, 4, 0)
    assert path.read_text() == good
    assert "regenerated" in capsys.readouterr().err


def test_a_missing_extra_names_the_right_install_command(monkeypatch, tmp_path):
    import builtins

    real = builtins.__import__

    def no_dask(name, *a, **k):
        if name in ("dask", "distributed"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    hint = r"need Dask.*pip install (-c .* -e '.*\[campaign\]'|'tcbf-drake\[campaign\]')"
    with pytest.raises(E.CampaignError, match=hint):
        E.make_cluster_client(1, None)
    # run_campaign says it before it writes a world file or starts its progress line
    out = tmp_path / "c"
    printed = []
    with pytest.raises(E.CampaignError, match="need Dask"):
        E.run_campaign(2, 1, out, progress=lambda *a: printed.append(a))
    assert printed == [] and not (out / "worlds").exists()


def test_the_install_hint_fits_a_checkout_and_an_installed_package(tmp_path):
    checkout = tmp_path / "checkout"
    (checkout / "tcbf_drake").mkdir(parents=True)
    (checkout / "pyproject.toml").write_text("[project]\n")
    (checkout / "constraints.txt").write_text("numpy==2\n")
    assert E.install_hint(checkout) == (
        f"pip install -c '{checkout}/constraints.txt' -e '{checkout}[campaign]'"
    )
    site = tmp_path / "site-packages"
    (site / "tcbf_drake").mkdir(parents=True)
    assert E.install_hint(site) == "pip install 'tcbf-drake[campaign]'"


def test_a_local_clusters_scratch_space_is_inside_the_campaign_folder(tmp_path):
    """Dask's worker folders and its lock files go to ``OUT/.dask``, not ``/tmp`` (a campaign
    writes nothing outside ``--out``), and Dask's process-wide settings are left alone."""
    import dask

    before = dask.config.get("temporary-directory", None)
    client, cluster = E.make_cluster_client(1, None, tmp_path / "c")
    try:
        assert (tmp_path / "c" / ".dask").is_dir()
        assert dask.config.get("temporary-directory", None) == before
    finally:
        client.close()
        cluster.close()
