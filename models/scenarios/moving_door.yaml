# A doorway on the straight nominal with a sliding door (a box on a path): it closes the
# doorway from t = 1.5 s to t = 7 s, then opens again. The vehicle must wait in front of it.
name: moving_door
bounds: {lower: [0, 0, 0], upper: [10, 10, 3]}
start: [1.0, 5.0, 1.5]
goal: [9.0, 5.0, 1.5]
obstacles:
  - {shape: box, center: [5.0, 2.0, 1.5], size: [0.2, 4.0, 3.0]}
  - {shape: box, center: [5.0, 8.0, 1.5], size: [0.2, 4.0, 3.0]}
  - shape: box
    size: [0.2, 2.2, 3.0]
    path: {times: [0.0, 1.5, 7.0, 8.5], positions: [[5.4, 7.5, 1.5], [5.4, 5.0, 1.5], [5.4, 5.0, 1.5], [5.4, 7.5, 1.5]]}
duration: 20.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
