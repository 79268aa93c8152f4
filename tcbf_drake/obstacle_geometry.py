"""The world's obstacles as Drake geometry in the navigation diagram's ``SceneGraph``.

:class:`ObstacleGeometry` registers every obstacle of a scenario (static spheres and the other
shapes of :mod:`tcbf_drake.core.shapes`, in the scenario's order, at their true, un-inflated
size) with the proximity role, each on its own frame whose pose the system outputs from the
world in the context (a static obstacle's pose, a moving one's from its velocity or path at
the context's time; an anchored geometry would keep its first pose in Drake's proximity
engine when the world changes). A ``QueryObject`` of that ``SceneGraph`` (the navigation
diagram's ``geometry_query`` output, :func:`tcbf_drake.builder.MakeNavigationDiagram`) then
answers Drake's own queries on the world the vehicle flies: ``ComputeSignedDistanceToPoint``
equals the compiled distances the filter's rows and the metrics use
(``tests/test_obstacle_geometry.py``), and a ``MeshcatVisualizer`` with ``Role.kProximity`` on
that port draws them, the moving ones moving.

**A world is data in the context.** The obstacles (:class:`~tcbf_drake.core.shapes.ShapeSet`)
are the system's abstract parameter ``obstacles``; :meth:`ObstacleGeometry.set_obstacles` puts
another world of the same kinds into a context: its poses through the parameter and, where a
size differs, ``SceneGraph.ChangeShape`` on the ``SceneGraph``'s context, so a reused diagram
(:meth:`tcbf_drake.builder.NavigationDiagram.set_world`) answers for the world it flies.

Half-spaces are not registered: Drake 1.51 crashes when several proximity ``HalfSpace``
geometries sit beside other shapes in one ``SceneGraph`` (:mod:`tcbf_drake.core.shapes`), and
Meshcat cannot draw one; the world's planes are the filter's rows and the replay's slabs.
Registering is quadratic in the number of geometries in Drake (0.6 s for 2 000, 17 s for
10 000 here): a world with more than :data:`MAX_REGISTERED` obstacles registers none, and
:func:`~tcbf_drake.builder.MakeNavigationDiagram` says so in its record
(``obstacle_geometry`` is ``None``).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import (
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    ProximityProperties,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from tcbf_drake.core.shapes import HALFSPACE, ShapeSet
from tcbf_drake.drake_compat import Shared, shared_value

#: The most obstacles a navigation diagram registers in its ``SceneGraph`` (module docstring).
MAX_REGISTERED = 2000


class ObstacleGeometry(LeafSystem):
    """Every obstacle of ``obstacles`` (a :class:`~tcbf_drake.core.shapes.ShapeSet` at true
    size, inflation 0) registered with ``scene_graph``, each on a frame whose pose the output
    ``geometry_pose`` gives at the context's time (module docstring).

    .. pydrake_system::

        name: ObstacleGeometry
        output_ports:
        - geometry_pose

    Args:
        scene_graph: the ``SceneGraph`` to register in (before the diagram is built).
        obstacles: the world's obstacles (:meth:`tcbf_drake.scenario.Scenario.obstacle_set`).
        source_name: the geometry source's name.

    Raises:
        TypeError: ``obstacles`` is not a ``ShapeSet``.
        ValueError: ``obstacles`` is inflated (this is the true geometry).
    """

    def __init__(self, scene_graph: SceneGraph, obstacles: ShapeSet, source_name="obstacles"):
        super().__init__()
        if not isinstance(obstacles, ShapeSet):
            raise TypeError(
                f"ObstacleGeometry: expected a ShapeSet, got {type(obstacles).__name__}"
            )
        if np.any(obstacles.inflation != 0):
            raise ValueError("ObstacleGeometry: expected the true obstacles (inflation 0)")
        self._kinds = obstacles.kinds.copy()
        self._moving = obstacles.moving_mask().copy()
        self._source = scene_graph.RegisterSource(source_name)
        self._geometry: dict[int, object] = {}  # obstacle index -> GeometryId
        self._frames: dict[int, object] = {}  # obstacle index -> FrameId
        for i in range(len(obstacles)):
            if self._kinds[i] == HALFSPACE:
                continue
            label = obstacles.labels[i]
            inst = GeometryInstance(RigidTransform(), obstacles.drake_shape(i), label)
            inst.set_proximity_properties(ProximityProperties())
            frame = scene_graph.RegisterFrame(self._source, GeometryFrame(label))
            self._frames[i] = frame
            self._geometry[i] = scene_graph.RegisterGeometry(self._source, frame, inst)
        self._moving_frames = [i for i in self._frames if self._moving[i]]
        self._memo: tuple = (None, [])
        self._param = self.DeclareAbstractParameter(shared_value(obstacles))
        self._pose_port = self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: Value(FramePoseVector()), self._calc
        )

    @property
    def source_id(self):
        """The ``SourceId`` of the obstacles in the ``SceneGraph``."""
        return self._source

    @property
    def geometry_ids(self) -> dict:
        """Obstacle index (in the scenario's order) → ``GeometryId`` (half-spaces have none)."""
        return dict(self._geometry)

    def get_geometry_pose_output_port(self):
        return self._pose_port

    def obstacles(self, context) -> ShapeSet:
        """The obstacles of the world in ``context`` (this system's context)."""
        return context.get_abstract_parameter(self._param).get_value().value

    def set_obstacles(self, context, scene_graph: SceneGraph, scene_graph_context, obstacles):
        """Fly ``obstacles`` (another world of the same kinds, in the same order, moving where
        the built world's move) in ``context`` (this system's) and ``scene_graph_context``
        (the ``SceneGraph``'s context of the same root).

        Raises:
            ValueError: other kinds, another order or other moving obstacles.
        """
        if not isinstance(obstacles, ShapeSet):
            raise TypeError(f"set_obstacles: expected a ShapeSet, got {type(obstacles).__name__}")
        if not (
            np.array_equal(obstacles.kinds, self._kinds)
            and np.array_equal(obstacles.moving_mask(), self._moving)
            and np.all(obstacles.inflation == 0)
        ):
            raise ValueError(
                "set_obstacles: expected the true obstacles of the kinds, order and motion this "
                "system was built with (build a diagram for the world)"
            )
        now = self.obstacles(context)
        if now is obstacles:
            return
        for i, gid in self._geometry.items():  # the poses follow from the parameter
            if (
                np.array_equal(now.dims[i], obstacles.dims[i])
                and now.hulls[i] is obstacles.hulls[i]
            ):
                continue
            scene_graph.ChangeShape(
                scene_graph_context, self._source, gid, obstacles.drake_shape(i)
            )
        context.get_mutable_abstract_parameter(self._param).set_value(Shared(obstacles))

    def _calc(self, context, output):
        shapes, t = self.obstacles(context), context.get_time()
        poses = output.get_mutable_value()
        poses.clear()
        for frame, X in self._static_poses(shapes):
            poses.set_value(frame, X)
        for i in self._moving_frames:
            poses.set_value(self._frames[i], shapes.pose(i, t))

    def _static_poses(self, shapes: ShapeSet) -> list:
        """``[(FrameId, X_WF)]`` of the static obstacles of ``shapes``: a memo of the last
        world's (a pure function of the parameter; the visualizer asks at 30 Hz)."""
        if self._memo[0] is not shapes:
            static = [i for i in self._frames if not self._moving[i]]
            self._memo = (shapes, [(self._frames[i], shapes.pose(i, 0.0)) for i in static])
        return self._memo[1]

    @staticmethod
    def AddToBuilder(builder, scene_graph: SceneGraph, obstacles: ShapeSet,
                     name: str = "obstacle_geometry"):  # fmt: skip
        """Add an :class:`ObstacleGeometry` of ``obstacles`` to ``builder``, its poses wired to
        ``scene_graph``; returns it."""
        system = builder.AddNamedSystem(name, ObstacleGeometry(scene_graph, obstacles))
        builder.Connect(
            system.get_geometry_pose_output_port(),
            scene_graph.get_source_pose_port(system.source_id),
        )
        return system
