# T-MPC++ (docs/tmpc.md) on this machine: deploy/local.yaml plus two planner workers
# (`gmpcc service mpcc_worker`), each a process answering the MPCC's problems through Zenoh.
# The MPCC (planner tmpc) keeps planners 0 (the best guidance trajectory's) and 4 (the unguided
# one), so that it still decides with every worker lost; the workers hold 1 and 2, 3.
#   gmpcc launch deploy/tmpc-local.yaml        gmpcc demo --method tmpc (uses this file)
namespace: gmpcc
mode: peer
lease_ms: 1000
services:
  robot_bridge:
    host: local
    rate_hz: 50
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
    options: {consistency_from_plan: true}   # the class of the selected plan (method tmpc)
  mpcc:
    host: local
    rate_hz: 20
    listen: [tcp/127.0.0.1:7454]
    config: ../services/mpcc/mpcc.yaml
    options:
      planner: tmpc
      tmpc:
        remote_workers: [mpcc_worker_a, mpcc_worker_b]
        local_planners: [0, 4]
        remote_deadline_s: 0.04    # of the 50 ms period; a later answer is dropped
  mpcc_worker_a:
    host: local
    module: services.mpcc_worker.node:build_node
    listen: [tcp/127.0.0.1:7455]
    config: ../services/mpcc/mpcc.yaml    # the MPCC's own config: the same planners
    options: {planners: [1], nice: 10}   # below the services on the command's path
  mpcc_worker_b:
    host: local
    module: services.mpcc_worker.node:build_node
    listen: [tcp/127.0.0.1:7456]
    config: ../services/mpcc/mpcc.yaml
    options: {planners: [2, 3], nice: 10}   # below the services on the command's path
