# A sphere (radius 0.4 m) crossing the straight nominal at 1 m/s, timed to meet the vehicle
# where it crosses (x = 5 m at t ≈ 5.8 s).
name: moving_crossing
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [5.0, 10.8, 2.0], radius: 0.4, velocity: [0.0, -1.0, 0.0]}
duration: 14.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
