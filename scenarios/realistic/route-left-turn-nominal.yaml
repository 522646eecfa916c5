# A left turn (0, 0, pi/2) -> (-5, 5, pi) with the model's plant and default sensors.
# Target (targets.yaml): strict: reached, goal error <= 0.25 m, heading error <= 0.15 rad;
# and the universal targets (never reached more than 0.25 m off, min_gain >= 0, no positive
# brake power).
name: route-left-turn-nominal
start: [0.0, 0.0, 1.5707963267948966]
goal: [-5.0, 5.0, 3.141592653589793]
force: {profile: paper, f_p: 10.0}
duration_s: 150
