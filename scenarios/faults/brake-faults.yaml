# The brake node's status frames: repeated counters, skipped counters, truncated frames,
# then an out-of-range mode, each for a second; the brake law itself keeps working.
name: brake-faults
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
duration_s: 60
faults:
  - {kind: repeat_counter, node: brake, message: BrakeStatus, start_s: 3.0, duration_s: 1.0,
     every: 3}
  - {kind: skip_counter, node: brake, message: BrakeStatus, start_s: 5.0, duration_s: 1.0,
     extra: 2}
  - {kind: wrong_dlc, node: brake, start_s: 7.0, duration_s: 1.0, dlc: 5}
  - {kind: out_of_range, node: brake, message: BrakeStatus, signal: mode, start_s: 9.0,
     duration_s: 1.0}
