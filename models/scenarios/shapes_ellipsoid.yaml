# A flattened ellipsoid (a boulder, semi-axes 1.2 × 0.8 × 0.5 m, yawed 30°) centred on the
# straight nominal.
name: shapes_ellipsoid
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {shape: ellipsoid, center: [5.0, 5.0, 2.0], radii: [1.2, 0.8, 0.5], rpy_deg: [0, 0, 30]}
duration: 14.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
