# A second cluttered scene (seeded draw, same distribution as forest_demo).
name: forest_b
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}   # metres, world frame, z up
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [4.77, 1.62, 1.42], radius: 0.7}
  - {center: [6.27, 4.65, 0.53], radius: 0.75}
  - {center: [6.08, 1.0, 1.75], radius: 0.88}
  - {center: [5.99, 2.4, 3.37], radius: 0.74}
  - {center: [4.89, 3.73, 2.85], radius: 0.9}
  - {center: [2.72, 4.5, 2.33], radius: 0.92}
  - {center: [4.4, 2.34, 0.92], radius: 0.53}
  - {center: [5.47, 3.74, 1.07], radius: 0.96}
  - {center: [3.73, 3.01, 1.89], radius: 0.84}
  - {center: [6.75, 5.41, 1.93], radius: 0.56}
  - {center: [7.11, 7.09, 0.71], radius: 0.65}
  - {center: [6.61, 2.54, 1.4], radius: 0.8}
duration: 14.0
seed: 0
planner: {margin: 0.05, v_max: 2.0, a_max: 3.0}
