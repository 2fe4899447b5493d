# ROS 2 gateway (services/ros2_gateway; pip install -e '.[ros2]'; README "On a ROS 2 robot").
# Topics are relative to `namespace` unless they start with /.
rate_hz: 50                  # how often ROS 2 arrivals are forwarded to Zenoh [Hz]
namespace: ""
frame_id: odom               # the frame of everything published (the odometry frame)
pedestrians_topic: pedestrians       # geometry_msgs/PoseArray, untracked (the predictor associates)
tracked_topics: []           # geometry_msgs/PoseStamped, one per tracked person: its id is its index
peds_transform: [0.0, 0.0, 0.0]      # [dx_m, dy_m, dyaw_rad]: pedestrian frame -> odometry frame
goal_pose_topic: goal_pose   # RViz 2D Goal Pose (PoseStamped) -> a 'goal' mission
goal_path_topic: gmpcc/goal_path     # nav_msgs/Path -> a 'path' mission
mission_end: stop            # stop: at rest at the end; pass: drive past it
mission_status_topic: gmpcc/mission_status   # std_msgs/String, the status as JSON
plan_topic: gmpcc/plan       # nav_msgs/Path: the MPCC plan
guidance_topic: gmpcc/guidance       # nav_msgs/Path: the selected guidance trajectory
markers_topic: gmpcc/markers         # visualization_msgs/MarkerArray
markers_period_s: 0.1
diagnostics_topic: /diagnostics      # diagnostic_msgs/DiagnosticArray, one status per service
diagnostics_period_s: 1.0
services: [robot_bridge, predictor, guidance, mpcc]
stale_after_s: 3.0           # a service whose diagnostics are older is reported stale (not alive)
