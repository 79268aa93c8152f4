# A third cluttered scene (seeded draw, same distribution as forest_demo).
name: forest_c
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}   # metres, world frame, z up
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [7.15, 8.5, 1.33], radius: 0.61}
  - {center: [5.15, 1.29, 2.52], radius: 0.96}
  - {center: [4.69, 8.01, 0.72], radius: 0.9}
  - {center: [5.9, 4.41, 1.93], radius: 0.8}
  - {center: [5.02, 5.82, 2.98], radius: 0.83}
  - {center: [7.47, 7.92, 2.14], radius: 0.57}
  - {center: [5.58, 3.1, 2.11], radius: 0.84}
  - {center: [3.27, 6.08, 1.44], radius: 0.86}
  - {center: [4.54, 7.77, 3.05], radius: 0.74}
  - {center: [7.16, 2.74, 2.8], radius: 0.8}
  - {center: [4.84, 1.59, 3.18], radius: 0.78}
  - {center: [4.35, 1.09, 1.3], radius: 0.81}
duration: 14.0
seed: 0
planner: {margin: 0.05, v_max: 2.0, a_max: 3.0}
