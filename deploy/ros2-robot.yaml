# The robot's half of a ROS 2 robot + laptop split: on the robot, the robot bridge with
# driver: ros2 (cmd_vel / odom stay on the robot's own DDS), the MPCC (the control loop stays
# on board) and the ROS 2 gateway (pedestrians from the robot's tracker, goals, plan, markers,
# /diagnostics); the laptop runs predictor and guidance with deploy/laptop.yaml unchanged, over
# Zenoh. Addresses as in deploy/robot.yaml (robot 10.213.0.1, laptop 10.213.0.2): edit them.
#   gmpcc launch deploy/ros2-robot.yaml          (on the robot)
#   gmpcc launch deploy/laptop.yaml              (on the laptop)
namespace: gmpcc
mode: peer
zenoh_config: zenoh/split-peer.json5
lease_ms: 1000
connect:
  - tcp/10.213.0.2:7452
  - tcp/10.213.0.2:7453
services:
  robot_bridge:
    host: robot
    rate_hz: 50
    listen: [tcp/10.213.0.1:7451, tcp/127.0.0.1:7451]
    config: ../services/robot_bridge/config.yaml
    options: {driver: ros2}
  mpcc:
    host: robot
    rate_hz: 20
    listen: [tcp/10.213.0.1:7454, tcp/127.0.0.1:7454]
    config: ../services/mpcc/mpcc.yaml
  ros2_gateway:
    host: robot
    rate_hz: 50
    listen: [tcp/10.213.0.1:7455, tcp/127.0.0.1:7455]
    config: ../services/ros2_gateway/config.yaml
