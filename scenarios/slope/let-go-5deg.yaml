# A 5 degree ramp (0.0873 rad), the walker facing downhill (+x; the ground rises towards -x).
# The user holds it back (a 40 N pull against gravity's 42.7 N: it creeps at 0.06 m/s on Kc),
# then lets go at 5 s. On Kc alone it runs away at m g r^2 sin(a) / (2 Kc) = 1.01 m/s; the
# moving-without-push monitor raises the damping to K_max, where it creeps at 0.016 m/s.
name: slope-let-go-5deg
start: [0.0, 0.0, 0.0]
goal: [30.0, 0.0, 0.0]
force:
  profile: steps
  times: [0.0, 5.0]
  levels: [-40.0, 0.0]
plant:
  slope_rad: 0.0872664626
  slope_heading_rad: 3.1415926536
duration_s: 25
