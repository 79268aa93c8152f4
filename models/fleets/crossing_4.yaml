# Four vehicles listed one by one: two pairs crossing head-on and at right angles through a
# pillar in the middle (straight nominals through it and through each other).
name: crossing_4
bounds: {lower: [0, 0, 0], upper: [12, 12, 4]}
obstacles:
  - {shape: cylinder, center: [6.0, 6.0, 2.0], radius: 0.3, length: 4.0}
vehicles:
  - {start: [1.5, 6.0, 1.5], goal: [10.5, 6.0, 1.5]}
  - {start: [10.5, 6.2, 1.5], goal: [1.5, 6.2, 1.5]}
  - {start: [6.2, 1.5, 1.5], goal: [6.2, 10.5, 1.5]}
  - {start: [5.8, 10.5, 1.5], goal: [5.8, 1.5, 1.5]}
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
duration: 18.0
