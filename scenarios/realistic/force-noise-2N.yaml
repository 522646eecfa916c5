# 2 N of force-sensor noise (1 sigma) on the 10 N push, alone.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: force-noise-2N
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
sensors:
  force_noise_N: 2.0
  seed: 2
duration_s: 150
