# A push 0.06 m off centre, a -0.5 N m yaw moment and a 1 degree cross
# slope (ascending towards +x) together.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
# The push (20 N) is larger than the slope's pull along the route (8.6 N at most) plus the
# braking that holds the heading against the yaw moment (|M| / b = 1.7 N / 0.34 m = 5 N): at
# 10 N a passive walker can only crawl (0.02 m/s).
name: combo-offset-yaw-cross-slope
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 20.0}
plant:
  push_offset_m: 0.06
  yaw_moment_Nm: -0.5
  slope_rad: 0.0174532925
  slope_heading_rad: 0.0
duration_s: 150
