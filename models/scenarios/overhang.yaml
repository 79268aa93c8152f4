# A straight nominal path that grazes the underside of a sphere hanging above it: the filter
# must push the vehicle down (thrust acts along (p − c)).
name: overhang
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 1.5]
goal: [9.0, 5.0, 1.5]
obstacles:
  - {center: [5.0, 5.0, 2.6], radius: 1.0}
duration: 12.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
