# The robot's half of the split (deploy/robot.yaml), TLS only: the same services, addresses and
# ports, every link mutual TLS against the certificates' CA, every service enforcing the access
# rules of common/security.py on what it receives (docs/security.md). Run on the robot:
#   gmpcc launch deploy/secure/robot.yaml --certs DIR
# DIR holds ca.pem and robot_bridge.pem/.key, mpcc.pem/.key (+ observer for the tools), made with
#   gmpcc certs DIR --san 10.213.0.1 --san 10.213.0.2      (the addresses below; edit both)
# The names are checked: each certificate must name the address its peers connect to.
namespace: gmpcc
mode: peer
zenoh_config: ../zenoh/split-peer.json5   # multicast off, connect retried every 0.25-0.5 s
lease_ms: 1000
connect:                  # the laptop's services
  - tls/10.213.0.2:7452
  - tls/10.213.0.2:7453
services:
  robot_bridge:
    host: robot
    rate_hz: 50
    listen: [tls/10.213.0.1:7451, tls/127.0.0.1:7451]
    config: ../../services/robot_bridge/config.yaml
  mpcc:
    host: robot
    rate_hz: 20
    listen: [tls/10.213.0.1:7454, tls/127.0.0.1:7454]
    config: ../../services/mpcc/mpcc.yaml
