# A gyro bias of 0.02 rad/s (10 times the default) to be learnt.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: gyro-bias-0.02
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
sensors:
  gyro: {noise_radps: 0.005, bias_radps: 0.02, period_s: 0.01}
duration_s: 150
