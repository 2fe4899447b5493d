# Everything on this machine, TLS only: deploy/local.yaml's four peer processes on loopback, each
# proving its own identity (mutual TLS against the certificates' CA) and each enforcing the
# access rules of common/security.py on what it receives (docs/security.md).
#   gmpcc certs ~/.gmpcc/certs                  # once: a private CA and one certificate per identity
#   gmpcc launch deploy/secure/local.yaml --certs ~/.gmpcc/certs
#   gmpcc monitor --certs ~/.gmpcc/certs        # the tools connect to these endpoints by default
# Ports differ from deploy/local.yaml's, so a plain and a secure launch can run side by side.
namespace: gmpcc
mode: peer
lease_ms: 1000
services:
  robot_bridge:
    host: local
    rate_hz: 50
    listen: [tls/127.0.0.1:7461]
    config: ../../services/robot_bridge/config.yaml
  predictor:
    host: local
    rate_hz: 20
    listen: [tls/127.0.0.1:7462]
    config: ../../services/predictor/config.yaml
  guidance:
    host: local
    rate_hz: 20
    listen: [tls/127.0.0.1:7463]
    config: ../../services/guidance/config.yaml
  mpcc:
    host: local
    rate_hz: 20
    listen: [tls/127.0.0.1:7464]
    config: ../../services/mpcc/mpcc.yaml
