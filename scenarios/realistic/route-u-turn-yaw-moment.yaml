# A U-turn (0, 0, 0) -> (0, 5, pi) against a constant -1 N m yaw moment (turning the
# walker right while the route turns left).
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: route-u-turn-yaw-moment
start: [0.0, 0.0, 0.0]
goal: [0.0, 5.0, 3.141592653589793]
force: {profile: paper, f_p: 10.0}
plant:
  yaw_moment_Nm: -1.0
duration_s: 150
