"""A CANopen master for the emulated ACJ-055-18, written with python-can and `canopen` only.

Nothing here imports lvvactl: it is what a user's own master does against `lvvactl
controller` (and a running `lvvactl plant`), and the third-party master of the tests. It
scans the bus, reads the identity by SDO, walks the CiA 402 state machine to operation
enabled, makes a profile-position move, provokes a following error (a tracking window of a
few counts) and sees the EMCY and the fault bit, resets the fault and moves again. One JSON
object per step on stdout; the last line is the summary.

    python examples/canopen_master.py --interface udp_multicast --channel 239.74.163.2 \\
        --node 0x12 --eds src/lvvactl/protocol/acj055.eds
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

import can
import canopen
from canopen.profiles.p402 import BaseNode402

SW_TARGET_REACHED, SW_SETPOINT_ACK, SW_FAULT = 1 << 10, 1 << 12, 1 << 3


def say(**fields) -> None:  # noqa: ANN003
    print(json.dumps(fields), flush=True)


def wait_sw(node: BaseNode402, mask: int, want: int, timeout: float) -> int:
    """Poll the statusword (the TPDO's latest value) until `sw & mask == want`."""
    t_end = time.monotonic() + timeout
    while True:
        sw = node.statusword
        if sw & mask == want or time.monotonic() > t_end:
            return sw
        time.sleep(0.005)


def move(node: BaseNode402, target: int, speed: int, timeout: float = 3.0) -> dict:
    """Profile position (CiA 402): target, then new set-point (cw bit 4) until the drive
    acknowledges (sw bit 12), then bit 4 low, then wait for target reached (sw bit 10)."""
    node.sdo[0x6081].raw = speed  # 0.1 counts/s
    node.sdo[0x607A].raw = target  # counts
    node.controlword = 0x0F
    wait_sw(node, SW_SETPOINT_ACK, 0, 0.5)
    t0 = time.monotonic()
    node.controlword = 0x3F  # new set-point, change immediately, absolute
    ack = wait_sw(node, SW_SETPOINT_ACK, SW_SETPOINT_ACK, 0.5)
    node.controlword = 0x0F
    time.sleep(0.05)  # the move has started (sw bit 10 low) within a few ticks
    sw = wait_sw(node, SW_TARGET_REACHED | SW_FAULT, SW_TARGET_REACHED, timeout)
    return {"target": target, "acknowledged": bool(ack & SW_SETPOINT_ACK),
            "target_reached": bool(sw & SW_TARGET_REACHED), "statusword": sw,
            "seconds": round(time.monotonic() - t0, 3),
            "position_actual": node.sdo[0x6064].raw}


def sdo_abort(fn) -> int | None:  # noqa: ANN001
    try:
        fn()
    except canopen.SdoAbortedError as exc:
        return exc.code
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--interface", default="udp_multicast")
    p.add_argument("--channel", default="239.74.163.2")
    p.add_argument("--node", type=lambda s: int(s, 0), default=0x12)
    p.add_argument("--eds", required=True)
    p.add_argument("--lift", type=int, default=3000, help="counts (1 um each)")
    args = p.parse_args(argv)
    logging.getLogger("canopen").setLevel(logging.ERROR)  # BaseNode402's SDO-fallback notes

    bus = can.Bus(interface=args.interface, channel=args.channel)
    net = canopen.Network(bus)
    net.connect()  # the bus is set: this only starts canopen's Notifier on it
    summary: dict = {}
    try:
        # canopen's scanner.search() sends all 127 requests at once; paced here (1 ms per id):
        # on udp_multicast every frame is a datagram each node must take, and a burst of
        # 127 delays the drives' 1 kHz loop by milliseconds
        for n in range(1, 128):
            net.send_message(0x600 + n, bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]))
            time.sleep(0.001)
        time.sleep(0.3)
        summary["scanned"] = sorted(net.scanner.nodes)
        say(step="scan", nodes=summary["scanned"])
        # a scan-then-read master: each node the scan lists is asked its device type (0x1000);
        # one that does not answer is None (the plant used to pose as node 2 and time out)
        summary["scanned_device_types"] = {}
        for n in summary["scanned"]:
            probe = net.add_node(canopen.RemoteNode(n, canopen.ObjectDictionary()))
            probe.sdo.RESPONSE_TIMEOUT = 0.5
            try:
                kind = int.from_bytes(probe.sdo.upload(0x1000, 0), "little")
            except (canopen.SdoCommunicationError, canopen.SdoAbortedError):
                kind = None
            summary["scanned_device_types"][n] = kind
            del net[n]
        say(step="scan-read", device_types=summary["scanned_device_types"])

        node = BaseNode402(args.node, args.eds)
        net.add_node(node)
        node.nmt.state = "OPERATIONAL"  # NMT start (a self-starting device is there already)
        summary["heartbeat"] = node.nmt.wait_for_heartbeat(2.0)
        summary["identity"] = {"device_type": node.sdo[0x1000].raw,
                               "vendor_id": node.sdo[0x1018][1].raw,
                               "product_code": node.sdo[0x1018][2].raw,
                               "revision": node.sdo[0x1018][3].raw,
                               "serial": node.sdo[0x1018][4].raw,
                               "name": node.sdo[0x1008].raw}
        say(step="identity", **summary["identity"])

        # bad input: the CiA 301 abort codes, and the device keeps serving
        summary["aborts"] = {
            "target_too_high": sdo_abort(lambda: setattr(node.sdo[0x607A], "raw", 100000)),
            "statusword_read_only": sdo_abort(lambda: node.sdo.download(0x6041, 0,
                                                                        b"\x00\x00")),
            "no_such_object": sdo_abort(lambda: node.sdo.upload(0x6099, 0))}
        say(step="aborts", **summary["aborts"])

        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)
        # TPDO2 (lvvactl's status) and TPDO3 (the 1 kHz inner link, current command) are not
        # for a CiA 402 master: decoding 1000 frames a second would make it lag
        node.tpdo[2].enabled = node.tpdo[3].enabled = False
        node.setup_402_state_machine(read_pdos=False)
        # udp_multicast hands a sender its own frames back: canopen would take its own RPDOs
        # as received, call them periodic after two, and stop transmitting the controlword
        for rpdo in node.rpdo.values():
            net.unsubscribe(rpdo.cob_id)
        node.tpdo[1].wait_for_reception(1.0)  # the statusword TPDO: its first value
        summary["state_at_start"] = node.state
        if node.is_faulted():  # a fault from before we came (none expected): reset it
            node.reset_from_fault()
        node.state = "OPERATION ENABLED"
        summary["state_enabled"] = node.state
        node.op_mode = "PROFILED POSITION"
        summary["op_mode"] = node.op_mode
        say(step="enabled", state=summary["state_enabled"], op_mode=summary["op_mode"],
            from_state=summary["state_at_start"])

        summary["move_1"] = move(node, args.lift, 1_000_000)
        say(step="move_1", **summary["move_1"])
        summary["close_1"] = move(node, 0, 1_000_000)
        say(step="close_1", **summary["close_1"])

        # a following error: a tracking window of 2 counts, then a fast move
        window = node.sdo[0x2120].raw
        emcys: list = []
        node.emcy.add_callback(emcys.append)
        node.sdo[0x2120].raw = 2
        summary["fault_move"] = move(node, args.lift, 10_000_000, timeout=1.0)
        sw = wait_sw(node, 0x4F, 0x08, 3.0)  # FAULT (after the reaction: the valve seated)
        emcy = next((e for e in emcys if e.code), None)  # the first with an error code
        summary["fault"] = {"emcy_code": emcy.code if emcy else None,
                            "emcy_register": emcy.register if emcy else None,
                            "statusword": sw, "fault_bit": bool(sw & SW_FAULT),
                            "state": node.state, "latched_faults": node.sdo[0x2183].raw}
        say(step="fault", **summary["fault"])

        node.sdo[0x2120].raw = window
        node.reset_from_fault()
        t_end = time.monotonic() + 1.0  # the drive's "error reset" EMCY comes on its own
        while not any(e.code == 0 for e in emcys) and time.monotonic() < t_end:
            time.sleep(0.01)
        summary["after_reset"] = {"state": node.state,
                                  "emcy_reset_seen": any(e.code == 0 for e in emcys),
                                  "latched_faults": node.sdo[0x2183].raw}
        say(step="reset", **summary["after_reset"])
        node.op_mode = "PROFILED POSITION"
        summary["move_2"] = move(node, args.lift // 2, 1_000_000)
        say(step="move_2", **summary["move_2"])
        summary["close_2"] = move(node, 0, 1_000_000)

        bus.send(can.Message(arbitration_id=0x000, data=[0x77, args.node],
                             is_extended_id=False))  # NMT to an unknown state: ignored
        time.sleep(0.1)
        summary["nmt_after_bad"] = node.nmt.wait_for_heartbeat(1.0)
    finally:
        say(step="summary", **summary)
        net.disconnect()  # the bus is ours alone here
    return 0


if __name__ == "__main__":
    sys.exit(main())
