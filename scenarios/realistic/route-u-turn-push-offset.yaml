# A U-turn (0, 0, 0) -> (0, 5, pi) (two half circles of the Dubins radius and 1 m
# straight) with the push 0.1 m left of the centre line (a yaw moment of 1 N m at
# 10 N, turning the walker the way the route turns).
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: route-u-turn-push-offset
start: [0.0, 0.0, 0.0]
goal: [0.0, 5.0, 3.141592653589793]
force: {profile: paper, f_p: 10.0}
plant:
  push_offset_m: 0.1
duration_s: 150
