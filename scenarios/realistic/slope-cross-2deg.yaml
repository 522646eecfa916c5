# The S-shape across a 2 degree ramp ascending towards +x: the route's
# straight leg climbs and its end descends; mostly a cross slope. The push (20 N) is larger
# than the slope's pull along the climbing leg (17 N x cos 45 deg = 12 N): it can be walked.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: slope-cross-2deg
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 20.0}
plant:
  slope_rad: 0.0349065850
  slope_heading_rad: 0.0
duration_s: 150
