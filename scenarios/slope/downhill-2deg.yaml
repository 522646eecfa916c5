# Section V's S-shape with the paper's 10 N push on a 2 degree ramp (0.0349 rad) that
# descends towards +y (its steepest ascent points to -y): gravity adds up to 17.1 N to the
# push along the route.
name: slope-downhill-2deg
start: [0.0, 0.0, 1.5707963]
goal: [6.0, 6.0, 1.5707963]
force:
  profile: paper
  f_p: 10.0
plant:
  slope_rad: 0.0349065850
  slope_heading_rad: -1.5707963
duration_s: 90
