# Default scenario: a paper-like cluttered 3D scene (Sec. 4): 12 spheres between start and
# goal (drawn once from a seeded uniform distribution). The minimum-snap curve through the
# RRT* path cuts into several spheres, so the nominal flight collides; the tCBF filter must
# prevent it.
name: forest_demo
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}   # metres, world frame, z up
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [7.15, 5.1, 2.64], radius: 0.75}
  - {center: [3.7, 8.01, 0.71], radius: 0.85}
  - {center: [2.99, 4.57, 2.07], radius: 0.63}
  - {center: [2.82, 6.09, 1.97], radius: 0.82}
  - {center: [4.69, 6.7, 2.61], radius: 0.69}
  - {center: [6.66, 7.75, 1.91], radius: 0.91}
  - {center: [4.41, 6.0, 2.2], radius: 0.89}
  - {center: [6.09, 8.63, 1.48], radius: 0.61}
  - {center: [2.75, 7.64, 1.48], radius: 0.71}
  - {center: [4.21, 5.44, 3.12], radius: 0.64}
  - {center: [6.1, 8.59, 3.25], radius: 0.59}
  - {center: [4.0, 8.25, 2.39], radius: 0.58}
duration: 14.0
seed: 0
planner: {margin: 0.05, v_max: 2.0, a_max: 3.0}
