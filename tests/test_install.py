"""The installed package works from any directory and finds its models via Drake's PackageMap."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pydrake.multibody.parsing import PackageMap

import tcbf_drake
from tcbf_drake.resources import ConfigurePackageMap, models_dir


def test_package_map_resolves_models():
    pm = ConfigurePackageMap(PackageMap())
    assert pm.Contains("tcbf_drake")
    urdf = Path(pm.ResolveUrl("package://tcbf_drake/vehicles/quadrotor.urdf"))
    assert urdf.is_file() and urdf.parent.parent == models_dir()
    assert (models_dir() / "scenarios" / "forest_demo.yaml").is_file()


def test_models_ship_inside_an_installed_package():
    here = Path(tcbf_drake.__file__).resolve().parent
    if "site-packages" not in str(here):
        pytest.skip("tcbf_drake is imported from a source tree, not from an installed wheel")
    assert models_dir() == here / "models"


@pytest.mark.parametrize(
    "args", [["--help"], ["--version"], ["fly", "--help"], ["campaign", "--help"]]
)
def test_console_script_from_another_directory(tmp_path, args):
    exe = shutil.which("tcbf-drake") or str(Path(sys.executable).parent / "tcbf-drake")
    if not Path(exe).exists():
        pytest.skip("the tcbf-drake console script is not installed")
    r = subprocess.run([exe, *args], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert ("tcbf-drake" in out) or ("usage" in out)
    if args == ["--version"]:
        assert tcbf_drake.__version__ in out


def test_every_subpackage_is_listed_for_the_wheel():
    """pyproject.toml lists the packages explicitly: a new subpackage missing there installs
    fine in editable mode and breaks a wheel install (as tcbf_drake.campaign once did)."""
    import tomllib

    root = Path(__file__).resolve().parents[1]
    listed = set(
        tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    found = {
        ".".join(p.parent.relative_to(root).parts)
        for p in (root / "tcbf_drake").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    assert found <= listed, (
        f"not listed in pyproject.toml [tool.setuptools] packages: {found - listed}"
    )


def test_the_drake_pins_choose_per_python_version():
    """pyproject and constraints.txt agree, per Python version: Drake 1.51 on 3.11 (its newest
    wheel there), the newest tested Drake (1.58) on 3.12 and 3.13 (issue 27)."""
    tomllib = pytest.importorskip("tomllib")
    from packaging.requirements import Requirement

    root = Path(__file__).resolve().parents[1]
    deps = tomllib.loads((root / "pyproject.toml").read_text())["project"]["dependencies"]
    pins = [
        Requirement(line)
        for line in (root / "constraints.txt").read_text().splitlines()
        if line.startswith("drake==")
    ]
    drake = [Requirement(d) for d in deps if d.startswith("drake")]
    for python, want in (("3.11", "1.51.1"), ("3.12", "1.58.0"), ("3.13", "1.58.0")):
        env = {"python_version": python, "python_full_version": python + ".0"}
        chosen = [str(p.specifier) for p in pins if p.marker.evaluate(env)]
        assert chosen == [f"=={want}"], python
        allowed = [r for r in drake if r.marker is None or r.marker.evaluate(env)]
        assert len(allowed) == 1 and allowed[0].specifier.contains(want), python


def test_the_installed_drake_is_the_pinned_one():
    from importlib.metadata import version

    want = "1.51.1" if sys.version_info < (3, 12) else "1.58.0"
    assert version("drake") == want
