"""Plan (RRT*), smooth (minimum snap) and fly the nominal path through a cluttered scene in
meshcat: obstacles red, RRT* path green, minimum-snap curve black; saves the replay as a
standalone HTML file.

    python diagrams/nominal_flight.py [--scenario forest_demo] [--out nominal_flight.html]
"""

import argparse

from tcbf_drake.builder import plan_nominal
from tcbf_drake.flight import fly
from tcbf_drake.scenario import load_scenario
from tcbf_drake.viz import publish_replay, start_meshcat


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="forest_demo")
    ap.add_argument("--out", default="nominal_flight.html")
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    meshcat = start_meshcat()
    plan = plan_nominal(scenario)
    result, nav = fly(scenario, use_filter=False, plan=plan, meshcat=meshcat, record=True)
    html = publish_replay(meshcat, scenario, nav, {"nominal": result}, "nominal flight")
    with open(args.out, "w") as f:
        f.write(html)
    m = result.metrics
    print(
        f"nominal flight: collided={m.collided} min true clearance "
        f"{m.min_clearance_true:.3f} m; replay written to {args.out}"
    )


if __name__ == "__main__":
    main()
