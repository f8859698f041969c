"""The outside attacker's harness of issue 18's second round (a tester who saw only the
README and the public interfaces): `lvvactl` nodes as processes on udp_multicast, a
stranger's python-can bus beside them, frames encoded with the shipped DBC by cantools, the
plant's trace read back. Kept as the attacker wrote it, pointed at this tree."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from importlib.resources import files
from pathlib import Path

import can
import cantools
import numpy as np

GROUP = "239.74.163.2"
BUS = f"udp_multicast:{GROUP}"
LV = [sys.executable, "-m", "lvvactl.cli"]
DBC = cantools.database.load_file(str(files("lvvactl.protocol") / "lvva.dbc"))
FB = DBC.get_message_by_name("DRIVE_FEEDBACK_2")
TR = DBC.get_message_by_name("LEG_TRIGGER_2")
CMD = DBC.get_message_by_name("CURRENT_COMMAND_2")
SC = DBC.get_message_by_name("STAMPED_CONTROL_2")
EDS = str(files("lvvactl.protocol") / "acj055.eds")


def open_bus() -> can.BusABC:
    return can.Bus(interface="udp_multicast", channel=GROUP, fd=True,
                   receive_own_messages=False)


class Node:
    def __init__(self, name: str, argv: list[str], workdir: str) -> None:
        self.name = name
        self.err_path = os.path.join(workdir, f"{name}.err")
        self.out_path = os.path.join(workdir, f"{name}.out")
        with open(self.out_path, "w") as out, open(self.err_path, "w") as err:
            self.p = subprocess.Popen(argv, stdout=out, stderr=err, cwd=workdir)

    def wait(self, timeout: float) -> int | None:
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def kill(self, sig: int = signal.SIGKILL) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.p.pid, sig)

    def stderr(self) -> str:
        return Path(self.err_path).read_text()

    def summary(self) -> dict:
        text = Path(self.out_path).read_text()
        try:
            return json.loads(text)
        except ValueError:
            return {}


def start(workdir: str, duration: float = 2.5, ctrl_args: tuple[str, ...] = (),
          fifo: list[str] | None = None) -> dict[str, Node]:
    """Controller and plant (no sequencer), real time, the exhaust at 1 kHz."""
    os.makedirs(workdir, exist_ok=True)
    rt = ["--realtime", *(fifo or [])]
    common = ["--bus", BUS, "--scenario", "exhaust-1khz", "--json"]
    return {"controller": Node("controller", [*LV, "controller", *common, *rt, *ctrl_args],
                               workdir),
            "plant": Node("plant", [*LV, "plant", *common, *rt, "--duration", str(duration),
                                    "--trace", "trace.npz", "--no-sequencer"], workdir)}


def wait_for_id(bus: can.BusABC, can_id: int, timeout: float = 60.0) -> can.Message | None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        m = bus.recv(0.1)
        if m is not None and m.arbitration_id == can_id:
            return m
    return None


def finish(nodes: dict[str, Node], timeout: float = 60.0) -> dict:
    res = {}
    t_end = time.monotonic() + timeout
    for name, n in nodes.items():
        rc = n.wait(max(0.1, t_end - time.monotonic()))
        if rc is None:
            n.kill(signal.SIGTERM)
            rc = n.wait(3)
            if rc is None:
                n.kill()
                n.wait(3)
                rc = "HUNG"
        res[name] = {"rc": rc, "traceback": "Traceback" in n.stderr()}
    return res


def trace_figures(path: str, valve: str = "exhaust") -> dict:
    d = np.load(path)
    ch = [str(c) for c in d["channels"]]
    col = {c: d[valve][:, i] for i, c in enumerate(ch)}
    x = col["x"]
    seat_idx = np.nonzero(np.diff(col["seatings"]) > 0)[0] + 1
    seat_v = [float(abs(col["seat_v"][i])) for i in seat_idx]
    return {"x_max_mm": float(x.max() * 1e3), "seat_v_max": max(seat_v, default=0.0)}


def last_tick(bus: can.BusABC, timeout: float = 1.0) -> int | None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        m = bus.recv(0.05)
        if m is not None and m.arbitration_id == 0x512 and len(m.data) == 8:
            tick = FB.decode(m.data)["seq"]
            while (m2 := bus.recv(0)) is not None:
                if m2.arbitration_id == 0x512 and len(m2.data) == 8:
                    tick = FB.decode(m2.data)["seq"]
            return tick
    return None


def trigger(bus: can.BusABC, lift_m: float, rise_s: float, hold_s: float) -> None:
    seq = (last_tick(bus) + 1) & 0xFF
    data = TR.encode({"seq": seq, "cycle": 0, "valve": 2, "action": 1, "lift": lift_m,
                      "rise_time": rise_s, "hold": hold_s}, scaling=True, strict=False)
    bus.send(can.Message(arbitration_id=TR.frame_id, data=data, is_extended_id=False))


def reset(bus: can.BusABC) -> None:
    seq = (last_tick(bus) + 1) & 0xFF
    bus.send(can.Message(arbitration_id=0x412, data=SC.encode({"seq": seq, "fault_reset": 1}),
                         is_extended_id=False))


def cmd(seq: int, amps: float) -> can.Message:
    return can.Message(arbitration_id=0x392, is_extended_id=False,
                       data=CMD.encode({"seq": seq & 0xFFFF, "current_command": amps,
                                        "enable": 1, "fault_reset": 0}))
