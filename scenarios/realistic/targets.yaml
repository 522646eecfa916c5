# The target each scenario of this suite is held to (walker-sim --suite scenarios/realistic).
# Keys: goal_error_m (reached, the goal within this, m), heading_error_rad (rad),
# strict (reached, goal within 0.25 m and heading within 0.15 rad), reach_within_s
# (reached within this, s); a scenario with several is held to all. Every run is also
# held to the universal targets: never reached more than 0.25 m off, min_gain >= 0,
# max_brake_power_W <= 1e-9 (walkerd/sim/suite.py).
brake-gain-both-x0.5.yaml: {strict: true}
brake-gain-both-x2.yaml: {strict: true}
brake-gain-left-x1.5.yaml: {strict: true}
brake-gain-right-x0.5.yaml: {strict: true}
brake-lag-0.1s.yaml: {strict: true}
brake-lag-0.3s.yaml: {strict: true}
combo-brake-gain-slip-calibrated.yaml: {goal_error_m: 0.15}
combo-lag-delay.yaml: {strict: true}
combo-offset-yaw-cross-slope.yaml: {strict: true}
combo-sensors.yaml: {strict: true}
encoder-4096.yaml: {strict: true}
force-bias-1N.yaml: {strict: true}
force-noise-2N.yaml: {strict: true}
gyro-10Hz.yaml: {strict: true}
gyro-bias-0.02.yaml: {strict: true}
gyro-noise-x4.yaml: {strict: true}
half-track-3pct-wide.yaml: {strict: true}
no-gyro.yaml: {goal_error_m: 0.3, heading_error_rad: 0.15}
nominal.yaml: {strict: true, goal_error_m: 0.1}
push-1.5N.yaml: {reach_within_s: 300}
push-0.05N-below-floor.yaml: {}
push-1N.yaml: {reach_within_s: 300}
push-2N-noise-5N.yaml: {reach_within_s: 300}
push-offset-left-0.06m.yaml: {strict: true}
push-offset-left-0.1m.yaml: {strict: true}
push-offset-right-0.1m.yaml: {strict: true}
real-walker-30m-calibrated.yaml: {goal_error_m: 0.5}
real-walker-calibrated-seed1.yaml: {goal_error_m: 0.15, strict: true}
real-walker-calibrated-seed2.yaml: {goal_error_m: 0.15, strict: true}
real-walker-calibrated-seed3-slip2pct.yaml: {goal_error_m: 0.15, strict: true}
real-walker-gait-csv-calibrated-seed5.yaml: {goal_error_m: 0.15, strict: true}
real-walker-gait-csv-coarse-fix-seed6.yaml: {strict: true}
real-walker-posefix-calibrated-seed4.yaml: {goal_error_m: 0.15, strict: true}
real-walker-posefix-seed1.yaml: {goal_error_m: 0.15, strict: true}
real-walker-servo-calibrated.yaml: {strict: true}
real-walker-uphill-1deg-calibrated.yaml: {strict: true}
route-30m-curved-slip2pct.yaml: {goal_error_m: 0.5}
route-30m-straight-slip2pct.yaml: {goal_error_m: 0.5}
route-left-turn-nominal.yaml: {strict: true}
route-left-turn-right-radius-2pct-calibrated.yaml: {goal_error_m: 0.15}
route-u-turn-push-offset.yaml: {strict: true}
route-u-turn-yaw-moment.yaml: {strict: true}
sensor-delay-0.05s.yaml: {strict: true}
sensor-delay-0.1s.yaml: {strict: true}
slope-cross-2deg.yaml: {strict: true}
slope-downhill-2deg.yaml: {strict: true}
slope-uphill-1deg-15N.yaml: {strict: true}
slope-uphill-2deg-25N.yaml: {strict: true}
table1-radii-6pct-calibrated.yaml: {goal_error_m: 0.15}
table1-radii-6pct-posefix.yaml: {goal_error_m: 0.15}
table1-radii-7pct-calibrated.yaml: {goal_error_m: 0.15}
table1-radii-7pct-posefix.yaml: {goal_error_m: 0.15}
table1-radii-8pct-calibrated.yaml: {goal_error_m: 0.15}
table1-radii-8pct-posefix.yaml: {goal_error_m: 0.15}
table1-right-radius-1.5pct-calibrated.yaml: {goal_error_m: 0.15}
table1-right-radius-1.5pct-posefix.yaml: {goal_error_m: 0.15}
table1-right-radius-2pct-calibrated.yaml: {goal_error_m: 0.15}
table1-right-radius-2pct-posefix.yaml: {goal_error_m: 0.15}
table1-right-slip-1.5pct-calibrated.yaml: {goal_error_m: 0.15}
table1-right-slip-1.5pct-posefix.yaml: {goal_error_m: 0.15}
table1-right-slip-2pct-calibrated.yaml: {goal_error_m: 0.15}
table1-right-slip-2pct-posefix.yaml: {goal_error_m: 0.15}
yaw-moment-1Nm.yaml: {strict: true}
