# A vehicle-sized sphere (radius 0.25 m) flying head-on along the straight nominal at 1 m/s,
# toward the vehicle (closing speed up to 2.5 m/s).
name: moving_head_on
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [11.0, 5.0, 2.0], radius: 0.25, velocity: [-1.0, 0.0, 0.0]}
duration: 16.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
