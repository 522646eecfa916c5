# The effective half track 3 % wider than the model (odometry turns 3 %
# less than the walker does); gyro (default), no calibration.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: half-track-3pct-wide
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
plant:
  b_scale: 1.03
duration_s: 150
