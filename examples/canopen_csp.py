"""A CANopen master driving the emulated ACJ-055-18 in cyclic synchronous position (CiA 402
mode 8), written with python-can and `canopen` only (no lvvactl import).

It maps RPDO1 to the controlword + target position (0x6040, 0x607A; synchronous) and
enables TPDO4 (position actual 0x6064, following error 0x60F4) on every SYNC, all in
PRE-OPERATIONAL with canopen's own PDO configuration. It first opens the valve by profile
position (mode 1: the drive plans the move) to the lift, holds, closes; then computes the same
opening itself (a minimum-jerk rise over the same time, hold, close) and sends one set-point
an interpolation period (RPDO1, then SYNC), the drive interpolating and reporting on TPDO4.
`--lockstep` (plant and controller in lockstep): after each SYNC it waits for the drive's
TPDO4 (the drive waits for the SYNC); else the SYNC goes out every period of the wall clock.
One JSON object per step on stdout; the last line is the summary, with both lifts.

    python examples/canopen_csp.py --interface udp_multicast --channel 239.74.163.2 \\
        --node 0x12 --eds src/lvvactl/protocol/acj055.eds
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time

import can
import canopen

SW_TARGET_REACHED, SW_SETPOINT_ACK, SW_FAULT = 1 << 10, 1 << 12, 1 << 3
REST = 5  # set-points on the seat before the rise


def say(**fields) -> None:  # noqa: ANN003
    print(json.dumps(fields), flush=True)


def min_jerk(tau: float) -> float:
    """0 -> 1 over tau in [0, 1], zero velocity and acceleration at both ends."""
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau * tau)


def profile(lift: int, rise_s: float, hold_s: float, period_s: float) -> list[int]:
    """The set-points (counts) of one opening, one a period: rise, hold, close, a rest."""
    n_rise, n_hold = round(rise_s / period_s), round(hold_s / period_s)
    up = [round(lift * min_jerk(k / n_rise)) for k in range(1, n_rise + 1)]
    return [0] * REST + up + [lift] * n_hold + [lift - x for x in up] + [0] * 80


class Tpdo4:
    """TPDO4's frames as they come (position, following error), counted."""

    def __init__(self, pdo: canopen.pdo.PdoMap) -> None:
        self.pdo = pdo
        self.count = 0
        self.samples: list[tuple[int, int]] = []
        self.times: list[float] = []  # time.perf_counter() as each came (this process's)
        self.event = threading.Condition()
        pdo.add_callback(self._on)

    def _on(self, pdo: canopen.pdo.PdoMap) -> None:
        with self.event:
            self.times.append(time.perf_counter())
            self.samples.append((pdo["Position actual value"].raw,
                                 pdo["Following error actual value"].raw))
            self.count += 1
            self.event.notify_all()

    def wait_past(self, count: int, timeout: float) -> bool:
        with self.event:
            return self.event.wait_for(lambda: self.count > count, timeout)


def map_for_csp(net: canopen.Network, node_id: int, eds: str, period_ms: int
                ) -> tuple[canopen.RemoteNode, canopen.pdo.PdoMap, Tpdo4]:
    """The node added to `net`, in PRE-OPERATIONAL (CiA 301: PDOs are mapped there): RPDO1
    mapped to the controlword and the target position, synchronous (actuated at the next
    SYNC); TPDO4 (the EDS's position actual + following error) on every SYNC; the
    interpolation period 0x60C2 = `period_ms`. Left in PRE-OPERATIONAL."""
    node = canopen.RemoteNode(node_id, eds)
    net.add_node(node)
    node.nmt.state = "PRE-OPERATIONAL"
    time.sleep(0.1)
    node.rpdo.read()
    node.tpdo.read()
    for n in (2, 3):  # lvvactl's status and the 1 kHz inner link: not a master's
        net.unsubscribe(node.tpdo[n].cob_id)
    rpdo = node.rpdo[1]
    rpdo.clear()
    rpdo.add_variable(0x6040)
    rpdo.add_variable(0x607A)
    rpdo.trans_type = 1  # synchronous: actuated at the next SYNC
    rpdo.enabled = True
    rpdo.save()
    tp = node.tpdo[4]  # the EDS maps it to 0x6064 + 0x60F4; off until enabled
    tp.trans_type = 1  # every SYNC
    tp.enabled = True
    tp.save()
    tpdo = Tpdo4(tp)
    for r in node.rpdo.values():  # udp_multicast hands us our own frames back
        net.unsubscribe(r.cob_id)
    node.sdo[0x60C2][1].raw = period_ms
    node.sdo[0x60C2][2].raw = -3
    return node, rpdo, tpdo


def sdo_state(node: canopen.RemoteNode, walk: list[int]) -> int:
    for cw in walk:
        node.sdo[0x6040].raw = cw
    return node.sdo[0x6041].raw


def pp_opening(node: canopen.RemoteNode, lift: int, rise_s: float, hold_s: float) -> dict:
    """Profile position to the lift at the mean speed lift / rise, held, then closed."""
    node.sdo[0x6060].raw = 1
    node.sdo[0x6081].raw = round(lift / rise_s * 10)  # 0.1 counts/s
    out = {}
    for key, target in (("open", lift), ("close", 0)):
        node.sdo[0x607A].raw = target
        node.sdo[0x6040].raw = 0x1F  # new set-point
        node.sdo[0x6040].raw = 0x0F
        t_end = time.monotonic() + 5.0
        time.sleep(0.02)
        while not node.sdo[0x6041].raw & SW_TARGET_REACHED and time.monotonic() < t_end:
            time.sleep(0.005)
        time.sleep(hold_s)
        out[key] = node.sdo[0x6064].raw
    return {"lift": out["open"], "closed": out["close"]}


def csp_opening(net: canopen.Network, node: canopen.RemoteNode, rpdo: canopen.pdo.PdoMap,
                tpdo: Tpdo4, points: list[int], period_s: float, lockstep: bool,
                hold_from: int, hold_to: int, stall: tuple[int, float] | None = None,
                gaps: tuple[float, ...] = ()) -> dict:
    node.sdo[0x6060].raw = 8
    rpdo["Controlword"].raw = 0x0F
    first = len(tpdo.samples)
    next_at = time.perf_counter()
    missed = 0
    sent_at = []  # each SYNC's send time: how late the master's own clock was
    for k, x in enumerate(points):
        if stall is not None and k == stall[0]:
            time.sleep(stall[1])  # --stall: late here, as a loaded machine makes a master
        rpdo["Target position"].raw = x
        rpdo.transmit()
        seen = tpdo.count
        net.sync.transmit()
        sent_at.append(time.perf_counter())
        if lockstep:  # the drive answers each SYNC with TPDO4; then its period has run
            missed += not tpdo.wait_past(seen, 2.0)
        else:
            # sleep, not spin: on a small machine a spinning master takes the CPU the
            # drive's and the plant's loops need (a spin here faulted the drive, 1 run of 3)
            next_at += gaps[k % len(gaps)] if gaps else period_s
            time.sleep(max(0.0, next_at - time.perf_counter()))
    tpdo.wait_past(tpdo.count, 0.2)
    got = tpdo.samples[first:]
    # TPDO4 at SYNC k samples the period before it: the hold is at k + 1 of the set-points
    hold = [p for p, _ in got[hold_from + 1:hold_to + 1]]
    node.sdo[0x6060].raw = 1  # back to profile position: the drive's own clock again
    # the lift: how far the hold opened it (as profile position's, read once it has settled)
    return {"lift": max(hold) if hold else None, "lift_max": max(p for p, _ in got),
            "following_error_max": max(abs(e) for _, e in got), "samples": len(got),
            "missed_tpdo": missed, "end": got[-1][0] if got else None,
            "trace": [p for p, _ in got], **sync_timing(sent_at, period_s, hold_from, hold_to)}


def sync_timing(sent_at: list[float], period_s: float, hold_from: int, hold_to: int) -> dict:
    """The master's own SYNC timing (its wall clock, at each send): the gaps between SYNCs,
    how many came more than half a period late (a gap > 1.5 periods: the drive waited on its
    set-point) or in a burst (a gap < 0.5 periods: a late master catching up), and the rise's
    and the hold's lengths on that clock (as the drive was sent them)."""
    gaps = [b - a for a, b in zip(sent_at, sent_at[1:], strict=False)]
    return {"sync_gaps_us": [round(g * 1e6) for g in gaps],
            "sync_gap_max_ms": round(max(gaps) * 1e3, 3) if gaps else None,
            "sync_late": sum(g > 1.5 * period_s for g in gaps),
            "sync_burst": sum(g < 0.5 * period_s for g in gaps),
            "rise_ms": round((sent_at[hold_from] - sent_at[REST]) * 1e3, 3),
            "hold_ms": round((sent_at[hold_to] - sent_at[hold_from]) * 1e3, 3)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--interface", default="udp_multicast")
    p.add_argument("--channel", default="239.74.163.2")
    p.add_argument("--node", type=lambda s: int(s, 0), default=0x12)
    p.add_argument("--eds", required=True)
    p.add_argument("--lift", type=int, default=5000, help="counts (1 um each)")
    p.add_argument("--rise-ms", type=float, default=20.0)
    p.add_argument("--hold-ms", type=float, default=20.0)
    p.add_argument("--period-ms", type=int, default=1, help="interpolation period (0x60C2)")
    p.add_argument("--stall", type=lambda s: tuple(float(x) for x in s.split(":")),
                   help="K:MS: sleep MS before the K-th set-point (a master late there)")
    p.add_argument("--jitter", type=lambda s: tuple(float(x) for x in s.split(",")),
                   default=(), help="MS,MS,...: the SYNC gaps, repeated (their mean must be "
                   "the period): the late-then-burst rhythm of a master on a loaded machine, "
                   "e.g. 1.75,0.25,1")
    p.add_argument("--lockstep", action="store_true",
                   help="wait for the drive's TPDO4 after each SYNC (a lockstep plant)")
    args = p.parse_args(argv)
    logging.getLogger("canopen").setLevel(logging.ERROR)
    period = args.period_ms / 1000
    if args.jitter and (min(args.jitter) < 0
                        or abs(sum(args.jitter) / len(args.jitter) - args.period_ms) > 1e-6):
        p.error(f"--jitter {args.jitter}: gaps must be >= 0 with a mean of the period "
                f"({args.period_ms} ms)")
    bus = can.Bus(interface=args.interface, channel=args.channel)
    net = canopen.Network(bus)
    net.connect()
    summary: dict = {}
    try:
        node, rpdo, tpdo = map_for_csp(net, args.node, args.eds, args.period_ms)
        tp = node.tpdo[4]
        summary["mapping"] = {"rpdo1": [hex(v.index) for v in rpdo.map],
                              "tpdo4": [hex(v.index) for v in tp.map]}
        say(step="mapped", **summary["mapping"])
        node.nmt.state = "OPERATIONAL"
        time.sleep(0.1)
        sw = node.sdo[0x6041].raw
        if sw & SW_FAULT:
            sw = sdo_state(node, [0x80])
        summary["modes"] = node.sdo[0x6502].raw
        sw = sdo_state(node, [0x06, 0x07, 0x0F])
        summary["enabled"] = sw & 0x6F == 0x27
        say(step="enabled", statusword=sw, supported_modes=summary["modes"])
        rise, hold = args.rise_ms / 1000, args.hold_ms / 1000
        summary["pp"] = pp_opening(node, args.lift, rise, hold)
        say(step="pp", **summary["pp"])
        points = profile(args.lift, rise, hold, period)
        n_rise = round(rise / period)
        hold_from, hold_to = REST + n_rise, REST + n_rise + round(hold / period) - 1
        summary["csp"] = csp_opening(net, node, rpdo, tpdo, points, period, args.lockstep,
                                     hold_from, hold_to,
                                     None if args.stall is None else
                                     (int(args.stall[0]), args.stall[1] / 1000),
                                     tuple(g / 1000 for g in args.jitter))
        say(step="csp", **summary["csp"])
        lifts = summary["pp"]["lift"], summary["csp"]["lift"]
        summary["lift_ratio"] = lifts[1] / lifts[0] if lifts[0] and lifts[1] else None
        sw = node.sdo[0x6041].raw
        summary["fault"] = bool(sw & SW_FAULT)
        summary["emcy"] = [hex(e.code) for e in node.emcy.log]
    finally:
        say(step="summary", **summary)
        net.disconnect()
    return 0


if __name__ == "__main__":
    sys.exit(main())
