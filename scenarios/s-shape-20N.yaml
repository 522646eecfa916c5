# Section V: the S-shape from (0, 0, pi/2) to (6, 6, pi/2), f_p = 20 N (Section V's force variants).
name: s-shape-20N
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 20.0}
duration_s: 150
