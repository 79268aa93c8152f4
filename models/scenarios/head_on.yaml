# Head-on approach at constant altitude: the nominal path is the straight line from start to
# goal (planner: straight), through a sphere centred on it at the same altitude. In the
# paper's instance only the thrust along the body axis enters A(x2), and (p − c)·R e3 ≈ 0 in
# level flight, so the filter has almost no authority here: a known limitation.
name: head_on
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 2.0]
goal: [9.0, 5.0, 2.0]
obstacles:
  - {center: [5.0, 5.0, 2.0], radius: 0.8}
duration: 12.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
