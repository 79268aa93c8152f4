"""The package's import graph, read from the source with :mod:`ast` (module-level and
function-level imports alike): no import circles, the ground floor imports nothing of the
package above it, and the library never imports the command-line faces.

The graph is a module-level one: ``from tcbf_drake import viz`` is an import of
``tcbf_drake.viz``; ``from tcbf_drake import __version__`` one of the package itself.
"""

import ast
from pathlib import Path

import pytest

import tcbf_drake

ROOT = Path(tcbf_drake.__file__).resolve().parent

#: The command-line faces over the library: they may import anything, nothing imports them
#: except another face (``tcbf_drake.cli`` dispatches to the others).
FACES = frozenset(
    {"tcbf_drake.cli", "tcbf_drake.flight", "tcbf_drake.campaign.cli", "tcbf_drake.certify.cli"}
)
#: The packages whose ``__init__`` hands a face's names on (``tcbf_drake.campaign`` re-exports
#: ``campaign.cli``'s two entry points for ``tcbf_drake.cli``).
FACE_PACKAGES = frozenset({"tcbf_drake.campaign"})
#: The ground floor: what every other module may stand on; it imports nothing of the package
#: except its own members.
GROUND = frozenset(
    {
        "tcbf_drake.kernels",
        "tcbf_drake.yamlcheck",
        "tcbf_drake.resources",
        "tcbf_drake.threads",
        "tcbf_drake.simconfig",
        "tcbf_drake.drake_compat",
        "tcbf_drake.messages",
    }
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The package's modules that ``name`` (at ``path``) imports anywhere in its body."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                       for a in node.names]  # fmt: skip
        else:
            continue
        for t in targets:
            while t and t not in known:  # `import a.b.c` of a module of the package
                t = t.rpartition(".")[0]
            if t.startswith("tcbf_drake") and t != name:
                out.add(t)
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports_of(name, path, known) for name, path in mods.items()}


def circles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, on, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read():
    g = graph()
    assert len(g) >= 40
    assert "tcbf_drake.kernels" in g["tcbf_drake.safety.braking_tick"]
    assert "tcbf_drake.simulate" in g["tcbf_drake.campaign.execution"]  # a function-level one


def test_no_import_circles():
    assert circles(graph()) == []


def test_the_circle_finder_finds_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_ground_floor_stands_on_nothing_above_it():
    g = graph()
    for name in sorted(GROUND):
        assert g[name] <= GROUND | {"tcbf_drake"}, f"{name} imports {sorted(g[name] - GROUND)}"


@pytest.mark.parametrize("face", sorted(FACES))
def test_the_library_never_imports_a_command_line_face(face):
    g = graph()
    importers = {m for m, deps in g.items() if face in deps} - FACES - FACE_PACKAGES
    assert not importers, f"{sorted(importers)} import the face {face}"


_PROBE = """
import json, os, sys
before = dict(os.environ)
import tcbf_drake.builder, tcbf_drake.kernels as k
import numba
k.ldp_project  # a compiled kernel of the module, cached on first call
print(json.dumps({"same_env": dict(os.environ) == before, "cache": k.CACHE_DIR,
                  "numba": numba.config.CACHE_DIR}))
"""


@pytest.mark.parametrize("user_dir", [False, True])
def test_importing_the_package_leaves_the_environment_alone(tmp_path, user_dir):
    """No import-time side effects on the process: the kernels' disk cache is Numba's own
    setting (``numba.config.CACHE_DIR``), not a variable written into ``os.environ``; a
    ``NUMBA_CACHE_DIR`` the user set wins."""
    import json
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    if user_dir:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["same_env"]
    assert out["cache"] == out["numba"]
    if user_dir:
        assert out["cache"] == str(tmp_path / "mine")
    else:
        assert "tcbf_drake" in out["cache"] and Path(out["cache"]).is_dir()
