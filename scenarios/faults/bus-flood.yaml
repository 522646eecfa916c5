# A babbling node: 2000 frames/s of the unknown id 0x7FF for 5 s (UNKNOWN_ID at the
# daemon, which must keep its 10 ms tick), then every node goes silent for good at 20 s.
name: bus-flood
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
duration_s: 60
faults:
  - {kind: flood, start_s: 2.0, duration_s: 5.0, rate_hz: 2000, flood_id: 0x7FF}
  - {kind: silent, node: all, start_s: 20.0}
