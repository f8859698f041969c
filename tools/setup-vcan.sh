#!/bin/sh
# Create and bring up a SocketCAN virtual bus (default vcan0). Idempotent; needs root.
#   sudo tools/setup-vcan.sh [vcan0]
# On a kernel without CAN (no vcan module) it says so and points to tools/vcan-qemu.sh.
set -eu
dev=${1:-vcan0}
if [ "$(id -u)" != 0 ]; then
    command -v sudo >/dev/null 2>&1 && exec sudo "$0" "$@"
    echo "$0: needs root" >&2; exit 2
fi
if ip link show "$dev" >/dev/null 2>&1; then
    ip link set up "$dev"
    echo "$dev exists and is up"
    exit 0
fi
modprobe vcan 2>/dev/null || true  # built in, or missing: 'ip link add' tells which
if ! err=$(ip link add dev "$dev" type vcan 2>&1); then
    echo "$0: this kernel has no CAN ('ip link add $dev type vcan': $err)." >&2
    echo "Run the vcan tests in a VM instead: tools/vcan-qemu.sh -m vcan tests/test_bus.py" >&2
    exit 1
fi
ip link set up "$dev"
echo "$dev created and up"
ip -details link show "$dev"
