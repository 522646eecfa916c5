# A weak right brake (x0.7) and the left wheel slipping 1.5 %, calibrated
# (gyro on).
# Target (targets.yaml): reached, goal error <= 0.15 m; and the universal targets (never
# reached more than 0.25 m off, min_gain >= 0, no positive brake power).
name: combo-brake-gain-slip-calibrated
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
plant:
  brake_gain_r: 0.7
  slip_l: 0.015
controller: {calibrate: true}
duration_s: 150
