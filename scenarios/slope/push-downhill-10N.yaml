# A 5 degree ramp (0.0873 rad), walked downhill (+x; the ground rises towards -x) with the
# paper's 10 N push: with gravity's 42.7 N the walker is pushed by 53 N. Algorithm 1 alone
# cannot hold v_bar (the issue: 0.83 m/s); the overspeed monitor bounds the speed near its
# limit (1.5 v_bar = 0.45 m/s).
name: slope-push-downhill-10N
start: [0.0, 0.0, 0.0]
goal: [12.0, 0.0, 0.0]
force:
  profile: paper
  f_p: 10.0
plant:
  slope_rad: 0.0872664626
  slope_heading_rad: 3.1415926536
duration_s: 60
