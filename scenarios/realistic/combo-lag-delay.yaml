# A 0.1 s brake lag and a 0.05 s sensor delay together.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: combo-lag-delay
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
plant:
  brake_lag_s: 0.1
sensors:
  delay_s: 0.05
duration_s: 150
