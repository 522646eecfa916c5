# walkerd configuration. SI units everywhere, angles in radians.
# Defaults are the paper's Section V values; every key is validated on load
# (walkerd/config.py): an unknown key, a wrong type or an out-of-range value is an error.

robot:                 # the walker model of eqs. (4)-(10)
  m: 50.0              # mass, kg
  I: 11.56             # yaw moment of inertia about the rear-axle centre, kg m^2
  r: 0.0616            # wheel radius, m
  b: 0.34              # half the distance between the rear wheels, m

controller:            # Algorithm 1 and the planner (Section IV)
  v_bar: 0.3           # walking speed limit, m/s
  w_bar: 0.2           # turning speed limit, rad/s
  F_min: 0.1           # below this push force the gains are Kc, N
  v_min: 0.03          # below this speed the gains are Kc, m/s
  Kc: [0.08, 0.08]     # constant damping gains (K_r, K_l), N m s/rad (the safe state)
  p_min: 0.1           # lower bound of the passive index (21): slow down below it
  p_max: 0.3           # upper bound of the passive index: speed up above it
  beta: 0.9            # speed up only while v < beta v_bar and |w| < beta w_bar; in (0.5, 1)
  rho_d: 0.9           # slow-down ratio, s = rho_d^n; in (0, 1)
  rho_i: 1.1           # speed-up ratio, s = rho_i^n; > 1
  n_max: 100           # most scaling iterations
  # alpha: time constant of the speed scaling (18), s. The paper gives none. It sets how
  # fast a scaled plan reaches its new speed s v: the acceleration applied now is
  # (s - 1) v / alpha. 1 s lets the walker go from rest to 0.27 m/s within a few seconds
  # while keeping the passive index within [p_min, p_max] at 2-20 N pushes; much shorter
  # values make the gains jump between replans, much longer ones make the speed-up and
  # slow-down branches too weak to hold v_bar and w_bar.
  alpha: 1.0
  replan_period_s: 0.25  # replan period dt, s (Section V)
  window_s: 2.0        # look-ahead window over which Algorithm 1 tests p, v and |w|, s
  window_samples: 41   # samples in that window (50 ms apart)
  tf_grid: 24          # candidates per pass of the t_f search of (16) (three passes)
  quadrature_nodes: 16 # Gauss-Legendre nodes for the integral of (16)

path:                  # Dubins waypoints and the stop criterion
  # turning_radius: the Dubins radius, m. The paper gives none. Bounds (docs/paper-notes.md):
  # above I / (m b) = 0.68 m (m b - I |k| > 0) and at least v_bar / w_bar = 1.5 m. At the
  # 1.5 m bound the S-shape arrives at its first waypoint turning too hard and too slow;
  # 2.0 m leaves |w| = v / R = 0.135 rad/s at 0.27 m/s, a third below w_bar, and gives the
  # RSL word with the two waypoints of Section V.
  turning_radius: 2.0
  # max_leg_m: a Dubins segment longer than this is split into equal legs, m. Each plan runs
  # from the current state to the next waypoint; its start keeps the walker's turn rate, and
  # over a long leg (a 26 m straight: a 96 s plan) that turn carries on and the walker drifts
  # off the path. The S-shape's legs (at most 4.9 m) are not split.
  max_leg_m: 5.0
  workspace_m: 1000.0      # a goal with |x| or |y| beyond this is rejected (logged), m
  switch_distance_m: 0.25  # advance to the next waypoint within this distance, m
  hold_distance_m: 0.25    # this close to the goal, sample the last plan instead of replanning, m
  goal_tolerance_m: 0.05   # goal reached within this distance (or on crossing the goal line), m

brake:                 # the servo brakes, wheel side
  K_max: 5.0           # largest gain ever commanded, N m s/rad
  torque_max_Nm: 12.0  # largest brake torque at the wheel, N m (servo torque x gear)
  gear_ratio: 2.5      # servo-to-wheel gear (Section II)

bus:                   # the CAN bus, as python-can names it (walkerd reads no python-can config)
  interface: socketcan # python-can interface (virtual for tests and the demo)
  channel: can0
  bitrate: 500000      # bit/s; set on the link by systemd-networkd, not by walkerd

daemon:                # the real-time loop (walkerd run)
  tick_period_s: 0.01      # loop period on absolute deadlines, s
  replan_budget_s: 0.005   # CPU time a replan may take; over it the last plan (or Kc) is kept, s
  fault_clear_s: 1.0       # a fault latches (Kc) until all inputs are healthy this long, s
  max_lost_frames: 3       # frames a message's E2E counter may skip before it counts as an error
  max_plan_age_s: 1.0      # a held plan older than this (replans over budget) is not used: Kc, s
  max_wheel_speed_rad_s: 100.0  # an encoder step implying a faster wheel is invalid (node reset), rad/s
  status_period_s: 0.1     # ControllerStatus period, s
  heartbeat_period_s: 0.1  # Heartbeat_PC period, s
  health_period_s: 10.0    # period of the health log line, s
  speed_window_frames: 4   # encoder frames (at the node's own period) over which v, w are estimated
  control_socket: /run/walkerd/control.sock  # local control socket (walkerd goal / status); null: none
  record: null             # path of a tick recording (JSON lines) for bit-identical replay; null: off
  start_pose: [0.0, 0.0, 0.0]  # pose where odometry starts [x m, y m, theta rad]
  goal: null               # goal pose at start-up [x m, y m, theta rad]; null: wait for one
  log_format: json         # json (journald) or console
