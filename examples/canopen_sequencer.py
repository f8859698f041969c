"""A LEG sequencer written with python-can and `canopen` only, driving `lvvactl controller`.

No lvvactl import: the EDS says everything. It walks the drive to operation enabled in the
manufacturer-specific mode -1 ("LEG trigger"), then plays an opening every `--period` seconds
through the drive's RPDO2, whose mapping (the LEG trigger record 0x2400: seq, cycle, valve,
action, lift in um, rise time and hold in 10 us) comes from the EDS, and reads the position
actual (0x6064) by SDO in the middle of each hold. One JSON line a cycle, a summary last.

    python examples/canopen_sequencer.py --interface udp_multicast --channel 239.74.163.2 \\
        --node 0x12 --valve 2 --eds src/lvvactl/protocol/acj055.eds --cycles 10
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


def pack(pdo: canopen.pdo.PdoMap, values: dict[str, int]) -> bytes:
    """The PDO's bytes from field values by name, at the offsets and widths of its mapping.

    Not `pdo[name].raw = v`: canopen 2.4.1 packs a bit field inside a window of its data
    type's width from the field's first byte, so a field whose bit offset plus width passes
    that (here the trigger's 14-bit lift at bit 20, a UNSIGNED16) raises or is cut short."""
    word = 0
    for var in pdo:
        word |= (values.get(var.name.split(".")[-1], 0) & ((1 << var.length) - 1)) << var.offset
    return word.to_bytes(-(-sum(v.length for v in pdo) // 8), "little")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--interface", default="udp_multicast")
    p.add_argument("--channel", default="239.74.163.2")
    p.add_argument("--node", type=lambda s: int(s, 0), default=0x12)
    p.add_argument("--valve", type=int, default=2)
    p.add_argument("--eds", required=True)
    p.add_argument("--cycles", type=int, default=10)
    p.add_argument("--period", type=float, default=0.1, help="s between openings")
    p.add_argument("--lift-um", type=int, default=5000)
    p.add_argument("--rise-s", type=float, default=0.016)
    p.add_argument("--hold-s", type=float, default=0.024)
    args = p.parse_args(argv)
    logging.getLogger("canopen").setLevel(logging.ERROR)

    bus = can.Bus(interface=args.interface, channel=args.channel)
    net = canopen.Network(bus)
    net.connect()
    lifts = []
    try:
        node = BaseNode402(args.node, args.eds)
        net.add_node(node)
        node.nmt.wait_for_heartbeat(5.0)
        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)
        node.tpdo[2].enabled = node.tpdo[3].enabled = False  # lvvactl status, inner link
        node.setup_402_state_machine(read_pdos=False)
        for rpdo in node.rpdo.values():  # udp_multicast echoes our own RPDOs: ignore them
            net.unsubscribe(rpdo.cob_id)
        node.tpdo[1].wait_for_reception(1.0)
        resets = 0
        if node.is_faulted():  # one latched before we came (counted: every reset is told)
            node.reset_from_fault()
            resets += 1
        node.sdo[0x6060].raw = -1  # LEG trigger mode (BaseNode402 has no name for it)
        node.state = "OPERATION ENABLED"
        trigger = node.rpdo[2]  # its fields (offset, width) as the EDS maps them
        for k in range(args.cycles):
            t0 = time.monotonic()
            if node.is_faulted():  # a fault (its EMCY came too): reset, walk back, go on
                node.reset_from_fault()
                node.state = "OPERATION ENABLED"
                resets += 1
            net.send_message(trigger.cob_id, pack(trigger, {
                "seq": (k * 7) % 256,  # not a tick: the drive takes it on arrival
                "cycle": k % 256, "valve": args.valve, "action": 1,  # open
                "lift": args.lift_um, "rise_time": round(args.rise_s / 1e-5),
                "hold": round(args.hold_s / 1e-5)}))  # then it closes by itself
            time.sleep(args.rise_s + args.hold_s / 2)
            lifts.append(node.sdo[0x6064].raw)
            print(json.dumps({"cycle": k, "position_actual": lifts[-1]}), flush=True)
            time.sleep(max(0.0, args.period - (time.monotonic() - t0)))
        if node.is_faulted():  # one in the last cycle: leave the drive ready again
            node.reset_from_fault()
            node.state = "OPERATION ENABLED"
            resets += 1
        print(json.dumps({"cycles": args.cycles, "lifts": lifts, "state": node.state,
                          "mode": node.sdo[0x6061].raw, "fault_resets": resets}), flush=True)
    finally:
        net.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
