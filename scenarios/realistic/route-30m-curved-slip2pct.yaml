# A 30 m curved walk (0, 0, 0) -> (22, 14, pi): 24 m straight and a U-turn (Dubins
# LSL), with 2 % differential slip (right wheel) and the gyro (default).
# Target (targets.yaml): reached, goal error <= 0.5 m; and the universal targets (never
# reached more than 0.25 m off, min_gain >= 0, no positive brake power).
name: route-30m-curved-slip2pct
start: [0.0, 0.0, 0.0]
goal: [22.0, 14.0, 3.141592653589793]
force: {profile: paper, f_p: 10.0}
plant:
  slip_r: 0.02
duration_s: 250
