# A 2 N push measured with 5 N of force-sensor noise (1 sigma): the noise
# is larger than the push.
# Target (targets.yaml): reached within 300 s; and the universal targets (never reached more
# than 0.25 m off, min_gain >= 0, no positive brake power).
name: push-2N-noise-5N
start: [0.0, 0.0, 1.5707963267948966]
goal: [6.0, 6.0, 1.5707963267948966]
force: {profile: paper, f_p: 2.0}
sensors:
  force_noise_N: 5.0
  seed: 1
duration_s: 300
