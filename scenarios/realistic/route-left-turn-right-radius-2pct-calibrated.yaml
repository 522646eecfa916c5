# A left turn (0, 0, pi/2) -> (-5, 5, pi) (the S-shape turns right first) with the
# right wheel's radius 2 % small, gyro and calibration.
# Target (targets.yaml): reached, goal error <= 0.15 m; and the universal targets (never
# reached more than 0.25 m off, min_gain >= 0, no positive brake power).
name: route-left-turn-right-radius-2pct-calibrated
start: [0.0, 0.0, 1.5707963267948966]
goal: [-5.0, 5.0, 3.141592653589793]
force: {profile: paper, f_p: 10.0}
plant:
  r_scale_r: 0.98
controller: {calibrate: true}
duration_s: 150
