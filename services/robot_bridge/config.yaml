# Robot bridge (services/robot_bridge). Units in the names; limits of the robot come from the
# world (EXPERIMENTS.md: v in [0, 3] m/s, a in [-2, 2] m/s^2, omega in [-1, 1] rad/s, braking -3 m/s^2).
rate_hz: 50                 # robot/state publication and control update [Hz]
max_substep_s: 0.005        # integration sub-step of the simulated robot [s]
driver: sim                 # sim: the simulated second-order unicycle
cmd_timeout_s: 0.25         # brake to rest when no valid command arrived for this long [s]
check_stamps: true          # also expire a command at stamp_s + valid_for_s + stamp_tolerance_s
stamp_tolerance_s: 0.1      # allowed clock offset between the sender and us [s]
braking_statuses: [braking, emergency]   # command statuses allowed the emergency deceleration
start_x_m: 0.0              # robot start [m]
start_y_m: 0.0
start_heading_rad: 0.0
start_v_mps: 0.0
path_period_s: 1.0          # path/reference republication period [s]
publish_path: true          # false: another program (gmpcc demo) publishes the path
hold_until_path: false      # true: robot at rest, commands ignored, until a path arrives
reference_path: null        # waypoints [[x_m, y_m], ...]; null: the straight road (0,0)->(25,0)
road_width_m: null          # [m]; null: the world's (6 m)
v_ref_mps: null             # preferred speed [m/s]; null: the world's (2 m/s)
