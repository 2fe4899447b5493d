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
