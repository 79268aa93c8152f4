# A low ceiling (a half-space) over a bench (a box) on the straight nominal: over the bench
# the free band between the inflated bench top (1.75 m) and the inflated ceiling (1.95 m) is
# 0.2 m; around it, 3 m aside.
name: shapes_low_ceiling
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 1.5]
goal: [9.0, 5.0, 1.5]
obstacles:
  - {shape: halfspace, point: [0, 0, 2.3], normal: [0, 0, -1]}
  - {shape: box, center: [5.0, 5.0, 0.7], size: [1.0, 6.0, 1.4]}
duration: 16.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
