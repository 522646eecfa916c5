# No faults on the nodes: kill the daemon mid-walk and the brake node's own timeout
# (BrakeCommand, 50 ms in the DBC) applies Kc: the walker is left damped.
name: daemon-killed
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
duration_s: 60
