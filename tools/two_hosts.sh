#!/usr/bin/env bash
# Two hosts on one machine: network namespaces PREFIX-instrument and PREFIX-analysis joined
# by a veth pair (interface tube0 on each, 10.210.0.1/24 and 10.210.0.2/24, multicast on),
# for trying the suite split across two computers. Needs root (ip netns).
#   sudo bash tools/two_hosts.sh demo [PREFIX]   # up, the suite split across, a sweep and a
#                                                # retune from the instrument host, down
#   sudo bash tools/two_hosts.sh up [PREFIX]     # make the two hosts
#   sudo bash tools/two_hosts.sh down [PREFIX]   # end their processes and remove them
# Then run anything on a host with: ip netns exec PREFIX-instrument COMMAND. Nothing here
# sends to any address but the two hosts' own (docs/deploy.md).
set -euo pipefail
cd "$(dirname "$0")/.."
action="${1:-demo}"
prefix="${2:-tube}"
instrument="$prefix-instrument"
analysis="$prefix-analysis"
IF=tube0

up() {
  [ "$(id -u)" -eq 0 ] || { echo "two_hosts.sh: network namespaces need root" >&2; exit 1; }
  for ns in "$instrument" "$analysis"; do
    if ip netns list | grep -qw "^$ns"; then
      echo "two_hosts.sh: namespace $ns exists already (two_hosts.sh down $prefix)" >&2
      exit 1
    fi
  done
  ip netns add "$instrument"
  ip netns add "$analysis"
  ip link add "$IF" netns "$instrument" type veth peer name "$IF" netns "$analysis"
  ip -n "$instrument" addr add 10.210.0.1/24 dev "$IF"
  ip -n "$analysis" addr add 10.210.0.2/24 dev "$IF"
  for ns in "$instrument" "$analysis"; do
    ip -n "$ns" link set lo up
    ip -n "$ns" link set "$IF" multicast on up
  done
  echo "hosts $instrument (10.210.0.1) and $analysis (10.210.0.2), interface $IF on each"
}

down() {
  for ns in "$instrument" "$analysis"; do
    ip netns list | grep -qw "^$ns" || continue
    pids=$(ip netns pids "$ns" || true)
    if [ -n "$pids" ]; then
      kill -INT $pids 2>/dev/null || true
      for _ in $(seq 1 50); do
        [ -z "$(ip netns pids "$ns" 2>/dev/null)" ] && break
        sleep 0.1
      done
      pids=$(ip netns pids "$ns" 2>/dev/null || true)
      [ -n "$pids" ] && kill -KILL $pids 2>/dev/null || true
    fi
    ip netns del "$ns"
  done
}

on() {  # on HOST COMMAND...: run COMMAND on that host, with the suite's DDS interface
  local ns="$1"; shift
  ip netns exec "$ns" env TUBE_MODAL_DDS_INTERFACE="$IF" "$@"
}

demo() {
  local tube=.venv/bin/tube-modal
  [ -x "$tube" ] || { echo "two_hosts.sh: run tools/demo.sh first (it makes .venv)" >&2; exit 1; }
  out="${TUBE_MODAL_TWO_HOSTS_OUT:-$(mktemp -d)}"
  mkdir -p "$out"
  up
  trap 'down; echo "logs and the bag: $out"' EXIT
  export OPENBLAS_NUM_THREADS=1 ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-0}"
  unset ROS_LOCALHOST_ONLY ROS_AUTOMATIC_DISCOVERY_RANGE CYCLONEDDS_URI
  for node in amplifier plant_sim sensor; do
    on "$instrument" "$tube" run "$node" >"$out/$node.log" 2>&1 &
  done
  for node in frf_identifier gain_optimizer z_controller; do
    on "$analysis" "$tube" run "$node" >"$out/$node.log" 2>&1 &
  done
  on "$analysis" "$tube" run bag_recorder --ros-args -p "bag.path:=$out/bag" \
    >"$out/bag_recorder.log" 2>&1 &
  echo "the suite: amplifier, plant_sim, sensor on $instrument;" \
    "frf_identifier, gain_optimizer, z_controller, bag_recorder on $analysis"
  on "$instrument" "$tube" sweep
  on "$instrument" "$tube" retune
  kill -INT $(ip netns pids "$analysis") 2>/dev/null || true
  sleep 2
  on "$analysis" "$tube" analyze "$out/bag" | head -n 12
}

case "$action" in
  up) up ;;
  down) down ;;
  demo) demo ;;
  *) echo "usage: two_hosts.sh demo|up|down [PREFIX]" >&2; exit 2 ;;
esac
