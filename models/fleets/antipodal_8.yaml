# Eight vehicles on a circle of radius 4 m, each flying straight to the opposite point: every
# nominal runs through the centre (the classic deadlock). Each vehicle's braking filter keeps
# its half of every pair's barrier (tcbf_drake.fleet); the roundabout takes them around.
name: antipodal_8
bounds: {lower: [0, 0, 0], upper: [12, 12, 4]}
obstacles: []
fleet: {pattern: antipodal, count: 8, radius: 4.0, center: [6.0, 6.0, 2.0]}
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
duration: 18.0
