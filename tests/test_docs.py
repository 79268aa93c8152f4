"""The documentation: README stays short and its links land, ``docs/`` builds with Sphinx with
warnings as errors (the API rendered from the docstrings), the API page names every module,
and the results tables come from ``benchmarks/results`` (never hand copies)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"

#: README's budget: what it is, the two commands, a first example, the CLI, links.
README_MAX_LINES = 250


def _conf():
    spec = importlib.util.spec_from_file_location("tcbf_docs_conf", DOCS / "conf.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def github_slug(heading: str) -> str:
    """The anchor GitHub (and MyST's ``myst_heading_anchors``) give a Markdown heading."""
    text = heading.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(md: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", md.read_text(encoding="utf-8"), flags=re.S)
    return {github_slug(m.group(1)) for m in re.finditer(r"^#{1,6} (.+)$", text, flags=re.M)}


def _links(md: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", md.read_text(encoding="utf-8"), flags=re.S)
    return [m.group(1) for m in re.finditer(r"\]\(([^)\s]+)\)", text)]


def test_readme_is_short():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README has {n} lines, the budget is {README_MAX_LINES}"


@pytest.mark.parametrize(
    "page", [README, *sorted(DOCS.glob("*.md"))], ids=lambda p: p.relative_to(ROOT).as_posix()
)
def test_every_relative_link_lands(page):
    """Each relative link names an existing file, and an ``#anchor`` one of its headings."""
    bad = []
    for link in _links(page):
        if re.match(r"[a-z]+://", link) or link.startswith("mailto:"):
            continue
        path, _, anchor = link.partition("#")
        target = (page.parent / path).resolve() if path else page
        if not target.exists():
            bad.append(f"{link}: no file {target}")
        elif anchor and target.suffix == ".md" and anchor not in _anchors(target):
            bad.append(f"{link}: no heading with anchor #{anchor} in {target.name}")
    assert not bad, "\n".join(bad)


def test_the_slug_is_githubs():
    assert github_slug("`tcbf-drake fly`") == "tcbf-drake-fly"
    assert (
        github_slug("`tcbf-drake certify`: is the transferred barrier a valid CBF?")
        == "tcbf-drake-certify-is-the-transferred-barrier-a-valid-cbf"
    )


def _package_modules() -> list[str]:
    out = []
    for p in sorted((ROOT / "tcbf_drake").rglob("*.py")):
        if p.name == "__main__.py":
            continue
        name = p.relative_to(ROOT).with_suffix("").as_posix().replace("/", ".")
        out.append(name.removesuffix(".__init__"))
    return out


def test_the_api_page_names_every_module():
    listed = set(re.findall(r"^\.\. automodule:: (\S+)$", (DOCS / "api.md").read_text(), re.M))
    missing = sorted(set(_package_modules()) - listed)
    stale = sorted(listed - set(_package_modules()))
    assert not missing and not stale, f"docs/api.md: missing {missing}, stale {stale}"


def test_results_markers_read_the_benchmark_files(tmp_path, monkeypatch):
    conf = _conf()
    (tmp_path / "r.md").write_text("intro\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\ntext\n\n| c |\n")
    monkeypatch.setattr(conf, "RESULTS", tmp_path)
    assert conf.expand_results("x <!-- results-table: r.md 2 --> y") == "x | c | y"
    assert "| 1 | 2 |" in conf.expand_results("<!-- results-table: r.md 1 -->")
    assert conf.expand_results("<!-- results-file: r.md -->").startswith("intro")
    with pytest.raises(IndexError, match="has 2 tables"):
        conf.expand_results("<!-- results-table: r.md 3 -->")
    with pytest.raises(FileNotFoundError):
        conf.expand_results("<!-- results-table: gone.md 1 -->")


def test_every_results_marker_in_the_pages_resolves():
    conf = _conf()
    pages = sorted(DOCS.glob("*.md"))
    markers = [m for p in pages for m in re.findall(r"<!-- results-\w+: [^>]+ -->", p.read_text())]
    assert len(markers) >= 8, markers
    for marker in markers:
        text = conf.expand_results(marker)
        assert ("|" in text) if "results-table" in marker else text.strip(), marker


def test_the_pages_carry_no_hand_copied_results_table():
    """A table that is verbatim one of ``benchmarks/results/*.md``'s belongs in a marker."""
    conf = _conf()
    results = {
        t
        for f in (ROOT / "benchmarks" / "results").rglob("*.md")
        for t in conf.markdown_tables(f.read_text(encoding="utf-8"))
    }
    for page in [README, *DOCS.glob("*.md")]:
        copied = [t.splitlines()[0] for t in conf.markdown_tables(page.read_text()) if t in results]
        assert not copied, f"{page.name} copies results tables by hand: {copied}"


def test_the_docs_build_without_a_warning(tmp_path):
    """``sphinx-build -W``: every page, every docstring of the API reference."""
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    api = (tmp_path / "html" / "api.html").read_text(encoding="utf-8")
    for name in ("TcbfFilter", "BrakingFormulation", "MakeNavigationDiagram", "ShapeSet"):
        assert name in api, name
    guide = (tmp_path / "html" / "formulations.html").read_text(encoding="utf-8")
    assert "braking/N=200" in guide  # the table read from benchmarks/results/braking.md
