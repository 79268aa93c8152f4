"""Safety campaigns: random worlds, Dask execution, resume, worker death, report."""

import csv
import os

import numpy as np
import pytest

from tcbf_drake import campaign as C
from tcbf_drake.builder import plan_nominal
from tcbf_drake.cli import main
from tcbf_drake.nominal.planner import segment_sphere_clearance
from tcbf_drake.scenario import ScenarioError, load_scenario

TIMING = {"wall_time", "real_time_factor", "attempt_pid"}


def test_same_seed_same_worlds_and_valid_yaml(tmp_path):
    a = C.random_world(7, 3).to_yaml()
    assert a == C.random_world(7, 3).to_yaml()
    assert a != C.random_world(8, 3).to_yaml()
    assert a != C.random_world(7, 4).to_yaml()
    path = tmp_path / "w.yaml"
    path.write_text(a)
    s = load_scenario(path)  # what `tcbf-drake fly --scenario` reads
    assert s.name == "world_0003" and 6 <= len(s.obstacles) <= 14
    for o in s.obstacles:
        assert 0.4 <= o.radius <= 1.0


@pytest.mark.parametrize("index", range(4))
def test_worlds_have_a_free_path_that_rrt_star_finds(index):
    s = C.random_world(11, index)
    params = s.vehicle_params()
    plan = plan_nominal(s)
    for a, b in zip(plan.waypoints[:-1], plan.waypoints[1:], strict=True):
        assert np.all(segment_sphere_clearance(a, b, s.centers, s.planner_radii(params)) > 0)


def test_param_parsing_and_errors():
    combos = C.parse_params(["gains.k_b1=1,2", "filter.margin=0.1"])
    assert combos == [
        {"gains.k_b1": "1", "filter.margin": "0.1"},
        {"gains.k_b1": "2", "filter.margin": "0.1"},
    ]
    s = C.random_world(0, 0)
    C.set_param(s, "gains.k_b1", "2.5")
    assert s.gains.k_b1 == 2.5
    with pytest.raises(ScenarioError, match="unknown field 'nope'"):
        C.set_param(s, "gains.nope", "1")
    with pytest.raises(ScenarioError, match="cannot parse 'abc'"):
        C.set_param(s, "gains.k_b1", "abc")
    with pytest.raises(ScenarioError, match="expected NAME=V1"):
        C.parse_params(["k_b1"])


def test_wilson_interval_known_values():
    lo, hi = C.wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = C.wilson_interval(5, 10)
    assert (lo, hi) == (pytest.approx(0.2366, abs=1e-4), pytest.approx(0.7634, abs=1e-4))


def test_cli_rejects_bad_param(tmp_path, capsys):
    code = main(["campaign", "--worlds", "1", "--param", "gains.bogus=1", "--out", str(tmp_path)])
    assert code == 2
    assert "bogus" in capsys.readouterr().err


@pytest.fixture(scope="module")
def client():
    import dask
    from distributed import Client, LocalCluster

    dask.config.set({"distributed.scheduler.allowed-failures": 1})
    dask.config.set({"distributed.worker.daemon": False})  # as make_cluster_client sets it
    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address="127.0.0.1:0",
        silence_logs=40,
    )
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_tiny_campaign_resume_and_determinism(tmp_path, client):
    out = tmp_path / "camp"
    seen = []
    csv_path = C.run_campaign(
        2,
        5,
        out,
        duration=4.0,
        client=client,
        progress=lambda done, total, skipped: seen.append((done, total, skipped)),
    )
    rows = _rows(csv_path)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert {r["mode"] for r in rows} == {"nominal", "filtered"}
    assert seen[-1] == (4, 4, 0)
    # interrupt: lose the last row, then rerun: only that flight is flown again
    lost = rows[-1]
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=C.FIELDS)
        w.writeheader()
        w.writerows(rows[:-1])
    seen.clear()
    C.run_campaign(
        2,
        5,
        out,
        duration=4.0,
        client=client,
        progress=lambda done, total, skipped: seen.append((done, total, skipped)),
    )
    assert seen[-1] == (1, 1, 3)
    again = _rows(csv_path)
    assert [r["key"] for r in again[:-1]] == [r["key"] for r in rows[:-1]]
    redo = again[-1]
    assert redo["key"] == lost["key"]
    for k in C.FIELDS:  # same seed, same flight: same row up to timing
        if k not in TIMING:
            assert redo[k] == lost[k], k
    report = C.summarize(csv_path)
    assert "collision rate (95% CI)" in report and (out / "report.md").is_file()
    assert (out / "campaign_distributions.png").is_file()
    # the flights' colours of every other figure: nominal orange, filtered purple (alpha 0.5)
    import matplotlib.image as mpimg

    rgb = (mpimg.imread(out / "campaign_distributions.png")[..., :3] * 255).astype(int)

    def pixels_near(colour, tol=12):
        return int(np.sum(np.all(np.abs(rgb - np.array(colour)) <= tol, axis=-1)))

    assert pixels_near((255, 191, 134)) > 200, "no orange (nominal) bars"  # tab:orange, α 0.5
    assert pixels_near((191, 127, 191)) > 200, "no purple (filtered) bars"  # purple, α 0.5
    # a rerun of a complete campaign flies nothing
    seen.clear()
    C.run_campaign(
        2,
        5,
        out,
        duration=4.0,
        client=client,
        progress=lambda done, total, skipped: seen.append((done, total, skipped)),
    )
    assert seen == [(0, 0, 4)]


@pytest.mark.slow
def test_killed_worker_loses_no_flight(tmp_path):
    """A worker dies mid-flight on a two-worker LocalCluster: the flight is retried on a
    fresh worker and recorded; nothing is dropped."""
    import dask
    from distributed import Client, LocalCluster

    marker = tmp_path / "killed.pid"
    os.environ["TCBF_CAMPAIGN_TEST_KILL"] = f"{marker}::world_0001/filtered"
    try:
        dask.config.set({"distributed.scheduler.allowed-failures": 1})
        dask.config.set({"distributed.worker.daemon": False})  # as make_cluster_client sets it
        cluster = LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=50,
        )
        with Client(cluster) as c:
            csv_path = C.run_campaign(
                2, 9, tmp_path / "camp", duration=3.0, client=c, progress=lambda *a: None
            )
        cluster.close()
    finally:
        del os.environ["TCBF_CAMPAIGN_TEST_KILL"]
    assert marker.is_file(), "the test hook did not kill a worker"
    rows = _rows(csv_path)
    assert len(rows) == 4
    killed = [r for r in rows if r["world"] == "world_0001" and r["mode"] == "filtered"]
    assert len(killed) == 1 and killed[0]["status"] == "ok"
    assert killed[0]["attempt_pid"] != marker.read_text()
    # the flying child of the killed worker exits with it (no orphan holds the pipes open)
    assert_no_flying_child_outlives_its_worker([r["attempt_pid"] for r in rows])


def test_run_keys_are_the_metrics_and_results_columns():
    from tcbf_drake.flight import RUN_KEYS, fly

    result, _ = fly(load_scenario("overhang"), duration=1.0)
    assert result.metrics.names() == RUN_KEYS
    assert set(RUN_KEYS) - {"filtered"} <= set(C.FIELDS)


def test_formulation_and_planner_options_become_recorded_params(tmp_path, capsys):
    import argparse

    from tcbf_drake.campaign import campaign_params, parse_params, run_flight

    args = argparse.Namespace(
        param=["gains.k_b1=1,2"], formulation="paper,acceleration", planner="straight"
    )
    params = campaign_params(args)
    combos = parse_params(params)
    assert len(combos) == 4
    assert {c["filter.formulation"] for c in combos} == {"paper", "acceleration"}
    assert all(c["planner.algorithm"] == "straight" for c in combos)
    code = main(["campaign", "--worlds", "1", "--formulation", "banana", "--out", str(tmp_path)])
    assert code == 2 and "valid names are" in capsys.readouterr().err
    # a straight-planner flight of a random world flies the segment start → goal
    world = C.random_world(2026, 3)
    m = run_flight(
        world.to_yaml(),
        "world_0003",
        "filtered",
        {"planner.algorithm": "straight", "filter.formulation": "paper"},
        2.0,
    )
    assert m["sim_time"] == pytest.approx(2.0, abs=0.01)


@pytest.mark.slow
def test_torn_line_and_garbled_cell_never_double_count(tmp_path, client, capsys):
    """Issue 17: a torn last line (a write cut off by a kill) is dropped and its flight flown
    again, never glued to the next row; a cell that cannot be parsed marks its row missing
    with a warning (the report is still written, the rerun flies it again)."""
    out = tmp_path / "camp"
    csv_path = C.run_campaign(1, 9, out, duration=3.0, client=client, progress=lambda *a: None)
    rows = _rows(csv_path)
    assert len(rows) == 2
    text = csv_path.read_text()
    csv_path.write_text(text[: len(text) - 40])  # the last row loses its end
    seen = []
    C.run_campaign(1, 9, out, duration=3.0, client=client, progress=lambda *a: seen.append(a))
    assert seen[-1] == (1, 1, 1)  # the torn flight, and only it, flown again
    again = _rows(csv_path)
    assert len(again) == 2 and {r["key"] for r in again} == {r["key"] for r in rows}
    assert all(len(r) == len(C.FIELDS) and None not in r for r in again)
    assert "dropped a torn last line" in capsys.readouterr().err
    # a garbled number: the report skips the row with a warning instead of crashing
    garbled = csv_path.read_text().replace(again[0]["min_clearance_true"], "not-a-number", 1)
    csv_path.write_text(garbled)
    assert not (out / "report.md").exists()
    report = C.summarize(csv_path)
    assert (out / "report.md").is_file() and "| 1 |" in report
    assert "cannot be parsed" in capsys.readouterr().err
    seen.clear()
    C.run_campaign(1, 9, out, duration=3.0, client=client, progress=lambda *a: seen.append(a))
    assert seen[-1] == (1, 1, 1)
    assert len(C.read_rows(csv_path)) == 2


def test_dashboard_listens_on_localhost_only():
    import inspect

    src = inspect.getsource(C.make_cluster_client)
    assert 'dashboard_address="127.0.0.1:0"' in src


def test_ctrl_c_ends_cleanly_and_says_how_to_resume(tmp_path, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(C.execution, "run_campaign", interrupted)
    code = main(["campaign", "--worlds", "1", "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert code == 130 and "Traceback" not in err
    assert "interrupted" in err and "run the same command again to resume" in err


def test_a_worker_is_recycled_after_n_flights_and_loses_none(tmp_path):
    """pydrake keeps every diagram a process builds, so campaign workers are replaced by fresh
    processes after ``recycle_after`` flights (no flight lost, none flown twice), and none
    outlives its worker."""
    c, cluster = C.make_cluster_client(1, None)  # the campaign's own cluster, one worker
    try:
        csv_path = C.run_campaign(
            3, 11, tmp_path / "c", duration=1.0, client=c, recycle_after=2,
            progress=lambda *a: None,
        )  # fmt: skip
    finally:
        c.close()
        cluster.close()
    rows = _rows(csv_path)
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows), rows
    assert len({r["key"] for r in rows}) == 6
    pids = [r["attempt_pid"] for r in rows]
    assert len(set(pids)) == 3, pids  # one fresh process per two flights
    assert all(pids.count(p) == 2 for p in set(pids)), pids
    assert_no_flying_child_outlives_its_worker(pids)


def assert_no_flying_child_outlives_its_worker(pids, wait_s=10.0):
    import time

    import psutil

    t0 = time.monotonic()
    alive = set(pids)
    while alive and time.monotonic() - t0 < wait_s:
        alive = {p for p in alive if psutil.pid_exists(int(p))}
        time.sleep(0.2)
    assert not alive, f"orphaned flying processes: {sorted(alive)}"


def test_the_report_has_the_columns_of_the_docs_tables(tmp_path):
    """Issue 27: the report counts what README's and the docs' tables count: ground
    contacts, flights with slack, flights with a QP failure, the lowest true and inflated
    clearances, beside the rates; computed here from four hand-made rows."""
    from tcbf_drake.campaign import execution as E
    from tcbf_drake.campaign.report import REPORT_COLUMNS
    from tcbf_drake.metrics import FlightMetrics

    def metrics(**kw):
        m = {k: 0.0 for k in FlightMetrics.names()}
        m.update(safe=True, unsafe_reason="", collided=False, reached_goal=True, filtered=True,
                 out_of_bounds=False, below_ground=False, min_clearance_true=0.2,
                 min_clearance_inflated=0.1, real_time_factor=20.0)  # fmt: skip
        m.update(kw)
        return FlightMetrics(**m).as_dict()

    rows = [
        metrics(),
        metrics(slack_ticks=4, min_clearance_inflated=-0.02),
        metrics(qp_failures=2, reached_goal=False),
        metrics(safe=False, unsafe_reason="ground", min_clearance_true=0.05),
    ]
    csv_path = tmp_path / "results.csv"
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=E.FIELDS)
        w.writeheader()
        for i, m in enumerate(rows):
            w.writerow(E._row(f"1/{i}/{{}}/filtered", f"world_{i:04d}", 1, {}, "filtered", m))
    report = C.summarize(csv_path, tmp_path)
    header = next(line for line in report.splitlines() if line.startswith("| unsafe rate"))
    assert [c.strip() for c in header.strip("|").split("|")] == list(REPORT_COLUMNS)
    row = next(line for line in report.splitlines() if "| filtered |" in line)
    cells = dict(zip(REPORT_COLUMNS, [c.strip() for c in row.strip("|").split("|")], strict=True))
    assert cells["flights"] == "4" and cells["unsafe"] == "1" and cells["ground contacts"] == "1"
    assert cells["slack flights"] == "1" and cells["QP-failure flights"] == "1"
    assert cells["reached goal"] == "3/4"
    assert cells["min true clearance [m]"] == "+0.050"
    assert cells["min inflated clearance [m]"] == "-0.020"
