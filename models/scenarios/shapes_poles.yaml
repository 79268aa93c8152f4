# A forest of poles (cylinders from the floor to 4 m, radius 0.12 m), three of them on the
# straight nominal from start to goal (planner: straight): the filter steers around them.
name: shapes_poles
bounds: {lower: [0, 0, 0], upper: [10, 10, 4.5]}
start: [1.0, 5.0, 1.5]
goal: [9.0, 5.0, 1.5]
obstacles:
  - {shape: cylinder, center: [3.0, 5.0, 2.0], radius: 0.12, length: 4.0}
  - {shape: cylinder, center: [4.5, 4.1, 2.0], radius: 0.12, length: 4.0}
  - {shape: cylinder, center: [5.0, 5.05, 2.0], radius: 0.12, length: 4.0}
  - {shape: cylinder, center: [5.5, 6.0, 2.0], radius: 0.12, length: 4.0}
  - {shape: cylinder, center: [6.5, 4.4, 2.0], radius: 0.12, length: 4.0}
  - {shape: cylinder, center: [7.0, 5.0, 2.0], radius: 0.12, length: 4.0}
  - {shape: cylinder, center: [7.5, 5.9, 2.0], radius: 0.12, length: 4.0}
  - {shape: cylinder, center: [3.5, 3.5, 2.0], radius: 0.12, length: 4.0}
  - {shape: cylinder, center: [3.8, 6.4, 2.0], radius: 0.12, length: 4.0}
# 24 s: a vehicle held in the pocket in front of two poles escapes by the escalated
# roundabout after 2 s of stall and arrives at about 20 s (16 s, the earlier budget, ends it
# on its way round).
duration: 24.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
