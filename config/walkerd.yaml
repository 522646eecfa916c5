# walkerd configuration. SI units everywhere, angles in radians.
# Defaults are the paper's Section V values; every key is validated on load
# (walkerd/config.py): an unknown key, a wrong type or an out-of-range value is an error.

robot:                 # the walker model of eqs. (4)-(10)
  m: 50.0              # mass, kg
  I: 11.56             # yaw moment of inertia about the rear-axle centre, kg m^2
  r: 0.0616            # wheel radius, m
  b: 0.34              # half the distance between the rear wheels, m

controller:            # Algorithm 1 and the planner (Section IV)
  # kind: the controller walker-sim runs (a scenario's controller.kind overrides it):
  # flatness, Algorithm 1 (the daemon's; walkerd run and demo refuse anything else), or
  # path_follower, the hybrid bang-bang path follower (section path_follower below).
  kind: flatness
  v_bar: 0.3           # walking speed limit, m/s
  w_bar: 0.2           # turning speed limit, rad/s
  F_min: 0.1           # below this push force the gains are Kc, N
  v_min: 0.03          # below this speed the gains are Kc, m/s
  Kc: [0.08, 0.08]     # constant damping gains (K_r, K_l), N m s/rad (the safe state)
                       # checked on load: equal within 10 % (it must not steer), and damping
                       # enough that a walker let go at v_bar coasts at most 1 m on it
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

path_follower:         # the hybrid bang-bang path follower (controller.kind: path_follower;
                       # walker-sim only; docs/path-follower.md). Each wheel's gain is Kc (brake
                       # off) or K_brake (on); one brake on turns the walker on a circle
  turn_radius_m: 0.6   # of this radius, m: K_brake = Kc (R + b) / (R - b) (0.289 here);
                       # 1.2 (0.143) is smoother but cannot hold the path against a 1 N m
                       # yaw moment or a push 6 cm off centre (docs/path-follower.md)
  approach_distance_m: 0.5   # farther than this from the path: approach phase, m
  follow_distance_m: 0.3     # within this: follow phase (below approach_distance_m), m
  approach_angle_rad: 0.6    # approach phase: head towards the path at this angle, rad
  follow_gain_per_m: 2.0     # follow phase: the heading error wanted is atan(-k l), 1/m
  approach_band_rad: 0.15    # hysteresis of the heading error's switching law, approach, rad
  follow_band_rad: 0.08      # and follow phase, rad
  lead_s: 1.5          # the heading error is predicted this far ahead (the yaw's lag), s
  speed_band_mps: 0.1  # speed brake (both gains x speed_gain_factor) on above v_bar, off
  speed_gain_factor: 2.0     # below v_bar - speed_band_mps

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
  tick_period_s: 0.01      # loop period on absolute deadlines, s; at most 1/1.25 of
                           # BrakeCommand's timeout in walker.dbc (40 ms)
  replan_budget_s: 0.005   # CPU time a replan may take; over it the last plan (or Kc) is kept, s
  fault_clear_s: 1.0       # a fault latches (Kc) until all inputs are healthy this long, s
                           # (at least the longest input timeout in walker.dbc plus a tick)
  max_lost_frames: 3       # frames a message's E2E counter may skip before it counts as an error
  max_plan_age_s: 1.0      # a held plan older than this (replans over budget) is not used: Kc, s
                           # (from controller.replan_period_s to controller.window_s)
  # Encoder plausibility: a step implying a wheel (at the ground: rad/s x r) faster than
  # max_wheel_speed_mps, or accelerating faster than max_wheel_accel_mps2 (plus one count of
  # quantisation per step), is not motion: IMPLAUSIBLE_MOTION, the frame is not integrated.
  # A walker does not reach 2 m/s; the brakes at torque_max_Nm stop it at 7.8 m/s^2 at most.
  max_wheel_speed_mps: 2.0      # m/s
  max_wheel_accel_mps2: 10.0    # m/s^2
  rebase_frames: 10        # so many implausible frames in a row, plausible among themselves (a node
                           # restart: its counts reset), become the new baseline; the pose is uncertain
  # max_pivot_rad: a wheel standing (within 2 counts) while the other turns, with force on the
  # handle, is WHEEL_STUCK once the other has turned more than a pivot by this angle about the
  # standing wheel explains: 2 b phi at the ground (0.34 m for b = 0.34 m). A user may swing
  # the walker round one wheel briefly; a larger pivot costs only Kc until the wheel turns.
  max_pivot_rad: 0.5       # rad
  repeat_window_frames: 20 # a message's last frames over which repeated E2E counters are counted
  max_repeated_frames: 2   # more repeated in that window, or one whose bytes differ from the frame
                           # it repeats: DUPLICATE_SENDER (a second sender, one counter ahead)
  status_period_s: 0.1     # ControllerStatus period, s
  heartbeat_period_s: 0.1  # Heartbeat_PC period, s
  # (each from the tick period to half of its message's timeout in walker.dbc, 150 ms)
  health_period_s: 10.0    # period of the health log line, s
  speed_window_frames: 4   # encoder frames (at the node's own period) over which v, w are estimated
  brake_mismatch_s: 0.1    # BrakeStatus (mode, torques) may disagree with the last command this
                           # long (the node's latency; its own fallback is not a disagreement), s
  brake_torque_tol_Nm: 1.0 # a reported torque off the commanded K * wheel speed by more disagrees, N m
  control_socket: /run/walkerd/control.sock  # local control socket (walkerd goal / status); null: none
  record: null             # path of a tick recording (JSON lines) for bit-identical replay; null: off
                           # (under the unit: in /var/log/walkerd, the LogsDirectory=). Never
                           # truncated: a restart or a rotation starts NAME.1.rec, NAME.2.rec, ...
  record_max_bytes: 67108864  # a recording file is rotated at this size (64 MiB), B
  record_files: 8          # recording files kept, the oldest removed (8 x 64 MiB at most)
  # state_dir: the directory of the pose snapshot pose.json, written every state_period_s, so
  # that a restart mid-walk resumes at the saved pose (marked uncertain) instead of start_pose.
  # The unit passes --state-dir /var/lib/walkerd (its StateDirectory=); null: no persistence.
  state_dir: null
  state_period_s: 0.5      # period of the pose snapshot (temp file, fsync, rename), s
  resume_max_age_s: 30.0   # a snapshot older than this is not resumed from: STANDBY/POSE_UNKNOWN
                           # until a new goal if it had a goal, s
  resume_max_speed_mps: 1.5  # the first encoder frame after a resume is motion only if its step
                             # from the saved counts means at most this mean speed, m/s
  start_pose: [0.0, 0.0, 0.0]  # pose where odometry starts [x m, y m, theta rad]
  goal: null               # goal pose at start-up [x m, y m, theta rad]; null: wait for one
  # (both within path.workspace_m, headings within one turn)
  log_format: json         # json (journald) or console
  # log_priority_prefix: each line starts with its syslog priority <N> (info 6, warning 4,
  # error 3), which journald strips and keeps (SyslogLevelPrefix=yes), so that
  # `journalctl -u walkerd -p warning` shows the warnings and faults. auto: when stdout is
  # the journal ($JOURNAL_STREAM names it); always; never.
  log_priority_prefix: auto
  # control_group: besides root and walkerd's own user, the group (name or gid) whose
  # processes may use the control socket (their gid, or listed members of it); null: none.
  # Under the unit (PrivateUsers=) only the walkerd group can be named; see docs/deployment.md.
  control_group: null
  lock_memory: try         # mlockall at start-up (no page faults to disk in a tick): off, try
                           # (a failure is a warning) or required (a failure: exit 2)
  gc_young_every_ticks: 100  # Python's collector runs only here: gc.collect(0) between ticks every
                             # this many ticks (after gc.freeze() of the start-up); 0: automatic
  gc_full_period_s: 10.0   # and a full collection between ticks this often, s

monitor:               # physical safety monitors (ISO 13482 speed control): they raise the damping,
                       # equally on both wheels (never a lock, never steering), towards brake.K_max
  enabled: true
  overspeed_factor: 1.5     # speed limit = this x controller.v_bar (0.45 m/s); above it the gain
                            # grows in proportion to the excess ...
  overspeed_band_mps: 1.0   # ... reaching K_max this far above the limit, m/s (a wide band keeps
                            # the loop stable with the speed estimate's 20-30 ms lag)
  release_rise_mps: 0.02    # no push (|F| < F_min) and the speed has risen this much above its
                            # lowest since the push ended: a runaway (rolling downhill), m/s
  release_speed_mps: 0.05   # no push and faster than this, m/s ...
  release_time_s: 5.0       # ... for longer than this: a runaway too, s (must exceed the Kc
                            # coast-down from the limit on level ground, 2.6 s at 50 kg, 3.1 s
                            # at 60 kg: checked on load; 5 s leaves room for heavier walkers)
  ramp_s: 0.5               # the monitor's gain moves by at most K_max in this time, s
  quiet_s: 1.0              # an episode (one warning event) ends after this long without acting, s
