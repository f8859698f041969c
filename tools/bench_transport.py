#!/usr/bin/env python3
"""Benchmark: the transport alone, the floor under the real-time loops' command latency.

Two processes and one CAN frame each way, nothing else: a pinger sends a frame at every
period's deadline (as the plant sends its feedback) and an echoer answers it the moment it
reads it (as the controller answers), over the same python-can bus the nodes use
(`lvvactl.hil.bus.open_bus`, default udp_multicast, so run it inside tools/netns-run.sh; or
socketcan:vcan0 in the VM). The round trip, sent to answer read back, is what the plant's
`command_latency` measures for the loops, less their work: the loops' latency over this one
is how much of it is theirs.

    tools/netns-run.sh python tools/bench_transport.py --seconds 10 --rate 1000 --rt-priority 60

Prints the round trip's median, p99 and max; the last line is JSON (bench_realtime.sh runs it
first, in the same namespace, and prints the loops' latency as a ratio to it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

PING_ID, ECHO_ID = 0x7E0, 0x7E1  # ids no node of the project sends


def _bus(spec: str):  # noqa: ANN202
    from lvvactl.hil.bus import open_bus
    return open_bus(spec)


def _realtime(priority: int | None) -> None:
    if priority is not None:
        from lvvactl.hil.realtime import enter_realtime
        enter_realtime(priority)


def echo(spec: str, priority: int | None) -> int:
    """Answer every ping until the pinger's last (data b'end')."""
    import can
    with _bus(spec) as bus:
        _realtime(priority)
        print("ready", flush=True)
        while True:
            msg = bus.recv(1.0)
            if msg is None or msg.arbitration_id != PING_ID:
                continue
            if bytes(msg.data) == b"end":
                return 0
            bus.send(can.Message(arbitration_id=ECHO_ID, data=msg.data, is_extended_id=False))


def ping(spec: str, seconds: float, rate: float, priority: int | None, spin_s: float
         ) -> dict:
    import can
    echoer = subprocess.Popen([sys.executable, __file__, "--role", "echo", "--bus", spec,
                               *(["--rt-priority", str(priority + 10)] if priority else [])],
                              stdout=subprocess.PIPE, text=True)
    assert echoer.stdout is not None
    if echoer.stdout.readline().strip() != "ready":
        raise SystemExit("bench_transport: the echo process did not start")
    dt = 1.0 / rate
    n = int(seconds * rate)
    rtt = np.full(n, np.nan)
    with _bus(spec) as bus:
        _realtime(priority)
        for _ in range(3):  # the first frames set up the route: not measured
            bus.send(can.Message(arbitration_id=PING_ID, data=b"warm", is_extended_id=False))
            time.sleep(0.01)
        while bus.recv(0.05) is not None:
            pass
        t0 = time.perf_counter() + 0.01
        for k in range(n):
            deadline = t0 + k * dt
            while (left := deadline - time.perf_counter()) > spin_s:
                time.sleep(left - spin_s)
            while time.perf_counter() < deadline:
                pass
            sent = time.perf_counter()
            bus.send(can.Message(arbitration_id=PING_ID, data=k.to_bytes(4, "little"),
                                 is_extended_id=False))
            due = sent + 0.9 * dt  # as the plant: an answer later than this is late
            while (now := time.perf_counter()) < due:
                msg = bus.recv(0.0 if now - sent < spin_s else due - now)
                if (msg is not None and msg.arbitration_id == ECHO_ID
                        and int.from_bytes(msg.data, "little") == k):
                    rtt[k] = time.perf_counter() - sent
                    break
        bus.send(can.Message(arbitration_id=PING_ID, data=b"end", is_extended_id=False))
    echoer.wait(10)
    got = rtt[np.isfinite(rtt)]
    return {"bus": spec, "rate_hz": rate, "seconds": seconds, "pings": n,
            "answered": int(got.size), "late_or_lost": int(n - got.size),
            "rt_priority": priority, "load": os.getloadavg()[0],
            "rtt_median_s": float(np.median(got)) if got.size else None,
            "rtt_p99_s": float(np.percentile(got, 99)) if got.size else None,
            "rtt_max_s": float(got.max()) if got.size else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--bus", default="udp_multicast:239.74.163.9",
                    help="python-can bus both processes open (default: %(default)s)")
    ap.add_argument("--seconds", type=float, default=10.0, help="pinging time (10)")
    ap.add_argument("--rate", type=float, default=1000.0, help="pings per second (1000)")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="SCHED_FIFO for both (the echoer 10 above, as the controller)")
    ap.add_argument("--spin", type=float, default=1e-4,
                    help="seconds the pinger spins before a deadline and after a send "
                         "(as the plant under SCHED_FIFO; default 1e-4)")
    ap.add_argument("--role", choices=("ping", "echo"), default="ping", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if not (a.seconds > 0 and a.rate > 0 and a.spin >= 0):
        ap.error("--seconds and --rate must be > 0, --spin >= 0")
    if a.role == "echo":
        return echo(a.bus, a.rt_priority)
    r = ping(a.bus, a.seconds, a.rate, a.rt_priority, a.spin)
    if r["rtt_median_s"] is None:
        print(f"bench_transport: no ping answered on {a.bus}", file=sys.stderr)
        return 1
    print(f"transport floor on {a.bus}: {r['pings']} pings at {a.rate:g} Hz, "
          f"{'SCHED_FIFO ' + str(a.rt_priority) if a.rt_priority else 'default scheduler'},"
          f" load {r['load']:.1f}: round trip median {r['rtt_median_s'] * 1e6:.0f} us, p99 "
          f"{r['rtt_p99_s'] * 1e6:.0f} us, max {r['rtt_max_s'] * 1e6:.0f} us; "
          f"{r['late_or_lost']} late or lost")
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
