#!/usr/bin/env bash
# Two "hosts" on one machine: network namespaces gmpcc-robot and gmpcc-laptop joined by a veth
# pair, so the robot/laptop split of deploy/robot.yaml and deploy/laptop.yaml can be tried (and
# tested) without a second machine. Needs root (ip netns). Traffic stays inside the two
# namespaces: nothing is routed to or from the host's own network.
#
#   deploy/netns.sh up [PREFIX]      create  PREFIX-robot (10.213.0.1) and PREFIX-laptop (10.213.0.2)
#   deploy/netns.sh down [PREFIX]    delete both (also removes the veth pair)
#   deploy/netns.sh cut [PREFIX]     take the link down (simulates Wi-Fi loss)
#   deploy/netns.sh restore [PREFIX] bring the link back up
#   deploy/netns.sh exec robot|laptop CMD... [PREFIX via GMPCC_NETNS_PREFIX]
#
# Then, in two terminals:
#   sudo ip netns exec gmpcc-robot  gmpcc launch deploy/robot.yaml
#   sudo ip netns exec gmpcc-laptop gmpcc launch deploy/laptop.yaml
set -euo pipefail
cmd=${1:-}
prefix=${2:-${GMPCC_NETNS_PREFIX:-gmpcc}}
robot_ip=${GMPCC_ROBOT_IP:-10.213.0.1}
laptop_ip=${GMPCC_LAPTOP_IP:-10.213.0.2}
robot_ns="$prefix-robot"
laptop_ns="$prefix-laptop"
# veth names are limited to 15 characters: name them by a checksum of the whole prefix, so that
# two prefixes sharing their first characters (test runs: gmpcc-t1a2b..., gmpcc-t1a2c...) do
# not collide while the pair is briefly in the host's namespace
sum=$(printf '%s' "$prefix" | cksum | cut -d' ' -f1)
veth_robot="gv${sum}r"
veth_laptop="gv${sum}l"

case "$cmd" in
  up)
    ip netns add "$robot_ns"
    ip netns add "$laptop_ns"
    ip link add "$veth_robot" type veth peer name "$veth_laptop"
    ip link set "$veth_robot" netns "$robot_ns"
    ip link set "$veth_laptop" netns "$laptop_ns"
    ip -n "$robot_ns" addr add "$robot_ip/30" dev "$veth_robot"
    ip -n "$laptop_ns" addr add "$laptop_ip/30" dev "$veth_laptop"
    for ns in "$robot_ns" "$laptop_ns"; do ip -n "$ns" link set lo up; done
    ip -n "$robot_ns" link set "$veth_robot" up
    ip -n "$laptop_ns" link set "$veth_laptop" up
    echo "$robot_ns $robot_ip <-> $laptop_ns $laptop_ip"
    ;;
  down)
    ip netns del "$robot_ns" 2>/dev/null || true
    ip netns del "$laptop_ns" 2>/dev/null || true
    # an `up` that failed half-way may have left the pair in the host's namespace
    ip link del "$veth_robot" 2>/dev/null || true
    ;;
  cut)
    ip -n "$robot_ns" link set "$veth_robot" down
    ;;
  restore)
    ip -n "$robot_ns" link set "$veth_robot" up
    ;;
  exec)
    side=${2:?robot or laptop}
    shift 2
    prefix=${GMPCC_NETNS_PREFIX:-gmpcc}
    exec ip netns exec "$prefix-$side" "$@"
    ;;
  *)
    sed -n '2,17p' "$0"
    exit 2
    ;;
esac
