# Table I's condition: the right wheel slipping 1.5 % (its encoder over-counts), on the S-shape. Remedy: the gyro
# (default) and the walker calibrated first (controller.calibrate: calibration walks
# in the rig measure the effective radii and half track).
# Target (targets.yaml): reached, goal error <= 0.15 m; and the universal targets (never
# reached more than 0.25 m off, min_gain >= 0, no positive brake power).
name: table1-right-slip-1.5pct-calibrated
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
plant:
  slip_r: 0.015
controller: {calibrate: true}
duration_s: 150
