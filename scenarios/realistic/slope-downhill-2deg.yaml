# The S-shape on a 2 degree ramp (0.0349 rad) descending towards +y (its
# steepest ascent points to -y): gravity adds up to 17 N to the 10 N push.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: slope-downhill-2deg
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
plant:
  slope_rad: 0.0349065850
  slope_heading_rad: -1.5707963267948966
duration_s: 120
