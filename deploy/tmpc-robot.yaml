# T-MPC++ (docs/tmpc.md), the robot's half of a robot + laptop deployment: deploy/robot.yaml
# with the MPCC as T-MPC's selecting controller (planner tmpc; it keeps planners 0, the best
# guidance trajectory's, and 4, the unguided one, so that it still decides with every worker
# lost) and one planner worker here (planner 1); the laptop (deploy/tmpc-laptop.yaml) runs the
# predictor, the guidance planner and a second worker (planners 2, 3).
# Run on the robot:  gmpcc launch deploy/tmpc-robot.yaml
# Addresses: the robot is 10.213.0.1 and the laptop 10.213.0.2, as deploy/netns.sh sets up two
# namespace "hosts" on one machine; edit them for a real network. Each service also listens on
# loopback so that `gmpcc monitor|echo|hz` on the robot reach it with no flags.
namespace: gmpcc
mode: peer
zenoh_config: zenoh/split-peer.json5   # multicast off, connect retried every 0.25-0.5 s
lease_ms: 1000            # a frozen service is reported gone after 1 s
connect:                  # the laptop's services (retried in the background until they are up)
  - tcp/10.213.0.2:7452
  - tcp/10.213.0.2:7453
  - tcp/10.213.0.2:7456   # the laptop's planner worker
services:
  robot_bridge:
    host: robot
    rate_hz: 50
    listen: [tcp/10.213.0.1:7451, tcp/127.0.0.1:7451]
    config: ../services/robot_bridge/config.yaml
    # the robot stands until `gmpcc go`; bound where missions may take it (a polygon, metres):
    # options: {geofence_m: [[-5, -10], [50, -10], [50, 10], [-5, 10]]}
  mpcc:
    host: robot
    rate_hz: 20           # the control rate h = 0.05 s
    listen: [tcp/10.213.0.1:7454, tcp/127.0.0.1:7454]
    config: ../services/mpcc/mpcc.yaml
    options:
      planner: tmpc
      tmpc:
        remote_workers: [mpcc_worker_robot, mpcc_worker_laptop]
        local_planners: [0, 4]
        remote_deadline_s: 0.04   # of the 50 ms period, the link's round trip included
    # the MPCC defaults guidance_max_age_s 0.3, predictions_forget_age_s 6, unknown_speed_mps
    # 0.25 were set by the link-cut and crash tests of this split (docs/faults.md)
  mpcc_worker_robot:
    host: robot
    module: services.mpcc_worker.node:build_node
    listen: [tcp/10.213.0.1:7455, tcp/127.0.0.1:7455]
    config: ../services/mpcc/mpcc.yaml    # the MPCC's own config: the same planners
    options: {planners: [1], nice: 10}   # below the services on the command's path
