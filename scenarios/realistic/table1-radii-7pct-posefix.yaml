# Table I's condition: both wheel radii 7 % below the model, on the S-shape. Remedy: an external
# localiser's pose fix at 1 Hz (5 cm, 0.02 rad), no calibration and no gyro (the fixes
# alone must correct the odometry).
# Target (targets.yaml): reached, goal error <= 0.15 m; and the universal targets (never
# reached more than 0.25 m off, min_gain >= 0, no positive brake power).
name: table1-radii-7pct-posefix
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
plant:
  r_scale_r: 0.93
  r_scale_l: 0.93
sensors:
  gyro: null
  pose_fix: {period_s: 1.0, noise_m: 0.05, noise_rad: 0.02}
duration_s: 150
