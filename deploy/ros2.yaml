# A ROS 2 robot, everything on one machine (pip install -e '.[ros2]'): the robot bridge drives
# the base through ROS 2 (driver: ros2: TwistStamped on cmd_vel, Odometry on odom), the ROS 2
# gateway brings pedestrians (PoseArray on pedestrians) and goals (RViz 2D Goal Pose) in and
# the plan, guidance, markers and /diagnostics out; the planners talk Zenoh on loopback.
#   gmpcc launch deploy/ros2.yaml      then a goal from RViz, or: gmpcc go --to 25,0
# Topic names, namespace and frames: the `ros2` block of services/robot_bridge/config.yaml and
# services/ros2_gateway/config.yaml, or `options` here (README "On a ROS 2 robot").
namespace: gmpcc
mode: peer
lease_ms: 1000
services:
  robot_bridge:
    host: local
    rate_hz: 50
    listen: [tcp/127.0.0.1:7451]
    config: ../services/robot_bridge/config.yaml
    options: {driver: ros2}
    # a Clearpath robot on Jazzy:
    # options: {driver: ros2, ros2: {namespace: a200_0000, odom_topic: platform/odom/filtered}}
  predictor:
    host: local
    rate_hz: 20
    listen: [tcp/127.0.0.1:7452]
    config: ../services/predictor/config.yaml
  guidance:
    host: local
    rate_hz: 20
    listen: [tcp/127.0.0.1:7453]
    config: ../services/guidance/config.yaml
  mpcc:
    host: local
    rate_hz: 20
    listen: [tcp/127.0.0.1:7454]
    config: ../services/mpcc/mpcc.yaml
  ros2_gateway:
    host: local
    rate_hz: 50
    listen: [tcp/127.0.0.1:7455]
    config: ../services/ros2_gateway/config.yaml
