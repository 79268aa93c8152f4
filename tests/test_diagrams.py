"""The committed navigation-diagram picture matches the diagram the builder makes today."""

import re
import runpy
from pathlib import Path

DIAGRAMS = Path(__file__).resolve().parent.parent / "diagrams"


def _normalize(dot: str) -> list[str]:
    """Replace the process-dependent system ids by the systems' names and sort the lines
    (Graphviz output orders systems by id, which depends on what the process built before)."""
    names = dict(re.findall(r"\b(s\d+) \[shape=none.*?name=(\w+)", dot, flags=re.S))
    # system ids, also as the prefix of a diagram's exported-port nodes (s12in, s12out)
    dot = re.sub(r"\b(s\d+)(?=(?:in|out)?\b)", lambda m: names.get(m.group(1), "s#"), dot)
    dot = re.sub(r"\b(cluster|_)(\d+)", r"\1#", dot)
    dot = re.sub(r"\bclusters\d+(in|out)\b", r"clusters#\1", dot)
    return sorted(dot.splitlines())


def test_committed_dot_matches_builder():
    module = runpy.run_path(str(DIAGRAMS / "render_navigation_diagram.py"))
    today = module["navigation_graphviz"]()
    committed = (DIAGRAMS / "navigation.dot").read_text()
    assert _normalize(today) == _normalize(committed), (
        "diagrams/navigation.dot is stale: run python diagrams/render_navigation_diagram.py"
    )
    for name in (
        "quadrotor",
        "minimum_snap_source",
        "nominal_controller",
        "tcbf_filter",
        "rotor_mixer",
        "witness_map",
    ):
        assert f"name={name}" in today


def test_committed_svg_is_rendered_from_the_dot():
    svg = (DIAGRAMS / "navigation.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    for name in ("tcbf_filter", "rotor_mixer", "quadrotor", "nominal_controller"):
        assert f"name={name}" in svg
