# A fourth cluttered scene (seeded draw, same distribution as forest_demo).
name: forest_d
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}   # metres, world frame, z up
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [6.67, 5.77, 1.37], radius: 0.52}
  - {center: [7.37, 5.77, 2.87], radius: 0.96}
  - {center: [5.94, 2.52, 3.44], radius: 0.64}
  - {center: [5.65, 5.65, 2.3], radius: 0.77}
  - {center: [7.48, 5.02, 2.81], radius: 0.75}
  - {center: [7.49, 8.83, 1.68], radius: 0.66}
  - {center: [6.81, 7.39, 2.57], radius: 0.7}
  - {center: [4.45, 2.05, 2.38], radius: 0.54}
  - {center: [3.87, 6.25, 0.54], radius: 0.92}
  - {center: [2.86, 5.19, 2.14], radius: 0.61}
  - {center: [7.28, 3.73, 2.01], radius: 0.93}
  - {center: [5.78, 4.08, 0.79], radius: 0.98}
duration: 14.0
seed: 0
planner: {margin: 0.05, v_max: 2.0, a_max: 3.0}
