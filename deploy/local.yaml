# Everything on this machine: four peer processes on loopback, no router.
# Each service listens on its own loopback port and connects to those listed before it (a full
# mesh, each pair dialled from one side);
# `gmpcc monitor|echo|hz|inject` connect to these endpoints by default.
#   gmpcc launch deploy/local.yaml
namespace: gmpcc
mode: peer
lease_ms: 1000            # a frozen service is reported gone after 1 s
services:
  robot_bridge:
    host: local
    rate_hz: 50           # simulated robot integration and state publishing
    listen: [tcp/127.0.0.1:7451]
    config: ../services/robot_bridge/config.yaml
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
    rate_hz: 20           # the control rate h = 0.05 s (EXPERIMENTS.md)
    listen: [tcp/127.0.0.1:7454]
    config: ../services/mpcc/mpcc.yaml
