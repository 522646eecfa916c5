# Every sensor imperfection at once on the model's plant: 4096-count
# encoders, 2 N force noise, +0.5 N force bias, a 4x noisier gyro with a 0.01 rad/s
# bias, a 0.05 s delay.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: combo-sensors
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
sensors:
  encoder_cpr: 4096
  force_noise_N: 2.0
  force_bias_N: 0.5
  seed: 3
  gyro: {noise_radps: 0.02, bias_radps: 0.01, period_s: 0.01}
  delay_s: 0.05
duration_s: 150
