"""Regenerate ``diagrams/navigation.dot`` and ``diagrams/navigation.svg`` from the diagram
that ``MakeNavigationDiagram`` builds today (default scenario, SE(3) controller, filter on).

    python diagrams/render_navigation_diagram.py      # needs Graphviz's `dot` for the SVG

``tests/test_diagrams.py`` checks that the committed ``.dot`` matches the builder.
"""

import shutil
import subprocess
from pathlib import Path

from tcbf_drake.builder import MakeNavigationDiagram, plan_nominal
from tcbf_drake.scenario import load_scenario

HERE = Path(__file__).resolve().parent


def navigation_graphviz() -> str:
    """Graphviz source of the default navigation diagram (depth 1, ports shown)."""
    scenario = load_scenario("forest_demo")
    nav = MakeNavigationDiagram(scenario, plan=plan_nominal(scenario))
    return nav.diagram.GetGraphvizString(max_depth=1)


def main():
    dot = navigation_graphviz()
    (HERE / "navigation.dot").write_text(dot)
    exe = shutil.which("dot")
    if exe is None:
        print("wrote navigation.dot; install Graphviz (apt-get install graphviz) for the SVG")
        return
    svg = subprocess.run([exe, "-Tsvg"], input=dot, capture_output=True, text=True, check=True)
    (HERE / "navigation.svg").write_text(svg.stdout)
    print(f"wrote {HERE / 'navigation.dot'} and {HERE / 'navigation.svg'}")


if __name__ == "__main__":
    main()
