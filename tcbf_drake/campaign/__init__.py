"""Safety campaigns: Monte-Carlo flights over seeded random worlds, on Dask.

``tcbf-drake campaign --worlds N --seed S [--workers K] [--scheduler ADDRESS]
[--param NAME=V1,V2,...] --out DIR`` flies the nominal and the filtered flight on every world
(and every parameter combination) and appends one row per flight to ``DIR/results.csv`` as
each finishes, so a crash loses nothing and a rerun skips finished flights; then writes
``DIR/report.md`` and plots.

Random worlds (:func:`random_world`), with ``rng = numpy.random.default_rng([seed, index])``:

* box ``[0, 10] × [0, 10] × [0, 4]`` m; start ``(1, U(2, 8), U(1, 3))``, goal
  ``(9, U(2, 8), U(1, 3))``;
* a guaranteed free path: a polyline start → ``(5, U(1.5, 8.5), U(1, 3))`` → goal; no sphere
  may come closer to it than body radius + planner margin + 0.15 m;
* ``n ~ U{6, …, 14}`` spheres, radius ``U(0.4, 1.0)`` m, centre uniform in
  ``[2.5, 7.5] × [0.5, 9.5] × [0.3, 3.7]``, rejected (and redrawn, at most 2000 draws) if it
  violates the free path or comes within 0.5 m of start or goal (inflated);
* the RRT* seed is the world index. Worlds are written as scenario YAML that ``tcbf-drake fly``
  accepts (``DIR/worlds/world_0000.yaml``, ``world_0001.yaml``, …).

Layout: :mod:`~tcbf_drake.campaign.worlds` (the random worlds),
:mod:`~tcbf_drake.campaign.execution` (Dask, the CSV), :mod:`~tcbf_drake.campaign.report`
(statistics and ``report.md``), :mod:`~tcbf_drake.campaign.cli` (the command).

Execution: a Dask ``LocalCluster`` with one single-threaded worker process per core by default
(``--workers``), or an existing cluster (``--scheduler tcp://host:8786``). A flight that
raises, or whose worker dies, is retried once; then it is recorded as failed with its error.
"""

from tcbf_drake.campaign.cli import add_campaign_arguments, campaign_params, run_campaign_command
from tcbf_drake.campaign.execution import (
    FIELDS,
    MODES,
    RUN_KEYS,
    make_cluster_client,
    parse_params,
    run_campaign,
    run_flight,
)
from tcbf_drake.campaign.report import read_rows, summarize, wilson_interval
from tcbf_drake.campaign.worlds import random_world
from tcbf_drake.scenario import set_param

__all__ = [
    "FIELDS",
    "MODES",
    "RUN_KEYS",
    "add_campaign_arguments",
    "campaign_params",
    "make_cluster_client",
    "parse_params",
    "random_world",
    "read_rows",
    "run_campaign",
    "run_campaign_command",
    "run_flight",
    "set_param",
    "summarize",
    "wilson_interval",
]
