# A 30 m straight walk (0, 0, 0) -> (30, 0, 0) with 2 % differential slip (right
# wheel): odometry alone turns the heading by 2 % of the distance over the track; the
# gyro (default) holds it.
# Target (targets.yaml): reached, goal error <= 0.5 m; and the universal targets (never
# reached more than 0.25 m off, min_gain >= 0, no positive brake power).
name: route-30m-straight-slip2pct
start: [0.0, 0.0, 0.0]
goal: [30.0, 0.0, 0.0]
force: {profile: paper, f_p: 10.0}
plant:
  slip_r: 0.02
duration_s: 250
