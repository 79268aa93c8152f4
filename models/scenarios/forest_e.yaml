# A fifth cluttered scene (seeded draw, same distribution as forest_demo).
name: forest_e
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}   # metres, world frame, z up
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [2.81, 2.68, 1.4], radius: 0.96}
  - {center: [4.08, 5.68, 3.38], radius: 0.91}
  - {center: [3.84, 1.38, 3.25], radius: 0.59}
  - {center: [7.24, 4.42, 2.91], radius: 0.66}
  - {center: [5.43, 4.37, 1.59], radius: 0.94}
  - {center: [2.95, 5.82, 2.94], radius: 0.58}
  - {center: [7.28, 6.73, 2.92], radius: 0.61}
  - {center: [5.16, 5.44, 1.34], radius: 0.57}
  - {center: [5.27, 7.21, 2.97], radius: 0.61}
  - {center: [5.96, 4.75, 3.41], radius: 0.72}
  - {center: [6.88, 5.34, 2.23], radius: 0.6}
  - {center: [6.76, 4.08, 2.31], radius: 0.63}
duration: 14.0
seed: 0
planner: {margin: 0.05, v_max: 2.0, a_max: 3.0}
