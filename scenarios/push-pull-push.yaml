# Section VI's push-pull-push on the S-shape: push (paper profile, 10 N), pull -5 N for 3 s
# from t = 12 s, no force for 2 s, then push again. The gains must stay Kc (damping) while
# pulled or slow, the brakes must never add energy, and the goal is still reached.
name: push-pull-push
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: push-pull-push, f_p: 10.0, pull_at: 12.0, pull_N: -5.0, pull_s: 3.0, pause_s: 2.0}
duration_s: 150
