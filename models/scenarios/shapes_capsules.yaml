# A slalom of capsules (tilted bars, radius 0.15 m, 2 m long) across the straight nominal.
name: shapes_capsules
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {shape: capsule, center: [3.0, 5.2, 2.0], radius: 0.15, length: 2.0, rpy_deg: [60, 0, 0]}
  - {shape: capsule, center: [5.0, 4.8, 2.0], radius: 0.15, length: 2.0, rpy_deg: [-60, 0, 0]}
  - {shape: capsule, center: [7.0, 5.0, 2.1], radius: 0.15, length: 2.0, rpy_deg: [90, 0, 0]}
duration: 14.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
