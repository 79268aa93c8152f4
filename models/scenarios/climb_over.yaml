# A straight nominal path that skims the top of a sphere resting below it: the filter must
# push the vehicle up (more thrust along (p − c)), the mirror image of `overhang`.
name: climb_over
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 1.4]
goal: [9.0, 5.0, 1.4]
obstacles:
  - {center: [5.0, 5.0, 0.2], radius: 1.2}
duration: 12.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
