# T-MPC++ (docs/tmpc.md), the laptop's half (see deploy/tmpc-robot.yaml): deploy/laptop.yaml
# with the guidance planner's consistency following the selected plan's class (method tmpc)
# and a planner worker (planners 2, 3) answering the robot's MPCC through Zenoh.
# Run on the laptop:  gmpcc launch deploy/tmpc-laptop.yaml
# The guidance planner runs slower than on one machine (10 Hz instead of 20 Hz): its
# trajectories cross the network, and the MPCC on the robot tracks the newest one it has.
namespace: gmpcc
mode: peer
zenoh_config: zenoh/split-peer.json5   # multicast off, connect retried every 0.25-0.5 s
lease_ms: 1000
# no `connect`: the robot's services dial these (deploy/robot.yaml), one dial per pair of
# services (two-way dialling can leave a resumed process's data undelivered: docs/faults.md)
services:
  predictor:
    host: laptop
    rate_hz: 20
    listen: [tcp/10.213.0.2:7452, tcp/127.0.0.1:7452]
    options:
      # keep a track this long without detections: the detections come from the robot across
      # the link, and a lost link is not a pedestrian gone. With the predictor's default 1 s a
      # 3 s cut deleted every track, and after the link came back the new tracks started at
      # zero velocity, so the MPCC saw the approaching pedestrians standing still for its first
      # plans (docs/faults.md). A pedestrian who really left is dropped 4 s later
      track_timeout_s: 4.0
    config: ../services/predictor/config.yaml
  guidance:
    host: laptop
    rate_hz: 10
    listen: [tcp/10.213.0.2:7453, tcp/127.0.0.1:7453]
    config: ../services/guidance/config.yaml
    options: {consistency_from_plan: true}   # the class of the selected plan (method tmpc)
  mpcc_worker_laptop:
    host: laptop
    module: services.mpcc_worker.node:build_node
    listen: [tcp/10.213.0.2:7456, tcp/127.0.0.1:7456]
    config: ../services/mpcc/mpcc.yaml    # the MPCC's own config: the same planners
    options: {planners: [2, 3], nice: 10}   # below the services on the command's path
