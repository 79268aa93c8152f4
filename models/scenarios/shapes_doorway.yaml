# A room split by a wall (two boxes) with a 1.4 m doorway off the straight line; RRT* plans
# through the doorway with the same geometry the filter uses (0.7 m free once both jambs are
# inflated by the body radius and the margin).
name: shapes_doorway
bounds: {lower: [0, 0, 0], upper: [10, 10, 3]}
start: [1.0, 5.0, 1.5]
goal: [9.0, 5.0, 1.5]
obstacles:
  - {shape: box, center: [5.0, 3.0, 1.5], size: [0.2, 6.0, 3.0]}
  - {shape: box, center: [5.0, 8.7, 1.5], size: [0.2, 2.6, 3.0]}
duration: 20.0
seed: 1
planner: {algorithm: rrt_star, v_max: 1.5, a_max: 2.0}
