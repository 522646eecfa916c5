# No gyro (odometry alone) on the model's plant: the paper's sensors.
# Target (targets.yaml): the goal within 0.3 m and 0.15 rad at the stop. Without a gyro the
# odometry's heading is known only to estimator.odometry_yaw_sigma_radpm (0.02 rad/m, an
# uncalibrated walker's 1.4 % differential radius): walkerd stops at the goal line without
# claiming it (arrived_uncertain), honestly; and the universal targets (never reached more
# than 0.25 m off, min_gain >= 0, no positive brake power).
name: no-gyro
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
sensors:
  gyro: null
duration_s: 150
