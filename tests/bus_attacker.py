"""A stranger on the LEG's bus, independent of lvvactl: python-can, msgpack and a UDP socket.

    python tests/bus_attacker.py KIND [--channel 239.74.163.2] [--after S] [--for S]

sends the attack KIND onto udp_multicast (run it inside tools/netns-run.sh beside a running
LEG) and prints one JSON line: what it sent. `leg` runs a whole LEG (controller, sequencer,
plant as `lvvactl` processes, lockstep or --realtime) with one attack beside it and prints the
outcome: each node's exit and last line, the plant's largest lift. It imports nothing of
lvvactl: the ids and layouts are the README's frame contract (DBC), written out here.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import can
import msgpack

GROUP, PORT = "239.74.163.2", 43113
FEEDBACK, COMMAND, TRIGGER, CONTROLWORD = 0x512, 0x392, 0x312, 0x212
SDO_RX, EMCY, NMT = 0x612, 0x092, 0x000
HB_DRIVE, HB_CTRL, HB_SEQ = 0x782, 0x712, 0x720
LISTENED = [0x000, 0x080, 0x092, 0x512, 0x192, 0x392, 0x212, 0x292, 0x312, 0x412, 0x592,
            0x612, 0x782, 0x712, 0x720]


def _msg(fid: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


def _feedback_seq(data: bytes) -> int:
    return int.from_bytes(bytes(data[:2]), "little")


def _wait_tick(bus: can.BusABC, tick: int, timeout_s: float = 60.0) -> None:
    """Until the plant's feedback says `tick` (or the plant is gone: `timeout_s`)."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        m = bus.recv(0.1)
        if m is not None and m.arbitration_id == FEEDBACK and len(m.data) == 8 \
                and _feedback_seq(m.data) >= tick:
            return


def attack(kind: str, bus: can.BusABC, sock: socket.socket, seconds: float) -> dict:
    """Send attack `kind` for about `seconds`; returns what was sent."""
    sent = 0
    t_end = time.monotonic() + seconds

    def send(fid: int, data: bytes) -> None:
        nonlocal sent
        bus.send(_msg(fid, data))
        sent += 1

    if kind == "none":  # the baseline: what the machine does to the LEG without a stranger
        pass
    elif kind == "short_sdo":  # issue 18: a 0-byte SDO request killed the controller
        for n in range(8):
            send(SDO_RX, bytes(n))
    elif kind == "short_emcy":  # ... and a short EMCY the sequencer's master
        for n in range(8):
            send(EMCY, bytes(n))
    elif kind == "every_id_length":  # every id x length 0-8, three payloads
        for fid in LISTENED:
            for n in range(9):
                for data in (bytes(n), b"\xff" * n, os.urandom(n)):
                    send(fid, data)
                    time.sleep(0.0002)
    elif kind == "forged_stopped":  # the drive's STOPPED, the plant running on
        send(HB_DRIVE, b"\x04")
    elif kind == "forged_stopped_peers":  # a STOPPED from the controller and the sequencer
        send(HB_CTRL, b"\x04")
        send(HB_SEQ, b"\x04")
    elif kind == "nmt_stop":  # CiA 301 NMT stop, all nodes
        send(NMT, b"\x02\x00")
    elif kind == "nmt_reset":
        send(NMT, b"\x81\x00")
    elif kind in ("replay", "replay_jump"):  # record feedback, play it back in a burst
        got: list[bytes] = []
        while len(got) < 100 and time.monotonic() < t_end:
            m = bus.recv(0.1)
            if m is not None and m.arbitration_id == FEEDBACK and len(m.data) == 8:
                got.append(bytes(m.data))
        if kind == "replay_jump":  # one frame 1000 ticks ahead
            seq = (_feedback_seq(got[-1]) + 1000) % 65536
            got = [struct.pack("<H", seq) + got[-1][2:]]
        for data in got:
            send(FEEDBACK, data)
    elif kind == "spoof_ahead":  # feedback one tick ahead, the valve said seated
        while time.monotonic() < t_end:
            m = bus.recv(0.1)
            if m is not None and m.arbitration_id == FEEDBACK and len(m.data) == 8:
                seq = (_feedback_seq(m.data) + 1) % 65536
                send(FEEDBACK, struct.pack("<H", seq) + bytes(3) + bytes(m.data[5:8]))
    elif kind == "int_data":  # msgpack data as an integer: python-can's bytearray(int)
        fields = {"timestamp": 0.0, "arbitration_id": FEEDBACK, "is_extended_id": False,
                  "is_remote_frame": False, "is_error_frame": False, "channel": None,
                  "dlc": 8, "data": 2**27, "is_fd": False, "bitrate_switch": False,
                  "error_state_indicator": False}
        for _ in range(8):
            sock.sendto(msgpack.packb(fields, use_bin_type=True), (GROUP, PORT))
            sent += 1
    elif kind == "race_command":  # +15 A on the command id, answering each feedback first
        while time.monotonic() < t_end:
            m = bus.recv(0.1)
            if m is not None and m.arbitration_id == FEEDBACK and len(m.data) == 8:
                # seq 16 | current 16 (mA, signed) | enable 1 | fault reset 1 (5 bytes)
                word = _feedback_seq(m.data) | 15000 << 16 | 1 << 32
                send(COMMAND, word.to_bytes(5, "little"))
    elif kind == "trigger_burst":  # 20 old triggers for valve 2 at once (a recording)
        for k in range(20):
            seq, lift, rise, hold = (k * 37) % 256, 6000, 1600, 2400  # µm, 10 µs, 10 µs
            word = seq | (k % 256) << 8 | 2 << 16 | 1 << 19 | lift << 20 | rise << 34 | \
                hold << 49
            send(TRIGGER, word.to_bytes(8, "little"))
    else:
        raise SystemExit(f"unknown attack {kind!r}")
    return {"kind": kind, "sent": sent}


KINDS = ["none", "short_sdo", "short_emcy", "every_id_length", "forged_stopped",
         "forged_stopped_peers", "nmt_stop", "nmt_reset", "replay", "replay_jump", "spoof_ahead",
         "int_data", "trigger_burst", "race_command", "sequencer_stop_2s"]


FIFO = {"controller": 60, "plant": 50, "sequence": 40}  # as tests/support.py RT_PRIORITY


def run_leg(kind: str, python: str, cwd: Path, realtime: bool, duration: float = 3.0,
            after: float = 0.8, fifo: bool = False, plant_args: tuple[str, ...] = (),
            sequencer: bool = True) -> dict:
    """A LEG (exhaust-1khz: one valve, 1 kHz, commanded lift 6.24 mm) with the attack `kind`
    `after` seconds into the plant's run; each node's outcome."""
    bus = f"udp_multicast:{GROUP}"
    rt = ["--realtime"] if realtime else []
    common = ["--bus", bus, "--scenario", "exhaust-1khz", "--json", *rt]
    procs = {}
    nodes = [("controller", ["controller"]), ("sequence", ["sequence", "--repeat"]),
             ("plant", ["plant", "--duration", str(duration), *plant_args,
                        *([] if sequencer else ["--no-sequencer"])])]
    for name, args in nodes if sequencer else [nodes[0], nodes[2]]:
        if fifo and realtime:
            args = [*args, "--rt-priority", str(FIFO[name])]
        procs[name] = subprocess.Popen([python, "-m", "lvvactl.cli", *args, *common], cwd=cwd,
                                       stdout=(cwd / f"{name}.json").open("w"),
                                       stderr=(cwd / f"{name}.err").open("w"))
    t_end = time.monotonic() + 120
    while "running" not in (cwd / "plant.err").read_text():
        if time.monotonic() > t_end or procs["plant"].poll() is not None:
            break
        time.sleep(0.05)
    sent: dict = {"kind": kind}
    with can.Bus(interface="udp_multicast", channel=GROUP) as abus:
        # `after` seconds of the LEG's own time (the feedback's tick, 1 kHz), not of the
        # wall's: a lockstep run on a quiet machine plays its 3 s in well under a second
        _wait_tick(abus, round(after / 1e-3))
        if kind == "sequencer_stop_2s" and sequencer:  # a process fault: held 2 s
            procs["sequence"].send_signal(signal.SIGSTOP)
            time.sleep(2.0)
            procs["sequence"].send_signal(signal.SIGCONT)
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            sent = attack(kind, abus, sock, 1.0)
            sock.close()
    out: dict = {"attack": sent, "realtime": realtime, "nodes": {}}
    deadline = time.monotonic() + duration * (1 if realtime else 10) + 60
    for name, p in procs.items():
        try:
            code = p.wait(max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            code = "hung"
        err = (cwd / f"{name}.err").read_text().strip().splitlines()
        try:
            report = json.loads((cwd / f"{name}.json").read_text())
        except ValueError:
            report = {}
        out["nodes"][name] = {"exit": code, "last": err[-1] if err else ""}
        if name == "plant" and report:
            out["lift_max_mm"] = round(1e3 * max(report["lift_max_m"].values()), 3)
            out["openings"] = sum(report["openings"].values())
            out["drive_guard"] = report.get("drive_guard")
        if report.get("counters"):
            c = report["counters"]
            out["nodes"][name]["counted"] = c["received"] == c["accepted"] + c["ignored"] + \
                c["rejected"]
            out["nodes"][name]["conflict"] = c.get("conflict")
            out["nodes"][name]["refuted"] = c.get("refuted")
            out["nodes"][name]["counters"] = c
        if name == "sequence" and report:
            out["nodes"][name]["sent"] = report.get("sent")
            out["nodes"][name]["late_skipped"] = report.get("late_skipped")
        if name == "controller" and report.get("canopen"):
            out["nodes"][name]["nmt"] = report["canopen"]["2"]["nmt_state"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=[*KINDS, "leg"])
    ap.add_argument("--attack", choices=KINDS, help="with leg: the attack beside it")
    ap.add_argument("--python", default=sys.executable, help="with leg: the lvvactl's python")
    ap.add_argument("--cwd", type=Path, default=Path("."))
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--fifo", action="store_true", help="with leg: the nodes under SCHED_FIFO")
    ap.add_argument("--after", type=float, default=0.0)
    ap.add_argument("--for", dest="seconds", type=float, default=1.0)
    args = ap.parse_args()
    if args.kind == "leg":
        print(json.dumps(run_leg(args.attack, args.python, args.cwd, args.realtime,
                                 fifo=args.fifo)))
        return
    time.sleep(args.after)
    with can.Bus(interface="udp_multicast", channel=GROUP) as bus:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        print(json.dumps(attack(args.kind, bus, sock, args.seconds)))


if __name__ == "__main__":
    main()
