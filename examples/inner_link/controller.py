"""A valve position controller for `lvvactl plant`, written with python-can and cantools only.

This is the user's starting point for swapping lvvactl's controller for their own firmware:
everything it needs comes from the shipped DBC (`src/lvvactl/protocol/lvva.dbc`), nothing
from lvvactl. It closes the loop on one emulated drive:

* announces itself (heartbeat of its controller node, OPERATIONAL), which the plant waits for;
* for each feedback frame (encoder counts, measured current, the tick in `seq`) sends one
  current command with the same `seq`: in lockstep the plant advances only when it has it, in
  real time the plant keeps the last command when one is late;
* opens the valve every `--period` seconds along a cosine profile (lift, rise time, hold) with
  a position-velocity PI cascade and acceleration feed-forward, and closes it again;
* answers the newest feedback only; when ticks were missed (this process held by the machine),
  starts afresh and waits for the next cycle to open again;
* when the drive reports a fault (its own guard took the valve home: this loop answered too
  late, e.g. held by the machine for a few milliseconds), holds the valve seat-ward with fault
  reset set until the drive hands it back, then waits for the next cycle to open again;
* stops when the plant's drive says STOPPED (the end of the plant's run).

Run, in two shells (udp_multicast needs a multicast route on lo, see tools/netns-run.sh):

    lvvactl plant --bus udp_multicast:239.74.163.2 --scenario exhaust-1khz --no-sequencer \\
        --duration 0.3 --trace trace.npz
    python examples/inner_link/controller.py --bus udp_multicast:239.74.163.2 --node 2

The gains are the shipped exhaust-1khz ones (0.224 kg, 26.6 N/A): other valves want their own.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import can
import cantools

DBC = Path(__file__).resolve().parents[2] / "src" / "lvvactl" / "protocol" / "lvva.dbc"
NMT_OPERATIONAL, NMT_STOPPED = 0x05, 0x04
HEARTBEAT_EVERY_S = 0.1  # the plant's peer watch ends a run after 1 s of silence


def reference(t: float, lift: float, t_open: float, rise: float, hold: float
              ) -> tuple[float, float, float]:
    """Position, velocity, acceleration of a cosine open-hold-close profile at time t."""
    w = math.pi / rise
    for start, sign in ((t_open, 1.0), (t_open + rise + hold, -1.0)):
        s = t - start
        if 0.0 <= s < rise:
            x = 0.5 * lift * (1.0 - math.cos(w * s))
            v = 0.5 * lift * w * math.sin(w * s)
            a = 0.5 * lift * w * w * math.cos(w * s)
            return (x, v, a) if sign > 0 else (lift - x, -v, -a)
    inside = t_open + rise <= t < t_open + rise + hold
    return (lift if inside else 0.0), 0.0, 0.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bus", default="udp_multicast:239.74.163.2", help="interface:channel")
    p.add_argument("--node", type=int, default=2, help="drive node (1..4); exhaust-1khz: 2")
    p.add_argument("--rate-hz", type=float, default=1000.0, help="the plant's control rate")
    p.add_argument("--resolution-m", type=float, default=1e-6, help="encoder metres a count")
    p.add_argument("--lift-m", type=float, default=0.00624)
    p.add_argument("--rise-s", type=float, default=0.016)
    p.add_argument("--hold-s", type=float, default=0.024)
    p.add_argument("--open-at-s", type=float, default=0.010)
    p.add_argument("--period-s", type=float, default=0.1)
    p.add_argument("--timeout-s", type=float, default=30.0, help="give up without feedback")
    a = p.parse_args(argv)

    db = cantools.database.load_file(DBC)
    fb = db.get_message_by_name(f"DRIVE_FEEDBACK_{a.node}")
    cmd = db.get_message_by_name(f"CURRENT_COMMAND_{a.node}")
    beat = db.get_message_by_name(f"HEARTBEAT_CTRL_{a.node}")
    drive_beat = db.get_message_by_name(f"HEARTBEAT_DRIVE_{a.node}")
    limit = cmd.get_signal_by_name("current_command").maximum  # the frame's range
    kp, kv, ki, ka = 104.7, 5.29, 831.0, 0.00842  # 1/s, A·s/m, A/m, A·s²/m (exhaust-1khz)
    i_max = min(15.0, limit)  # the drive saturates at 15 A
    dt = 1.0 / a.rate_hz

    interface, _, channel = a.bus.partition(":")
    with can.Bus(interface=interface, channel=channel or None, receive_own_messages=False) as bus:
        def heartbeat() -> None:
            bus.send(can.Message(arbitration_id=beat.frame_id, is_extended_id=False,
                                 data=beat.encode({"nmt_state": NMT_OPERATIONAL})))

        heartbeat()
        last_beat, last_rx = time.monotonic(), time.monotonic()
        x_prev, integral, ticks, wraps, seq_prev = None, 0.0, 0, 0, None
        faults, stalls, rejoining = 0, 0, False  # after a fault or a stall: seated until
        in_fault = False  # the next cycle begins
        while True:
            now = time.monotonic()
            if now - last_beat >= HEARTBEAT_EVERY_S:
                heartbeat()
                last_beat = now
            msg = bus.recv(0.05)
            if msg is None:
                if now - last_rx > a.timeout_s:
                    print("controller: no feedback", file=sys.stderr)
                    return 1
                continue
            if msg.arbitration_id == drive_beat.frame_id and len(msg.data) == 1:
                if msg.data[0] == NMT_STOPPED:
                    print(f"controller: plant stopped after {ticks} ticks, {faults} drive "
                          f"faults reset, {stalls} stalls rejoined", file=sys.stderr)
                    return 0
                continue
            if msg.arbitration_id != fb.frame_id or len(msg.data) != fb.length:
                continue
            # answer the newest feedback only: after this process was held (a stall of the
            # machine, a debugger) the bus holds the feedback of every tick it missed, each
            # too late to answer; worked through, they wound the loop to the reference of
            # now with the valve still seated, and it drove the valve into its stop
            while (later := bus.recv(0)) is not None:
                if later.arbitration_id == fb.frame_id and len(later.data) == fb.length:
                    msg = later
                elif (later.arbitration_id == drive_beat.frame_id and len(later.data) == 1
                      and later.data[0] == NMT_STOPPED):
                    print(f"controller: plant stopped after {ticks} ticks, {faults} drive "
                          f"faults reset, {stalls} stalls rejoined", file=sys.stderr)
                    return 0
            last_rx = now
            f = fb.decode(msg.data, decode_choices=False)
            seq = int(f["seq"])
            gap = 1 if seq_prev is None else (seq - seq_prev) % 65536
            if seq_prev is not None and seq < seq_prev:
                wraps += 1  # the tick is sent modulo 65536
            seq_prev = seq
            ticks = wraps * 65536 + seq
            if gap > 2 and not rejoining:
                # ticks missed (this loop was held): its state is stale, and the valve is not
                # where the profile is by now (the drive held it seated, or took it): start
                # afresh and open again with the next cycle
                stalls += 1
                rejoining, integral, x_prev = True, 0.0, None
            t = (ticks * dt) % a.period_s
            x = f["encoder_counts"] * a.resolution_m
            v = 0.0 if x_prev is None else (x - x_prev) / dt
            x_prev = x
            if f["status_fault"]:
                # the drive's guard has the valve and closes it; it hands it back only to a
                # command that holds it seated (zero or seat-ward) with fault reset set, once
                # landed. The loop's state is from before the fault: start it afresh
                if not in_fault:
                    faults += 1
                in_fault, rejoining, integral = True, True, 0.0
                bus.send(can.Message(arbitration_id=cmd.frame_id, is_extended_id=False,
                                     data=cmd.encode({"seq": seq, "current_command": 0.0,
                                                      "enable": 1, "fault_reset": 1})))
                continue
            in_fault = False
            if rejoining and t < a.open_at_s:
                rejoining = False  # a new cycle: open as usual
            if rejoining:
                xr, vr, ar = 0.0, 0.0, 0.0  # handed back mid-cycle: hold it seated
            else:
                xr, vr, ar = reference(t, a.lift_m, a.open_at_s, a.rise_s, a.hold_s)
            v_err = vr + kp * (xr - x) - v
            current = ka * ar + kv * v_err + integral
            if abs(current) < i_max:  # anti-windup: integrate only inside the limit
                integral += ki * v_err * dt
            current = max(-i_max, min(i_max, current))
            bus.send(can.Message(arbitration_id=cmd.frame_id, is_extended_id=False,
                                 data=cmd.encode({"seq": seq, "current_command": current,
                                                  "enable": 1, "fault_reset": 0})))


if __name__ == "__main__":
    sys.exit(main())
