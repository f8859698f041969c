#!/bin/sh
# Run CMD in a private network namespace whose loopback carries IPv4 multicast, so python-can
# udp_multicast buses in several processes meet without sending anything off the host:
#   tools/netns-run.sh python -m pytest tests/test_bus.py
# As root this is `unshare --net`; otherwise `unshare --user --map-root-user --net`.
# The namespace has only lo: CMD gets no other network.
set -eu
[ $# -gt 0 ] || { echo "usage: $0 CMD [ARGS...]" >&2; exit 2; }
for tool in unshare ip; do
    command -v "$tool" >/dev/null 2>&1 || { echo "$0: needs $tool (util-linux, iproute2)" >&2; exit 2; }
done
if [ "$(id -u)" = 0 ]; then ns=--net; else ns="--user --map-root-user --net"; fi
# shellcheck disable=SC2086  # $ns is a list of options
exec unshare $ns sh -c '
    ip link set lo up && ip route add 224.0.0.0/4 dev lo || {
        echo "netns-run: could not set up multicast on lo" >&2; exit 2; }
    exec "$@"' netns-run "$@"
