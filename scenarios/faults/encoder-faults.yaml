# The S-shape with the encoder node misbehaving: a second of silence (EncoderData and its
# heartbeat time out), every 5th frame dropped for 4 s (counts are accumulated: no distance
# is lost), frozen counts for 0.5 s, and a counter-15 frame (out of range) every second.
name: encoder-faults
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 10.0}
duration_s: 60
faults:
  - {kind: silent, node: encoder, start_s: 5.0, duration_s: 1.0}
  - {kind: drop, node: encoder, message: EncoderData, start_s: 8.0, duration_s: 4.0, every: 5}
  - {kind: freeze, node: encoder, message: EncoderData, start_s: 14.0, duration_s: 0.5}
  - {kind: out_of_range, node: encoder, message: EncoderData, start_s: 16.0, duration_s: 4.0,
     every: 100}
