# Narrow passage: a gap between two large spheres, one above the other, with the straight
# nominal path cutting through the lower sphere's top; the filter must keep the vehicle in
# the gap (free height between the inflated spheres: 0.5 m).
name: narrow_passage
bounds: {lower: [0, 0, 0], upper: [10, 10, 5]}
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [5.0, 5.0, 0.6], radius: 1.5}
  - {center: [5.0, 5.0, 4.8], radius: 1.5}
duration: 12.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
