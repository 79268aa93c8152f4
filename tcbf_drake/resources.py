"""Where the shipped models and scenarios live, and how Drake finds them.

The ``models/`` folder of the repository is installed as the data package
``tcbf_drake.models`` and carries a ``package.xml`` named ``tcbf_drake``, so that
``package://tcbf_drake/vehicles/quadrotor.urdf`` resolves in any Drake ``PackageMap``
configured with :func:`ConfigurePackageMap`.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.multibody.parsing import PackageMap, Parser

PACKAGE_NAME = "tcbf_drake"


def installed_version(dist: str) -> str | None:
    """The installed version of the distribution ``dist`` (``None`` if it is not installed)."""
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def models_dir() -> Path:
    """Return the folder holding ``package.xml``, ``vehicles/`` and ``scenarios/``.

    An installed wheel has it at ``tcbf_drake/models``; a source checkout at ``../models``.
    """
    here = Path(__file__).resolve().parent
    for candidate in (here / "models", here.parent / "models"):
        if (candidate / "package.xml").is_file():
            return candidate
    raise FileNotFoundError(
        f"tcbf_drake models not found: expected package.xml in {here / 'models'} "
        f"(installed) or {here.parent / 'models'} (source tree)"
    )


def ConfigurePackageMap(package_map: PackageMap) -> PackageMap:
    """Register ``package://tcbf_drake/`` in ``package_map`` (idempotent) and return it."""
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(models_dir() / "package.xml"))
    return package_map


def ConfigureParser(parser: Parser) -> Parser:
    """Make ``package://tcbf_drake/...`` URIs resolvable for ``parser``; return it."""
    ConfigurePackageMap(parser.package_map())
    return parser


def resolve_uri(uri: str) -> Path:
    """Resolve a ``package://tcbf_drake/...`` URI (or a plain path) to a file path."""
    if uri.startswith("package://"):
        pm = ConfigurePackageMap(PackageMap())
        return Path(pm.ResolveUrl(uri))
    return Path(uri)


def scenarios_dir() -> Path:
    """Folder of the shipped scenario YAML files."""
    return models_dir() / "scenarios"


def fleets_dir() -> Path:
    """Folder of the shipped fleet scenarios (:mod:`tcbf_drake.fleet`), kept apart from the
    single-vehicle ones that the benchmarks and the flight tests fly one by one."""
    return models_dir() / "fleets"


def default_vehicle_file() -> Path:
    """The default vehicle parameter file (``vehicles/hummingbird.yaml``)."""
    return resolve_uri("package://tcbf_drake/vehicles/hummingbird.yaml")
