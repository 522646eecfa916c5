# The S-shape of Section V with the default sensors (gyro on) and the model's plant:
# the reference row of the suite.
# Target (targets.yaml): strict: reached, goal error <= 0.1 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: nominal
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
duration_s: 150
