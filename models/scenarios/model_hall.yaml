# Obstacles from a Drake model file: the pillar hall (models/worlds/pillar_hall.sdf: six
# pillars, a bench and a lamp in one static SDFormat model), whose collision geometries the
# loader turns into obstacles; the straight nominal from start to goal (planner: straight)
# runs through it.
name: model_hall
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 1.5]
goal: [9.0, 5.0, 1.5]
obstacles: []
models:
  - {file: "package://tcbf_drake/worlds/pillar_hall.sdf", translation: [5.0, 5.0, 0.0], rpy_deg: [0, 0, 10]}
duration: 16.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
