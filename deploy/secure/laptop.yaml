# The laptop's half of the split (deploy/laptop.yaml), TLS only (see deploy/secure/robot.yaml).
# Run on the laptop:  gmpcc launch deploy/secure/laptop.yaml --certs DIR
# DIR holds ca.pem and predictor.pem/.key, guidance.pem/.key (+ observer, operator for the tools).
namespace: gmpcc
mode: peer
zenoh_config: ../zenoh/split-peer.json5   # multicast off, connect retried every 0.25-0.5 s
lease_ms: 1000
# no `connect`: the robot's services dial these (deploy/robot.yaml), one dial per pair of
# services (two-way dialling can leave a resumed process's data undelivered: docs/faults.md)
services:
  predictor:
    host: laptop
    rate_hz: 20
    listen: [tls/10.213.0.2:7452, tls/127.0.0.1:7452]
    options:
      track_timeout_s: 4.0   # as deploy/laptop.yaml: a lost link is not a pedestrian gone
    config: ../../services/predictor/config.yaml
  guidance:
    host: laptop
    rate_hz: 10
    listen: [tls/10.213.0.2:7453, tls/127.0.0.1:7453]
    config: ../../services/guidance/config.yaml
