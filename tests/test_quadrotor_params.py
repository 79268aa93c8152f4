"""Vehicle parameter files (validation and error messages) and the visual model."""

import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Role, SceneGraph
from pydrake.systems.framework import DiagramBuilder

from tcbf_drake.quadrotor import (
    QuadrotorGeometry,
    QuadrotorParams,
    QuadrotorPlant,
    QuadrotorState,
    VehicleParameterError,
    load_vehicle,
)
from tcbf_drake.resources import default_vehicle_file, resolve_uri

SHIPPED = default_vehicle_file()


def write_variant(tmp_path: Path, edit) -> Path:
    """Copy the shipped Hummingbird file, apply ``edit(text) -> text`` and write it."""
    text = SHIPPED.read_text()
    new = edit(text)
    assert new != text, "the edit did not change the file"
    path = tmp_path / "vehicle.yaml"
    path.write_text(new)
    return path


def sub(pattern, repl):
    def edit(text):
        out, n = re.subn(pattern, repl, text, flags=re.MULTILINE)
        assert n == 1, f"pattern {pattern!r} matched {n} times"
        return out

    return edit


def test_shipped_file_loads(tmp_path):
    assert SHIPPED.is_file() and SHIPPED.name == "hummingbird.yaml"
    p = load_vehicle()
    assert p == load_vehicle(SHIPPED)
    assert p.mass == 0.5 and p.arm_length == 0.17 and p.gravity == 9.81
    np.testing.assert_array_equal(p.J, np.diag([3.65e-3, 3.68e-3, 7.03e-3]))
    assert p.omega2_max == 1500.0**2
    # An unmodified copy elsewhere loads to the same parameters.
    copy = tmp_path / "copy.yaml"
    copy.write_text(SHIPPED.read_text())
    assert load_vehicle(copy) == p


BAD_FILES = {
    # name: (edit, regex the message must match)
    "missing_k_f": (sub(r"^k_f:.*\n", ""), r"missing vehicle parameter.*'k_f'"),
    "missing_inertia": (
        sub(r"^inertia:.*\n(  - .*\n){3}", ""),
        r"missing vehicle parameter.*'inertia'",
    ),
    "negative_mass": (sub(r"^mass: 0\.500", "mass: -0.5"), r"'mass'.*\[0.001, 1000\].*-0\.5"),
    "zero_mass": (sub(r"^mass: 0\.500", "mass: 0.0"), r"'mass'"),
    "nan_mass": (sub(r"^mass: 0\.500", "mass: .nan"), r"'mass'"),
    "zero_arm_length": (sub(r"^arm_length: 0\.17", "arm_length: 0"), r"'arm_length'"),
    "non_symmetric_inertia": (
        sub(r"^  - \[0\.0, 3\.68e-3, 0\.0\]", "  - [1.0e-4, 3.68e-3, 0.0]"),
        r"'inertia'.*symmetric",
    ),
    "negative_inertia": (
        sub(r"^  - \[0\.0, 0\.0, 7\.03e-3\]", "  - [0.0, 0.0, -7.03e-3]"),
        r"'inertia'.*positive definite",
    ),
    # Symmetric with a positive diagonal, but indefinite (eigenvalues 5.65e-3, -1.35e-3, ...).
    "indefinite_inertia": (
        sub(
            r"^  - \[3\.65e-3, 0\.0, 0\.0\]\n  - \[0\.0, 3\.68e-3, 0\.0\]",
            "  - [2.15e-3, 3.5e-3, 0.0]\n  - [3.5e-3, 2.15e-3, 0.0]",
        ),
        r"'inertia'.*positive definite",
    ),
    "inertia_wrong_shape": (sub(r"^  - \[0\.0, 0\.0, 7\.03e-3\]\n", ""), r"'inertia'.*3x3"),
    "unknown_key": (
        lambda t: t + "propeller_count: 4\n",
        r"unknown vehicle parameter.*'propeller_count'",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_vehicle_file(tmp_path, case):
    edit, match = BAD_FILES[case]
    path = write_variant(tmp_path, edit)
    with pytest.raises(VehicleParameterError, match=match):
        load_vehicle(path)


def test_bad_vehicle_file_names_the_path(tmp_path):
    path = write_variant(tmp_path, sub(r"^k_f:.*\n", ""))
    with pytest.raises(VehicleParameterError, match=re.escape(str(path))):
        load_vehicle(path)


def test_missing_file():
    with pytest.raises(FileNotFoundError):
        load_vehicle("/nonexistent/vehicle.yaml")


def test_zero_mass_with_empty_inertia_is_rejected(tmp_path):
    """BUG: ``QuadrotorParams.validate`` skips all checks when ``mass == 0`` and ``inertia``
    is empty (meant for the default-constructed placeholder), so a file that says
    ``mass: 0.0`` and ``inertia: []`` loads without error."""
    path = write_variant(
        tmp_path, sub(r"^mass: 0\.500.*\ninertia:.*\n(  - .*\n){3}", "mass: 0.0\ninertia: []\n")
    )
    with pytest.raises(VehicleParameterError, match=r"'mass'|'inertia'"):
        load_vehicle(path)


def test_non_numeric_value_names_the_field(tmp_path):
    """BUG: a value that is not a number (``mass: heavy``) raises VehicleParameterError, but
    the message ("could not convert string to float: 'heavy'") does not name the field."""
    path = write_variant(tmp_path, sub(r"^mass: 0\.500", "mass: heavy"))
    with pytest.raises(VehicleParameterError, match=r"mass"):
        load_vehicle(path)


def test_params_validate_directly():
    good = load_vehicle()
    with pytest.raises(VehicleParameterError, match="'k_m'"):
        QuadrotorParams(
            mass=good.mass,
            inertia=good.inertia,
            arm_length=good.arm_length,
            k_f=good.k_f,
            k_m=-1e-7,
            rotor_speed_max=good.rotor_speed_max,
            body_radius=good.body_radius,
        )
    with pytest.raises(VehicleParameterError, match="cannot hover"):
        QuadrotorParams(
            mass=good.mass,
            inertia=good.inertia,
            arm_length=good.arm_length,
            k_f=good.k_f,
            k_m=good.k_m,
            rotor_speed_max=100.0,
            body_radius=good.body_radius,
        )


# --------------------------------------------------------------------------- visual model


def test_visual_model_resolves():
    path = resolve_uri("package://tcbf_drake/vehicles/quadrotor.urdf")
    assert isinstance(path, Path)
    assert path.is_file() and path.suffix == ".urdf"
    assert "base_link" in path.read_text()


def test_geometry_diagram_builds_and_query_object_evaluates():
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    plant = builder.AddSystem(QuadrotorPlant())
    geom = QuadrotorGeometry.AddToBuilder(builder, plant, scene_graph)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()

    rng = np.random.default_rng(5)
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    R_WB = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    p_W = np.array([1.0, -2.0, 0.5])
    plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(
        QuadrotorState.pack(p_W, np.zeros(3), R_WB, np.zeros(3))
    )

    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(ctx))
    inspector = query.inspector()
    assert inspector.NumGeometriesWithRole(Role.kIllustration) == 7
    names = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds()}
    assert {n.split("::")[-1] for n in names} >= {"hub", "rotor_1", "rotor_2", "rotor_3", "rotor_4"}
    assert inspector.GetName(geom.source_id)  # our source is registered
    # The pose of the plant reaches SceneGraph: rotor 1 sits at (0.17, 0, 0.02) in B.
    (rotor_1,) = [g for n, g in names.items() if n.endswith("rotor_1")]
    X_WG = query.GetPoseInWorld(rotor_1)
    np.testing.assert_allclose(X_WG.translation(), p_W + R_WB @ [0.17, 0.0, 0.02], atol=1e-12)
    np.testing.assert_allclose(X_WG.rotation().matrix(), R_WB, atol=1e-12)
