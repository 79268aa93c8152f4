# Mesh obstacles (the convex hull of a Wavefront .obj): a shelf unit across the straight
# nominal from start to goal (planner: straight) and two boulders behind it, one of them on the
# line; the filter steers around their hulls.
name: shapes_meshes
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 1.5]
goal: [9.0, 5.0, 1.5]
obstacles:
  - {shape: mesh, file: "package://tcbf_drake/meshes/shelf.obj", center: [3.8, 5.2, 0.0], rpy_deg: [0, 0, 15]}
  - {shape: mesh, file: "package://tcbf_drake/meshes/boulder.obj", center: [6.4, 4.9, 1.5], rpy_deg: [0, 20, 40]}
  - {shape: mesh, file: "package://tcbf_drake/meshes/boulder.obj", scale: 1.3, center: [6.9, 6.4, 1.0], rpy_deg: [10, 0, -30]}
duration: 16.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
