# The left brake gives 1.5 times the torque per commanded gain, the right
# its nominal torque: the walker steers left more than planned.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: brake-gain-left-x1.5
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
plant:
  brake_gain_l: 1.5
duration_s: 150
