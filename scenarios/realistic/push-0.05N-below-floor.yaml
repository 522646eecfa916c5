# A 0.05 N push, below controller.F_min (0.1 N, the documented floor of guidance): the gains
# stay Kc, the walker creeps (Kc balances 0.05 N at 1.2 mm/s) and never gets near the goal.
# Target (targets.yaml): the universal targets only: never reached (so never a false
# arrival), min_gain >= 0, no positive brake power.
name: push-0.05N-below-floor
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 0.05}
duration_s: 300
