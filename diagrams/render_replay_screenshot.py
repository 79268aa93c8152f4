"""Regenerate README's replay screenshot (``docs/replay_screenshot.png``) and figures.

``python diagrams/render_replay_screenshot.py [--scenario forest_demo] [--time 8] [--close
[--at 0.4]]`` flies the whole default flight (nominal and filtered, as ``tcbf-drake fly`` does),
publishes the replay as ``tcbf-drake fly`` writes it (its default camera; README's picture), or
with ``--close`` with the camera close behind the two vehicles at the fraction ``--at`` of the
flight, and screenshots it in headless Chromium paused at that time
(``tcbf_drake.viz.headless_screenshot``). Figure 2 and the top and side views of the same
flight are written beside it (``docs/figure2_barriers_clearance.png``,
``docs/views_top_side.png``). Tests never write into the checkout; this script is how the
pictures are refreshed.
"""

import argparse
import shutil
import tempfile
from pathlib import Path

import numpy as np

from tcbf_drake import figures, viz
from tcbf_drake.flight import fly_both
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.scenario import load_scenario

DOCS = Path(__file__).resolve().parents[1] / "docs"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="forest_demo")
    p.add_argument("--time", type=float, default=8.0, help="[s] the time shown (default camera)")
    p.add_argument("--close", action="store_true", help="the camera close behind the vehicles")
    p.add_argument("--at", type=float, default=0.4, help="with --close: fraction of the flight")
    p.add_argument("--out", default=str(DOCS / "replay_screenshot.png"))
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)
    meshcat = viz.start_meshcat()
    nominal, filtered, nav = fly_both(scenario, meshcat=meshcat)
    runs = {"nominal": nominal, "filtered": filtered}
    logs = filtered.logs
    t_all = logs["state_t"]
    t = float(args.at * t_all[-1]) if args.close else float(min(args.time, t_all[-1]))
    i = int(np.searchsorted(t_all, t))
    j = int(np.searchsorted(nominal.logs["state_t"], t))
    target = 0.5 * (logs["state"][qs.P, i] + nominal.logs["state"][qs.P, j])
    travel = np.asarray(scenario.goal, float) - np.asarray(scenario.start, float)
    travel[2] = 0.0
    travel /= np.linalg.norm(travel)
    side = np.cross([0.0, 0.0, 1.0], travel)
    eye = target - 2.2 * travel - 2.6 * side + np.array([0.0, 0.0, 2.6])
    title = f"tcbf-drake: {scenario.name} ({scenario.filter.formulation} formulation)"
    camera = (eye, target) if args.close else None  # None: the replay tcbf-drake fly writes
    html = viz.publish_replay(meshcat, scenario, nav, runs, title, camera=camera)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "replay.html").write_text(html)
        png = tmp / "replay.png"
        viz.headless_screenshot(
            tmp / "replay.html",
            png,
            tmp / "profile",
            size=(1280, 800) if args.close else (1024, 700),
            at_time=t,
        )
        shutil.copy(png, args.out)
        for name in ("figure2_barriers_clearance.png", "views_top_side.png"):
            fig = figures.FIGURES[name](scenario, nav, runs)
            fig.savefig(Path(args.out).parent / name, dpi=110)
    print(f"wrote {args.out} (t = {t:.2f} s of {t_all[-1]:.2f} s) and the figures beside it")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
