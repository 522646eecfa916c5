# A constant 1 N m yaw disturbance (a dragging castor, a side wind).
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: yaw-moment-1Nm
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
plant:
  yaw_moment_Nm: 1.0
duration_s: 150
