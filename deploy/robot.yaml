# The robot's half of a robot + laptop deployment: the robot runs the bridge to its motors
# (robot_bridge) and the controller (mpcc); the laptop (deploy/laptop.yaml) runs the heavier
# predictor and guidance planner. Run on the robot:  gmpcc launch deploy/robot.yaml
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
services:
  robot_bridge:
    host: robot
    rate_hz: 50
    listen: [tcp/10.213.0.1:7451, tcp/127.0.0.1:7451]
    config: ../services/robot_bridge/config.yaml
  mpcc:
    host: robot
    rate_hz: 20           # the control rate h = 0.05 s
    listen: [tcp/10.213.0.1:7454, tcp/127.0.0.1:7454]
    config: ../services/mpcc/mpcc.yaml
    options:
      # guidance older than this -> LMPCC on the reference path (a dead, frozen or unreachable
      # guidance planner; docs/faults.md). The switch comes at the first MPCC tick after the
      # last trajectory's stamp + this limit: with the MPCC's default 0.5 s it came 0.51-0.54 s
      # after the last trajectory (measured), more than the 0.5 s allowed after a crash that
      # strikes just after one; 0.3 s (3 missed periods of the 10 Hz guidance) keeps it well within
      guidance_max_age_s: 0.3
      # predictions older than predictions_max_age_s (0.5 s) mark the pedestrians unknown (speed
      # capped at unknown_speed_mps) but keep constraining the plan, extrapolated along the pedestrians'
      # velocities, until this age. With the MPCC's default 2 s a 3 s cut of the laptop link
      # left the robot blind for its last second and it drove into a pedestrian it had been
      # avoiding (measured, docs/faults.md); 6 s is the predictions' own horizon (N_PRM)
      predictions_forget_age_s: 6.0
      # speed cap while the pedestrians are unknown (predictions older than 0.5 s: predictor
      # dead, laptop link lost). The slower the robot creeps towards pedestrians it cannot see,
      # the more time the planners have once the link is back: a 3 s cut just before a head-on
      # encounter left 0.055-0.072 m of clearance at 0.25 m/s (3 runs), -0.004-0.037 m at the
      # MPCC's default 0.5 m/s (6 runs, one graze), measured
      unknown_speed_mps: 0.25
