"""Obstacles from Drake model files (``models:`` in a scenario): every collision geometry of an
SDFormat or URDF file becomes an obstacle entry whose compiled signed distance equals Drake's
own ``ComputeSignedDistanceToPoint`` on the same file parsed into a ``MultibodyPlant`` (the
entry's offset checked against the file's own model pose); bad files exit with the field."""

import textwrap

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from tcbf_drake.model_obstacles import ModelObstacleError, obstacles_from_model
from tcbf_drake.scenario import ScenarioError, load_scenario

LINKS = """
    <link name="walls">
      <collision name="pillar">
        <pose>1 0 1.5 0 0 0</pose>
        <geometry><cylinder><radius>0.2</radius><length>3.0</length></cylinder></geometry>
      </collision>
      <collision name="crate">
        <pose>-1 0.5 0.4 0 0 0.5</pose>
        <geometry><box><size>0.6 0.8 0.8</size></box></geometry>
      </collision>
      <collision name="ball">
        <pose>0 -1.5 1.0 0 0 0</pose>
        <geometry><sphere><radius>0.3</radius></sphere></geometry>
      </collision>
      <collision name="beam">
        <pose>0 1.5 2.0 1.2 0.3 0</pose>
        <geometry><capsule><radius>0.1</radius><length>1.5</length></capsule></geometry>
      </collision>
      <collision name="rock">
        <pose>1.5 -1.0 0.5 0.3 0 0.2</pose>
        <geometry><mesh><uri>{mesh}</uri><drake:declare_convex/></mesh></geometry>
      </collision>
    </link>"""


def _sdf(path, mesh, pose=""):
    path.write_text(
        textwrap.dedent(f"""\
        <?xml version="1.0"?>
        <sdf version="1.7" xmlns:drake="http://drake.mit.edu">
          <model name="room">
            {pose}
            <static>true</static>{LINKS.format(mesh=mesh)}
          </model>
        </sdf>
        """)
    )
    return path


@pytest.fixture
def files(tmp_path):
    rock = tmp_path / "rock.obj"
    rng = np.random.default_rng(3)
    from scipy.spatial import ConvexHull

    V = rng.normal(size=(16, 3)) * [0.3, 0.25, 0.2]
    faces = ConvexHull(V).simplices
    rock.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces))  # fmt: skip
    plain = _sdf(tmp_path / "room.sdf", rock)
    posed = _sdf(tmp_path / "room_posed.sdf", rock, "<pose>5 5 0 0 0 0.5</pose>")
    return plain, posed


def _scenario(tmp_path, model_entry: str, start="[1.0, 9.0, 1.5]"):
    path = tmp_path / "with_models.yaml"
    path.write_text(
        textwrap.dedent(f"""\
        name: with_models
        bounds: {{lower: [0, 0, 0], upper: [10, 10, 4]}}
        start: {start}
        goal: [9.0, 9.0, 1.5]
        obstacles: []
        models:
          - {model_entry}
        planner: {{algorithm: straight}}
        """)
    )
    return load_scenario(str(path))


def _drake_query(sdf):
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModels(str(sdf))
    plant.Finalize()
    diagram = builder.Build()
    root = diagram.CreateDefaultContext()
    return (diagram, root), sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(root))


def test_model_obstacles_measure_what_drake_measures_on_the_same_file(tmp_path, files):
    """The entry's offset (5, 5, 0), yaw 0.5 rad against the file's own model pose: the
    compiled distances of the five obstacles (a cylinder, a box, a sphere, a capsule and a
    convex mesh) equal Drake's query, outside and inside, to 1e-9."""
    plain, posed = files
    s = _scenario(tmp_path, f"{{file: {plain}, translation: [5, 5, 0], "
                            f"rpy_deg: [0, 0, {float(np.degrees(0.5))!r}]}}")  # fmt: skip
    assert [o.shape for o in s.obstacles] == ["cylinder", "box", "sphere", "capsule", "mesh"]
    assert s.models == []  # expanded into obstacles when loaded
    spheres, shapes = s.spheres, s.shape_set()
    keep, query = _drake_query(posed)  # noqa: F841 (keeps the diagram alive)
    rng = np.random.default_rng(0)
    checked = 0
    for p in rng.uniform([2.5, 2.5, 0.0], [7.5, 7.5, 3.0], (400, 3)):
        ref = {r.id_G.get_value(): r.distance for r in query.ComputeSignedDistanceToPoint(p, 50.0)}
        ours = list(shapes.distance(p))
        for i in spheres:
            c, r = np.asarray(s.obstacles[i].center), s.obstacles[i].radius
            ours.insert(i, float(np.linalg.norm(p - c) - r))
        assert sorted(np.round(ours, 9)) == pytest.approx(sorted(np.round(list(ref.values()), 9)),
                                                          abs=1e-8)  # fmt: skip
        checked += 1
    assert checked == 400


def test_a_urdf_model_and_the_labels(tmp_path):
    urdf = tmp_path / "post.urdf"
    urdf.write_text(
        textwrap.dedent("""\
        <?xml version="1.0"?>
        <robot name="post">
          <link name="world"/>
          <link name="post">
            <collision name="shaft">
              <origin xyz="0 0 1" rpy="0 0 0"/>
              <geometry><box size="0.2 0.2 2.0"/></geometry>
            </collision>
          </link>
          <joint name="anchor" type="fixed"><parent link="world"/><child link="post"/></joint>
        </robot>
        """)
    )
    ((name, entry),) = obstacles_from_model(str(urdf), [2, 3, 0], [0, 0, 0], "models[0]")
    assert name == "models[0]/post::shaft"
    assert entry["shape"] == "box" and entry["size"] == pytest.approx([0.2, 0.2, 2.0])
    assert entry["center"] == pytest.approx([2.0, 3.0, 1.0])


def test_bad_model_entries_exit_with_the_field(tmp_path, files):
    plain, _ = files
    bad = tmp_path / "bad.sdf"
    bad.write_text("<sdf version='1.7'><model name='x'><link name='l'>")
    stretched = tmp_path / "stretched.sdf"
    stretched.write_text(plain.read_text().replace(
        "<drake:declare_convex/>", "<scale>1 2 1</scale><drake:declare_convex/>"))  # fmt: skip
    cases = {
        f"{{file: {tmp_path}/none.sdf}}": r"models\[0\]\.file: no such file",
        f"{{file: {bad}}}": r"models\[0\]\.file: cannot parse bad.sdf",
        f"{{file: {stretched}}}": "scaled non-uniformly",
        f"{{file: {plain}, translation: [1, 2]}}": r"models\[0\]\.translation",
        f"{{file: {plain}, translation: [5, 5, 0]}}": "start",  # inside an inflated obstacle
    }
    for entry, message in cases.items():
        start = "[5.88, 5.48, 1.5]" if message == "start" else "[1.0, 9.0, 1.5]"  # the pillar
        with pytest.raises(ScenarioError, match=message):
            _scenario(tmp_path, entry, start=start)
    with pytest.raises(ModelObstacleError, match="no such file"):
        obstacles_from_model(str(tmp_path / "none.sdf"))
