"""Sphinx configuration: the user guide (MyST Markdown) and the API reference (autodoc).

Build: ``sphinx-build -W -b html docs OUT`` (``tests/test_docs.py`` builds it into a
temporary folder with warnings as errors). Two small source hooks live here, because they are
about the documents only:

- ``<!-- results-table: FILE N -->`` in a page is replaced by the N-th table of
  ``benchmarks/results/FILE`` and ``<!-- results-file: FILE -->`` by the whole file, so the
  results tables are the ones the benchmarks wrote, never hand copies;
- the ``.. pydrake_system::`` directive of Drake's docstrings (a YAML port diagram) is shown
  as a literal block, as in Drake's own documentation.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT))

project = "tcbf-drake"
author = "tcbf-drake developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
html_theme = "alabaster"
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "none"  # the signatures carry the hints; the pydrake ones do not resolve
myst_heading_anchors = 3
napoleon_use_ivar = True
nitpicky = False

_MARKER = re.compile(r"<!-- results-(table|file): (\S+)(?: (\d+))? -->")


def markdown_tables(text: str) -> list[str]:
    """The pipe tables of a Markdown text, in order, each as one string."""
    tables, current = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append("\n".join(current))
            current = []
    if current:
        tables.append("\n".join(current))
    return tables


def expand_results(text: str) -> str:
    """Replace every results marker by what the benchmarks wrote; a missing file or table
    raises (the build fails rather than show a stale or empty table)."""

    def one(m: re.Match) -> str:
        kind, name, index = m.group(1), m.group(2), m.group(3)
        path = RESULTS / name
        if not path.is_file():
            raise FileNotFoundError(f"results marker names {path}, which does not exist")
        body = path.read_text(encoding="utf-8")
        if kind == "file":
            return body
        tables = markdown_tables(body)
        k = int(index or 1)
        if not 1 <= k <= len(tables):
            raise IndexError(f"{path} has {len(tables)} tables, the marker asks for table {k}")
        return tables[k - 1]

    return _MARKER.sub(one, text)


def _source_read(app, docname, source):
    source[0] = expand_results(source[0])


class PydrakeSystem(Directive):
    """Drake's ``.. pydrake_system::`` port diagram, shown as the YAML it is."""

    has_content = True

    def run(self):
        text = "\n".join(self.content)
        return [nodes.literal_block(text, text)]


def setup(app):
    app.connect("source-read", _source_read)
    app.add_directive("pydrake_system", PydrakeSystem)
    return {"parallel_read_safe": True}
