# A 2 degree ramp (0.0349 rad) walked uphill (+x) with a 30 N push, larger than gravity's
# 17.1 N pull. At the goal the user lets go and the walker rolls back downhill (on Kc alone
# towards 0.41 m/s backwards); the moving-without-push monitor holds it.
name: slope-push-uphill-2deg
start: [0.0, 0.0, 0.0]
goal: [2.0, 0.0, 0.0]
force:
  profile: paper
  f_p: 30.0
plant:
  slope_rad: 0.0349065850
  slope_heading_rad: 0.0
duration_s: 60
