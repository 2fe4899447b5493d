# Robot bridge (services/robot_bridge). Units in the names; limits of the robot come from the
# world (EXPERIMENTS.md: v in [0, 3] m/s, a in [-2, 2] m/s^2, omega in [-1, 1] rad/s, braking -3 m/s^2).
rate_hz: 50                 # robot/state publication and control update [Hz]
max_substep_s: 0.005        # integration sub-step of the simulated robot [s]
driver: sim                 # sim: the simulated second-order unicycle; ros2: a ROS 2 base (below)
ros2:                       # driver: ros2 (pip install -e '.[ros2]'; README "On a ROS 2 robot")
  namespace: ""             # topics below are relative to it unless they start with /
  cmd_vel_topic: cmd_vel    # the plan's velocity set-point (v, omega) out
  cmd_vel_stamped: true     # geometry_msgs/TwistStamped; false: plain geometry_msgs/Twist
  cmd_vel_frame_id: base_link
  odom_topic: odom          # nav_msgs/Odometry in; the robot starts where it says
  odom_frame_id: odom       # the frame of the robot, the missions and the pedestrians
  odom_max_age_s: 0.2       # odometry older than this: the base is stopped [s]
  odom_wait_s: 30           # at start, wait this long for the first odometry [s]
cmd_timeout_s: 0.25         # brake to rest when no valid command arrived for this long [s]
check_stamps: true          # also expire a command at stamp_s + valid_for_s + stamp_tolerance_s
stamp_tolerance_s: 0.1      # allowed clock offset between the sender and us [s]
braking_statuses: [braking, emergency]   # command statuses allowed the emergency deceleration
start_x_m: 0.0              # robot start [m]
start_y_m: 0.0
start_heading_rad: 0.0
start_v_mps: 0.0
# Missions (gmpcc go / cancel / status): the robot is held at rest until one is active.
path_period_s: 1.0          # the active mission's path/reference republication period [s]
road_width_m: null          # a mission's road width when it gives none [m]; null: the world's (6 m)
v_ref_mps: null             # a mission's preferred speed when it gives none [m/s]; null: the world's (2 m/s)
goal_tolerance_m: 0.3       # a 'stop' mission succeeds at rest this close to its end point [m]
stop_decel_mps2: 1.0        # 'stop': the bridge caps the speed at sqrt(2 a d), d left to the end [m/s^2]
mission_time_limit_s: 600   # time limit of a mission that gives none [s]
no_progress_s: 10           # abort when the progress along the path stalls this long [s] (0: never)
progress_min_m: 0.1         # progress that counts [m]
fault_s: 5                  # abort when commands are missing or of a fault status this long [s] (0: never)
fault_statuses: [braking:internal-error, braking:bad-state, braking:bad-path]
geofence_m: null            # polygon [[x_m, y_m], ...] missions must stay inside; null: no fence
status_period_s: 1.0        # mission/status period, besides every change [s]
# The safety layer: every command is rolled forward and checked against the pedestrians the
# bridge knows and the geofence before it is applied (services/robot_bridge/safety.py).
safety:
  enabled: true
  horizon_s: 1.0            # rollout length [s]
  commit_s: 0.05            # an input surely acts this long before the next check (a tick and
                            # room for a late one; the bridge adds how late its ticks have come) [s]
  rollout_dt_s: 0.05        # rollout sample step [s]
  stop_margin_m: 0.05       # clearance kept beyond both radii [m]
  speed_factors: [0.8, 0.6, 0.4, 0.2, 0.0]   # scaled speeds tried before braking (fractions)
  predictions_max_age_s: 0.5      # predictions older than this [s] are stale ...
  predictions_sigmas: 1.0         # a predicted disc grows by this many std of its position ...
  predictions_margin_max_m: 0.1   # ... by at most this [m]
  detections_max_age_s: 0.5       # ... then raw detections younger than this [s]; else none
  detections_window_s: 1.0  # a detected pedestrian: straight-line fit to its track over this [s]
  detections_margin_m: 0.1        # extra margin on raw detections (their noise, no Kalman filter) [m]
  geofence: road            # road: reference path and width; polygon; none
  geofence_polygon_m: null  # with geofence polygon: vertices [[x_m, y_m], ...]
  geofence_margin_m: 0.002  # the robot's disc kept this far inside the geofence [m] (the arc
                            # between two rollout samples bulges up to ~1 mm past their chord)
  walking_speed_mps: 0.2     # a pedestrian predicted slower stands (when the layer weighs braking against the command)
  tolerance_m: 0.001        # numerical slack of "no nearer" for what is already too near [m]
