# A noisy, biased handle sensor that produces NaNs (sent as an out-of-range raw pattern with
# valid = 0), corrupt CRCs on 20 % of its frames for 2 s, and 30 ms of latency for 2 s.
name: force-faults
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
sensors: {force_noise_N: 0.3, force_bias_N: 0.2, seed: 7}
duration_s: 60
faults:
  - {kind: nan, node: force, message: HandleForce, start_s: 4.0, duration_s: 0.2}
  - {kind: corrupt_crc, node: force, start_s: 6.0, duration_s: 2.0, probability: 0.2}
  - {kind: delay, node: force, message: HandleForce, start_s: 10.0, duration_s: 2.0,
     delay_s: 0.03}
