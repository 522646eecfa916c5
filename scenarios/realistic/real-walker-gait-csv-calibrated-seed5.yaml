# A real walker: a heavier user (m 80 kg, I 18.5 kg m^2, scaled from the model),
# a gait-like push (gait-force.csv: 1.1 s strides, 6-18 N), 4096-count encoders, 2 N force noise,
# 1.5 % differential slip (right), both radii 6 % small, the push 0.06 m off centre.
# The gait push from gait-force.csv; gyro and calibration; seed 5.
# Target (targets.yaml): strict: reached, goal error <= 0.15 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: real-walker-gait-csv-calibrated-seed5
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: csv, file: gait-force.csv}
plant:
  m: 80.0
  I: 18.496
  r_scale_r: 0.94
  r_scale_l: 0.94
  slip_r: 0.015
  push_offset_m: 0.06
sensors:
  encoder_cpr: 4096
  force_noise_N: 2.0
  seed: 5
controller: {calibrate: true}
duration_s: 200
