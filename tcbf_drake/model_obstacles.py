"""Obstacles from a Drake model file: every collision geometry of an SDFormat or URDF file (or
Drake model directives, ``.dmd.yaml``), parsed by Drake's ``Parser``, as scenario obstacle
entries (:class:`~tcbf_drake.scenario.Obstacle`).

A scenario names the files in ``models:``::

    models:
      - {file: "package://tcbf_drake/worlds/pillar_hall.sdf", translation: [5, 5, 0]}

Each file is added to a fresh ``MultibodyPlant``; every body's collision geometries are taken
at the model's default pose (static models and welded links where they are; a free body where
its default pose puts it), moved by the entry's ``translation`` and ``rpy_deg``, and become one
obstacle each: Drake's ``Sphere``, ``Box``, ``Cylinder``, ``Capsule``, ``Ellipsoid`` and
``HalfSpace`` map one to one onto the scenario's shapes; a ``Convex`` or ``Mesh`` (a ``.obj``)
becomes a ``mesh`` obstacle, its convex hull (a non-convex mesh is flown as its hull, which
contains it). The loader appends them to ``obstacles`` (labelled by the geometry's name in
messages) and validates them like any other entry; the filter, the planner, the metrics and
the replay never see a model file.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: Largest model file read [bytes] and most collision geometries taken from one.
MAX_MODEL_BYTES = 16 * 2**20
MAX_MODEL_GEOMETRIES = 10_000


class ModelObstacleError(ValueError):
    """A model file that cannot be read, or holds a geometry no obstacle shape represents."""


def _rpy_deg(R) -> list[float]:
    from pydrake.math import RollPitchYaw

    return [float(math.degrees(a)) for a in RollPitchYaw(R).vector()]


def _entry(shape, X, name: str) -> dict:
    """The obstacle entry (the fields of :class:`~tcbf_drake.scenario.Obstacle`) of Drake
    ``shape`` at world pose ``X``."""
    from pydrake.geometry import Box, Capsule, Convex, Cylinder, Ellipsoid, HalfSpace, Mesh, Sphere

    p, R = [float(v) for v in X.translation()], X.rotation()
    if isinstance(shape, Sphere):
        return {"center": p, "radius": shape.radius()}
    if isinstance(shape, Box):
        return {"shape": "box", "center": p, "size": [shape.width(), shape.depth(),
                shape.height()], "rpy_deg": _rpy_deg(R)}  # fmt: skip
    if isinstance(shape, Cylinder | Capsule):
        kind = "cylinder" if isinstance(shape, Cylinder) else "capsule"
        return {"shape": kind, "center": p, "radius": shape.radius(), "length": shape.length(),
                "rpy_deg": _rpy_deg(R)}  # fmt: skip
    if isinstance(shape, Ellipsoid):
        return {"shape": "ellipsoid", "center": p, "radii": [shape.a(), shape.b(), shape.c()],
                "rpy_deg": _rpy_deg(R)}  # fmt: skip
    if isinstance(shape, HalfSpace):
        normal = R.matrix()[:, 2]
        return {"shape": "halfspace", "point": p, "normal": [float(v) for v in normal]}
    if isinstance(shape, Convex | Mesh):
        scale = np.asarray(shape.scale3(), dtype=float)
        if not np.allclose(scale, scale[0]):
            raise ModelObstacleError(f"{name}: a mesh scaled non-uniformly ({scale.tolist()})")
        source = shape.source()
        if not source.is_path():
            raise ModelObstacleError(f"{name}: an in-memory mesh (a mesh file is needed)")
        path = source.path()
        return {"shape": "mesh", "file": str(path), "scale": float(scale[0]), "center": p,
                "rpy_deg": _rpy_deg(R)}  # fmt: skip
    raise ModelObstacleError(f"{name}: a {type(shape).__name__}, which no obstacle shape is")


def obstacles_from_model(file: str, translation=(0.0, 0.0, 0.0), rpy_deg=(0.0, 0.0, 0.0),
                         label: str = "model") -> list[tuple[str, dict]]:  # fmt: skip
    """``[(name, entry)]``: every collision geometry of the model ``file`` (a
    ``package://tcbf_drake/...`` URI or a path) at its default pose moved by ``translation``
    [m] and ``rpy_deg`` [deg], as obstacle entries (module docstring).

    Raises:
        ModelObstacleError: a missing, oversized or unparsable file, or a geometry no obstacle
            shape represents; the message names ``label``.
    """
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.multibody.tree import BodyIndex
    from pydrake.systems.framework import DiagramBuilder

    from tcbf_drake.resources import ConfigureParser, resolve_uri

    try:
        path = Path(resolve_uri(str(file)))
    except RuntimeError as e:
        raise ModelObstacleError(f"{label}.file: cannot resolve {file!r}: {e}") from None
    if not path.is_file():
        raise ModelObstacleError(f"{label}.file: no such file: {path}")
    if path.stat().st_size > MAX_MODEL_BYTES:
        raise ModelObstacleError(
            f"{label}.file: {path.name} has {path.stat().st_size} bytes, at most {MAX_MODEL_BYTES}"
        )
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    try:
        ConfigureParser(Parser(plant)).AddModels(str(path))
        plant.Finalize()
    except Exception as e:  # noqa: BLE001 - Drake's parser raises RuntimeError and others
        reason = " ".join(str(e).split())[:200]
        raise ModelObstacleError(f"{label}.file: cannot parse {path.name}: {reason}") from None
    context = plant.CreateDefaultContext()
    inspector = scene_graph.model_inspector()
    X_offset = RigidTransform(RollPitchYaw(np.radians(np.asarray(rpy_deg, dtype=float))),
                              np.asarray(translation, dtype=float))  # fmt: skip
    out = []
    for index in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(index))
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        for gid in plant.GetCollisionGeometriesForBody(body):
            name = f"{label}/{inspector.GetName(gid)}"
            X = X_offset @ X_WB @ inspector.GetPoseInFrame(gid)
            out.append((name, _entry(inspector.GetShape(gid), X, name)))
            if len(out) > MAX_MODEL_GEOMETRIES:
                raise ModelObstacleError(
                    f"{label}.file: more than {MAX_MODEL_GEOMETRIES} collision geometries"
                )
    return out
