# ruff: noqa  (helper-41's rig, kept as it wrote it but for its path and the unused names)
"""helper-41's outside attack on the drive's own safety (its cases: tests/hil/test_outside_drive_guard.py).

Deterministic in-process rig: plant (real-time mode, tick-driven by us), controller, sequencer
on a python-can virtual bus. Fault injection on the controller's side.

Controller behaviour per tick is given by a function mode(tick) -> one of
  'ok'      : controller polls, answers normally
  'freeze'  : controller does not poll (its feedback piles up; read later as backlog)
  'drop'    : controller polls, but its current command frame is lost on the bus
  'late'    : controller polls, its command is delivered one tick later (after next publish)
  'restart' : controller replaced by a fresh node this tick (then polls)
and an optional current transform xform(tick, current) -> current (plausible-but-wrong commands).
"""
import itertools
import sys
import can
import numpy as np

from lvvactl.hil.scenario import load_scenario
from lvvactl.hil import assemble as A
from lvvactl.plant.layout import X, V, XPEAK, SEAT_V, SEATINGS

_chan = itertools.count()
CMD_BASE = 0x390


class Rig:
    def __init__(self, scenario="exhaust-1khz", n_cycles=6, watchdog_s=0.002):
        self.sc = load_scenario(scenario)
        self.setups = A.setups_for(self.sc)
        ch = f"h41-{scenario}-{next(_chan)}-{id(self)}"
        mk = lambda: can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        self._mk = mk
        self.dt = self.setups[0].ctrl_consts.dt
        self.ticks_per_cycle = int(round(self.sc.sequence.period_s / self.dt))
        self.n_ticks = n_cycles * self.ticks_per_cycle
        self.pbus, self.cbus, self.sbus = mk(), mk(), mk()
        self.plant = A.plant_node(self.pbus, self.setups, self.n_ticks + 10, lockstep=False,
                                  command_watchdog_s=watchdog_s)
        self.ctrl = self._new_ctrl()
        self.seq = A.sequencer_node(self.sbus, self.sc, self.setups, lockstep=False,
                                    clock=None, repeat=True)
        self.plant.warm_up()
        self.seq.start()
        self.held = []  # late commands
        self.cmd_ids = {CMD_BASE + s.valve.node for s in self.setups}
        self.lifts = {s.valve.node: [e.lift_m for e in self.sc.sequence.events
                                     if e.valve == s.valve.name] for s in self.setups}
        self.events = {s.valve.node: [e for e in self.sc.sequence.events
                                      if e.valve == s.valve.name] for s in self.setups}

    def _new_ctrl(self):
        if getattr(self, "ctrl", None) is not None:
            try:
                self.cbus.shutdown()
            except Exception:
                pass
            self.cbus = self._mk()
        c = A.controller_node(self.cbus, self.setups, lockstep=False)
        c.clock = lambda: self.plant.tick * self.dt
        orig_send = c.send
        rig = self

        def send(msg, _orig=orig_send):
            if msg.arbitration_id in rig.cmd_ids:
                m = rig._mode_now
                if m == "drop":
                    return
                if rig.xform is not None:
                    msg = rig._xform(msg)
                if m == "late":
                    rig.held.append(msg)
                    return
            _orig(msg)
        c.send = send
        try:
            c.warm_up()
        except Exception:
            pass
        return c

    def _xform(self, msg):
        from lvvactl.protocol import frames  # noqa
        node = msg.arbitration_id - CMD_BASE
        seq = int.from_bytes(msg.data[0:2], "little")
        cur = int.from_bytes(msg.data[2:4], "little", signed=True) * 1e-3
        new = self.xform(self.plant.tick, cur, self.state(node))
        if new == cur:
            return msg
        raw = int(round(new * 1000))
        raw = max(min(raw, 20000), -20000)
        data = bytearray(msg.data)
        data[2:4] = raw.to_bytes(2, "little", signed=True)
        return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data),
                           is_extended_id=False)

    def state(self, node):
        d = self.plant.drives[node]
        return d.state[0]

    def run(self, mode=lambda t: "ok", xform=None, on_tick=None):
        self.xform = xform
        self._mode_now = "ok"
        nodes = list(self.plant.drives)
        res = {n: dict(seat_v=[], peak_per_cycle=[0.0] * (self.n_ticks // self.ticks_per_cycle + 1),
                       max_x=0.0, trips=0, opened_cycles=set()) for n in nodes}
        prev_seat = {n: int(self.plant.drives[n].state[2][SEATINGS]) for n in nodes}
        prev_trip = {n: False for n in nodes}
        for t in range(self.n_ticks):
            m = mode(t)
            self._mode_now = m
            self.plant.publish()
            if self.held:  # late commands of the previous tick arrive now
                for msg in self.held:
                    self.cbus.send(msg)
                self.held = []
            self.seq.poll()
            if m == "restart":
                self.ctrl = self._new_ctrl()
                m = "ok"
                self._mode_now = m
            if m != "freeze":
                self.ctrl.poll()
                self.ctrl.watchdog(t * self.dt)
            self.seq.poll()
            self.plant.poll(0.0)
            self.plant.advance()
            cyc = t // self.ticks_per_cycle
            for n in nodes:
                d = self.plant.drives[n]
                ps, pcnt = d.state[0], d.state[2]
                r = res[n]
                pk = max(ps[XPEAK], ps[X])
                r["peak_per_cycle"][cyc] = max(r["peak_per_cycle"][cyc], pk)
                r["max_x"] = max(r["max_x"], pk)
                s = int(pcnt[SEATINGS])
                if s != prev_seat[n]:
                    r["seat_v"].append((t, s - prev_seat[n], float(ps[SEAT_V])))
                    prev_seat[n] = s
                tr = d.guard.tripped
                if tr and not prev_trip[n]:
                    r["trips"] += 1
                prev_trip[n] = tr
            if on_tick:
                on_tick(self, t)
        return res

    def close(self):
        for b in (self.pbus, self.cbus, self.sbus):
            try:
                b.shutdown()
            except Exception:
                pass


def summarize(rig, res):
    out = {}
    for n, r in res.items():
        lift = max(rig.lifts[n])
        worst_v = max((abs(v) for _, _, v in r["seat_v"]), default=0.0)
        pcs = r["peak_per_cycle"][: rig.n_ticks // rig.ticks_per_cycle]
        out[n] = dict(max_x_mm=r["max_x"] * 1e3, over_mm=(r["max_x"] - lift) * 1e3,
                      worst_seat_v=worst_v, trips=r["trips"],
                      peaks_mm=[round(p * 1e3, 3) for p in pcs],
                      last_ok=pcs[-1] > 0.97 * lift, n_seat=len(r["seat_v"]))
    return out


