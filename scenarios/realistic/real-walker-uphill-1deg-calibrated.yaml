# A real walker: a heavier user (m 80 kg, I 18.5 kg m^2, scaled from the model),
# a gait-like push (gait-force.csv: 1.1 s strides, 6-18 N), 4096-count encoders, 2 N force noise,
# 1.5 % differential slip (right), both radii 6 % small, the push 0.06 m off centre.
# Up a 1 degree ramp (ascending towards +y: 13.7 N back at 80 kg) with
# a 22 N push (50 % ripple); gyro and calibration; seed 7.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: real-walker-uphill-1deg-calibrated
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 22.0, ripple: 0.5}
plant:
  m: 80.0
  I: 18.496
  r_scale_r: 0.94
  r_scale_l: 0.94
  slip_r: 0.015
  push_offset_m: 0.06
  slope_rad: 0.0174532925
  slope_heading_rad: 1.5707963267948966
sensors:
  encoder_cpr: 4096
  force_noise_N: 2.0
  seed: 7
controller: {calibrate: true}
duration_s: 200
