#!/usr/bin/env bash
# Two "hosts" on one machine: network namespaces gmpcc-robot and gmpcc-laptop, each with one
# veth pair into a third namespace gmpcc-link that joins them (a bridge, or the shaped link), so
# the robot/laptop split of deploy/robot.yaml and deploy/laptop.yaml can be tried (and tested)
# without a second machine. Needs root (ip netns). Traffic stays inside the three namespaces:
# nothing is routed to or from the host's own network.
#
#   deploy/netns.sh up [PREFIX]      create  PREFIX-robot (10.213.0.1), PREFIX-laptop (10.213.0.2)
#                                    and PREFIX-link between them
#   deploy/netns.sh down [PREFIX]    delete them (and the veth pairs; stops a shaping relay)
#   deploy/netns.sh cut [PREFIX]     take the link down (simulates Wi-Fi loss)
#   deploy/netns.sh restore [PREFIX] bring the link back up
#   deploy/netns.sh shape DELAY JITTER LOSS [PREFIX]   e.g. shape 40ms 20ms 2%: every packet,
#                                    each way, waits DELAY +- JITTER (uniform) and is lost with
#                                    probability LOSS (netem, or deploy/shaped_link.py where the
#                                    kernel has no netem; GMPCC_SHAPE_WITH=relay forces the latter)
#   deploy/netns.sh shape off [PREFIX]  the plain link again
#   deploy/netns.sh exec robot|laptop|link CMD... [PREFIX via GMPCC_NETNS_PREFIX]
#
# Then, in two terminals:
#   sudo ip netns exec gmpcc-robot  gmpcc launch deploy/robot.yaml
#   sudo ip netns exec gmpcc-laptop gmpcc launch deploy/laptop.yaml
set -euo pipefail
cmd=${1:-}
case "$cmd" in
  shape) if [ "${2:-}" = off ]; then prefix=${3:-}; else prefix=${5:-}; fi ;;
  exec) prefix= ;;
  *) prefix=${2:-} ;;
esac
prefix=${prefix:-${GMPCC_NETNS_PREFIX:-gmpcc}}
robot_ip=${GMPCC_ROBOT_IP:-10.213.0.1}
laptop_ip=${GMPCC_LAPTOP_IP:-10.213.0.2}
robot_ns="$prefix-robot"
laptop_ns="$prefix-laptop"
link_ns="$prefix-link"
# veth names are limited to 15 characters: name them by a checksum of the whole prefix, so that
# two prefixes sharing their first characters (test runs: gmpcc-t1a2b..., gmpcc-t1a2c...) do
# not collide while the pairs are briefly in the host's namespace
sum=$(printf '%s' "$prefix" | cksum | cut -d' ' -f1)
veth_robot="gv${sum}r"    # in the robot's namespace, its peer gw...r in the link's
veth_laptop="gv${sum}l"   # in the laptop's namespace, its peer gw...l in the link's
port_robot="gw${sum}r"
port_laptop="gw${sum}l"
bridge=gmlink
gso_max_segs_default=65535   # a veth's
here=$(cd "$(dirname "$0")" && pwd)
run_dir=${GMPCC_RUN_DIR:-/run/gmpcc}
relay_pidfile="$run_dir/$prefix-relay.pid"
relay_log="$run_dir/$prefix-relay.log"

in_link() { ip netns exec "$link_ns" "$@"; }

stop_relay() {
  [ -f "$relay_pidfile" ] || return 0
  local pid
  pid=$(cat "$relay_pidfile")
  # only the relay this prefix started (the PID of a dead one may have been reused)
  if tr '\0' ' ' < "/proc/$pid/cmdline" 2>/dev/null | grep -q "shaped_link.py relay --ports $port_robot"; then
    kill -TERM "$pid"
    for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.05; done
    kill -0 "$pid" 2>/dev/null && kill -KILL "$pid"
  fi
  rm -f "$relay_pidfile"
}

segments_per_frame() {   # N: the hosts' TCP puts at most N packets in one frame
  ip -n "$robot_ns" link set "$veth_robot" gso_max_segs "$1"
  ip -n "$laptop_ns" link set "$veth_laptop" gso_max_segs "$1"
}

unshape() {
  stop_relay
  segments_per_frame "$gso_max_segs_default"
  in_link tc qdisc del dev "$port_robot" root 2>/dev/null || true
  in_link tc qdisc del dev "$port_laptop" root 2>/dev/null || true
  in_link ip link set "$port_robot" master "$bridge"
  in_link ip link set "$port_laptop" master "$bridge"
}

start_relay() {   # DELAY_MS JITTER_MS LOSS_PCT: the two ports leave the bridge to the relay
  mkdir -p "$run_dir"
  in_link ip link set "$port_robot" nomaster
  in_link ip link set "$port_laptop" nomaster
  # stdin/stdout/stderr away from the caller's pipes: a caller waiting for our output would
  # otherwise wait for the relay
  setsid ip netns exec "$link_ns" "${GMPCC_PYTHON:-python3}" "$here/shaped_link.py" relay \
    --ports "$port_robot" "$port_laptop" --delay-ms "$1" --jitter-ms "$2" --loss-pct "$3" \
    --pidfile "$relay_pidfile" < /dev/null > "$relay_log" 2>&1 &
  local starter=$!
  for _ in $(seq 200); do   # up to 10 s for a fresh interpreter on a loaded machine
    [ -f "$relay_pidfile" ] && return 0
    kill -0 "$starter" 2>/dev/null || break
    sleep 0.05
  done
  echo "the relay did not start:" >&2
  cat "$relay_log" >&2
  kill -KILL "$starter" 2>/dev/null || true
  in_link ip link set "$port_robot" master "$bridge"   # the plain link again
  in_link ip link set "$port_laptop" master "$bridge"
  return 1
}

ms() {   # 40ms -> 40 (netem's forms: 40ms, 0.04s, 40000us)
  case "$1" in
    *ms) echo "${1%ms}" ;;
    *us) awk "BEGIN { print ${1%us} / 1000 }" ;;
    *s) awk "BEGIN { print ${1%s} * 1000 }" ;;
    *) echo "bad time '$1' (e.g. 40ms)" >&2; return 1 ;;
  esac
}

case "$cmd" in
  up)
    ip netns add "$robot_ns"
    ip netns add "$laptop_ns"
    ip netns add "$link_ns"
    ip link add "$veth_robot" type veth peer name "$port_robot"
    ip link add "$veth_laptop" type veth peer name "$port_laptop"
    ip link set "$veth_robot" netns "$robot_ns"
    ip link set "$veth_laptop" netns "$laptop_ns"
    ip link set "$port_robot" netns "$link_ns"
    ip link set "$port_laptop" netns "$link_ns"
    ip -n "$robot_ns" addr add "$robot_ip/30" dev "$veth_robot"
    ip -n "$laptop_ns" addr add "$laptop_ip/30" dev "$veth_laptop"
    ip -n "$link_ns" link add "$bridge" type bridge
    ip -n "$link_ns" link set "$port_robot" master "$bridge"
    ip -n "$link_ns" link set "$port_laptop" master "$bridge"
    for ns in "$robot_ns" "$laptop_ns" "$link_ns"; do ip -n "$ns" link set lo up; done
    ip -n "$link_ns" link set "$bridge" up
    ip -n "$link_ns" link set "$port_robot" up
    ip -n "$link_ns" link set "$port_laptop" up
    ip -n "$robot_ns" link set "$veth_robot" up
    ip -n "$laptop_ns" link set "$veth_laptop" up
    echo "$robot_ns $robot_ip <-> $link_ns <-> $laptop_ns $laptop_ip"
    ;;
  down)
    stop_relay
    ip netns del "$robot_ns" 2>/dev/null || true
    ip netns del "$laptop_ns" 2>/dev/null || true
    ip netns del "$link_ns" 2>/dev/null || true
    # an `up` that failed half-way may have left the pairs in the host's namespace
    ip link del "$veth_robot" 2>/dev/null || true
    ip link del "$veth_laptop" 2>/dev/null || true
    rm -f "$relay_log"
    ;;
  cut)
    # both ends lose their carrier, as the robot's and the laptop's radios would
    ip -n "$robot_ns" link set "$veth_robot" down
    ip -n "$link_ns" link set "$port_laptop" down
    ;;
  restore)
    ip -n "$link_ns" link set "$port_laptop" up
    ip -n "$robot_ns" link set "$veth_robot" up
    ;;
  shape)
    if [ "${2:-}" = off ]; then
      unshape
      echo "$link_ns: plain link"
      exit 0
    fi
    delay=${2:?DELAY e.g. 40ms}
    jitter=${3:?JITTER e.g. 20ms}
    loss=${4:?LOSS e.g. 2%}
    delay_ms=$(ms "$delay")
    jitter_ms=$(ms "$jitter")
    case "$loss" in *%) loss_pct=${loss%\%} ;; *) echo "bad loss '$loss' (e.g. 2%)" >&2; exit 2 ;; esac
    unshape
    # one IP packet per frame, as on a real link, so that delay and loss strike packets one by
    # one (a veth passes TCP's offloaded segments of up to 64 KB as one frame). Connections
    # opened before the shape keep their larger frames until they reconnect
    segments_per_frame 1
    # netem on both ports delays each direction; without it (no sch_netem in the kernel), the
    # relay does the same in user space
    netem=(netem delay "$delay" "$jitter" loss "$loss")
    if [ "${GMPCC_SHAPE_WITH:-}" != relay ] && in_link tc qdisc add dev "$port_robot" root "${netem[@]}" 2>/dev/null; then
      in_link tc qdisc add dev "$port_laptop" root "${netem[@]}"
      echo "$link_ns: $delay +- $jitter, $loss loss each way (netem)"
    else
      start_relay "$delay_ms" "$jitter_ms" "$loss_pct"
      echo "$link_ns: $delay +- $jitter, $loss loss each way (relay, pid $(cat "$relay_pidfile"))"
    fi
    ;;
  exec)
    side=${2:?robot, laptop or link}
    shift 2
    exec ip netns exec "$prefix-$side" "$@"
    ;;
  *)
    sed -n '2,22p' "$0"
    exit 2
    ;;
esac
