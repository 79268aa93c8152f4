"""Drop the quadrotor from hover with a constant rotor command and show it in meshcat.

A QuadrotorPlant starts at rest at 3 m with every rotor at 90 % of the hover command, so it
sinks with constant acceleration -0.1 g; the flight is recorded and saved as a standalone
HTML replay.

    python diagrams/drop_from_hover.py [--out drop_from_hover.html] [--duration 2]
"""

import argparse

import numpy as np
from pydrake.geometry import MeshcatVisualizer, SceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from tcbf_drake.quadrotor import QuadrotorGeometry, QuadrotorPlant, QuadrotorState, load_vehicle
from tcbf_drake.simconfig import make_simulator
from tcbf_drake.viz import start_meshcat


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="drop_from_hover.html")
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args(argv)
    params = load_vehicle()
    meshcat = start_meshcat()
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("quadrotor", QuadrotorPlant(params))
    command = builder.AddNamedSystem(
        "rotor_command", ConstantVectorSource(np.full(4, 0.9 * params.hover_omega2))
    )
    builder.Connect(command.get_output_port(), plant.get_rotor_speeds_squared_input_port())
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    QuadrotorGeometry.AddToBuilder(builder, plant, scene_graph)
    vis = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    sim = make_simulator(diagram)
    plant.GetMyMutableContextFromRoot(sim.get_mutable_context()).SetContinuousState(
        QuadrotorState.hover((0.0, 0.0, 3.0))
    )
    vis.StartRecording()
    sim.AdvanceTo(args.duration)
    vis.StopRecording()
    vis.PublishRecording()
    with open(args.out, "w") as f:
        f.write(meshcat.StaticHtml())
    z = plant.GetMyContextFromRoot(sim.get_context()).get_continuous_state_vector()[2]
    z_closed = 3.0 - 0.05 * params.gravity * args.duration**2  # z0 − ½ (0.1 g) t²
    print(f"z({args.duration:g} s) = {z:.4f} m (closed form {z_closed:.4f} m); replay: {args.out}")


if __name__ == "__main__":
    main()
