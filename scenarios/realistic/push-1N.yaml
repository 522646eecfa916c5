# A 1 N push (the paper's profile at f_p 1 N): little force to brake,
# slow walking; the goal must still be reached.
# Target (targets.yaml): reached within 300 s; and the universal targets (never reached more
# than 0.25 m off, min_gain >= 0, no positive brake power).
name: push-1N
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 1.0}
duration_s: 300
