# Default scenario: a paper-like cluttered 3D scene (Sec. 4). A wall of spheres with one gap
# forces a sharp turn; the RRT* path threads the gap, and the minimum-snap curve through it cuts
# the corner into the spheres at the gap's edge (the nominal flight collides). Clutter before
# and after the wall.
name: forest_demo
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}   # metres, world frame, z up
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [5.0, 0.9, 1.0], radius: 1.0}
  - {center: [5.0, 2.7, 1.0], radius: 1.0}
  - {center: [5.0, 4.5, 1.0], radius: 1.0}
  - {center: [5.0, 6.3, 1.0], radius: 1.0}
  - {center: [5.0, 0.9, 3.0], radius: 1.0}
  - {center: [5.0, 2.7, 3.0], radius: 1.0}
  - {center: [5.0, 4.5, 3.0], radius: 1.0}
  - {center: [5.0, 6.3, 3.0], radius: 1.0}
  - {center: [2.5, 7.5, 2.2], radius: 0.6}
  - {center: [7.6, 7.6, 1.6], radius: 0.6}
  - {center: [7.8, 3.0, 2.4], radius: 0.7}
duration: 20.0
seed: 0
planner: {margin: 0.05}
