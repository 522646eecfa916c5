# A gyro 4 times noisier than the default (0.02 rad/s per sample). Its bias is learnt to
# noise / sqrt(samples) while the walker stands (the default 2 minutes: 1.8e-4 rad/s); the
# filter measures the noise while standing, so its estimate knows it.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: gyro-noise-x4
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
sensors:
  gyro: {noise_radps: 0.02, bias_radps: 0.002, period_s: 0.01}
duration_s: 150
