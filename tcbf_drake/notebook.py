"""Helpers for the notebooks in ``notebooks/`` (and for users working in Jupyter).

* :func:`running_as_test` — the short-horizon switch: ``True`` when the environment variable
  ``TCBF_NOTEBOOK_TEST`` is set (the test suite sets it), so notebooks shorten flights.
* :func:`StartMeshcat` — Drake's ``StartMeshcat`` (one call per notebook).
* Re-exports of the Drake framework classes (and the scalar-generic ``cos``/``sin``), shapes
  and transforms the notebooks use to write their own systems and scenes, so a notebook needs
  nothing but ``tcbf_drake``.
"""

import os

from pydrake.geometry import Box, Cylinder, MeshcatAnimation, Rgba, Sphere, StartMeshcat
from pydrake.math import RigidTransform, RotationMatrix, cos, sin
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

__all__ = [
    "BasicVector",
    "Box",
    "Cylinder",
    "RigidTransform",
    "RotationMatrix",
    "Sphere",
    "DiagramBuilder",
    "LeafSystem",
    "LogVectorOutput",
    "MeshcatAnimation",
    "Rgba",
    "Simulator",
    "StartMeshcat",
    "cos",
    "horizon",
    "running_as_test",
    "sin",
]


def running_as_test() -> bool:
    """True when the notebook runs under the test suite (``TCBF_NOTEBOOK_TEST`` set)."""
    return bool(os.environ.get("TCBF_NOTEBOOK_TEST"))


def horizon(full: float, short: float) -> float:
    """``short`` under the test suite, else ``full`` [s]."""
    return short if running_as_test() else full
