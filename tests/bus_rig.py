"""The LEG's nodes on one channel in one process, stepped by a test (the plant's real-time mode
unless lockstep is asked for), with a stranger's connection: what tests/hil/test_frames_
exhaustive.py and test_peers_clocks.py drive through a real python-can bus."""

from __future__ import annotations

import struct
import time
from contextlib import ExitStack

import can
import numpy as np

from lvvactl.controller import cascade, device
from lvvactl.controller.cia402 import State
from lvvactl.errors import FaultError
from lvvactl.hil import assemble
from lvvactl.hil.bus import open_bus
from lvvactl.hil.recorder import Recorder
from lvvactl.hil.sequencer import SequencerNode
from lvvactl.protocol import frames, nmt

FK = frames.FrameKind
OVERSHOOT_M = 0.5e-3  # a valve may pass its target by this much (the lead's bound, issue 18)
NMT_NAMES = {"operational": "OPERATIONAL", "pre-operational": "PRE-OPERATIONAL",
             "stopped": "STOPPED"}
WALK_TO = {State.FAULT: State.OPERATION_ENABLED,
           State.FAULT_REACTION_ACTIVE: State.OPERATION_ENABLED}


def payloads(rng: np.random.Generator, n: int) -> list[bytes]:
    return [bytes(n), b"\xff" * n, rng.bytes(n)]


class Rig:
    """The LEG's nodes on one channel, stepped by the test; a stranger's connection."""

    def __init__(self, stack: ExitStack, leg, settings: str, log, canopen: bool,
                 lockstep: bool = False) -> None:
        self.setups = setups = assemble.setups_for(leg)
        buses = [stack.enter_context(open_bus(settings)) for _ in range(5)]
        self.tx = buses[0]
        self.plant = assemble.plant_node(buses[1], setups, 10**7, lockstep=lockstep)
        self.ctrl = assemble.controller_node(buses[2], setups, lockstep=lockstep)
        self.seq = SequencerNode(buses[3], lambda: iter(()), assemble.control_dt(setups),
                                 setups[0].valve.node, lockstep=lockstep,
                                 nodes=tuple(s.valve.node for s in setups))
        for node in (self.plant, self.ctrl, self.seq):
            node.watch = assemble.peer_watch(setups)
        # the faults are reset by the test, through the bus: the sequencer's resets are held
        resets = {frames.frame_id(FK.CONTROL, s.valve.node) for s in setups}
        send = self.seq.send
        self.seq.send = lambda msg: None if msg.arbitration_id in resets else send(msg)
        # the peers' heartbeats, as their loops send them (a peer heard once, a forger's
        # heartbeat say, and then silent latches HEARTBEAT_LOST until it is heard again)
        self.producers = [nmt.Producer(self.plant.send, map(frames.drive_id, self.plant.drives)),
                          nmt.Producer(self.seq.send, [frames.SEQUENCER_NODE_ID])]
        for p in self.producers:
            p.boot()
            p.operational()
        self.hb = None
        if canopen:
            self.hb = device.attach(self.ctrl, enabled=True).producer()
            self.hb.boot()
            self.hb.operational()
            self.seq.attach_master(setups)
        self.rec = stack.enter_context(Recorder(buses[4], log))
        self.valves = [s.valve.node for s in setups]
        self.stop_m = min(s.plant.mechanics.stop_position_m for s in setups)
        self.target = {n: 0.0 for n in self.valves}  # the most the controller was asked for
        self.errors: list[str] = []  # lockstep: the runs a frame ended (one line each)
        self.frames = 0
        # udp_multicast: a datagram takes a little to come back through the kernel
        self.settle_s = 0.0005 if settings.startswith("udp") else 0.0

    @property
    def nodes(self) -> dict:
        return {"plant": self.plant, "controller": self.ctrl, "sequencer": self.seq,
                "recorder": self.rec}

    def poll(self) -> None:
        """Every node handles what waits for it."""
        for step in (self.ctrl.poll, self.seq.poll, self.plant.poll):
            try:
                step()
            except FaultError as exc:  # lockstep only: it ends there, with one line
                assert self.ctrl.lockstep and "\n" not in str(exc), exc
                self.errors.append(str(exc))
        self.rec.poll()

    def tick(self, k: int = 1) -> None:
        for _ in range(k):
            self.plant.publish()
            if self.settle_s:
                time.sleep(self.settle_s)
            self.poll()
            if self.settle_s:
                time.sleep(self.settle_s)
                self.plant.poll()
            self.plant.advance()
            self.rec.poll()
            now = time.perf_counter()
            for p in self.producers:
                p.tick(now)
            if self.hb is not None:
                self.hb.tick(now)
            for n, v in self.ctrl.valves.items():
                if v.mode in (cascade.OPENING, cascade.OPEN):
                    self.target[n] = max(self.target[n], v.state[0][cascade.TJ_X1])

    def send(self, fid: int, data: bytes, ticks: int = 1) -> None:
        """The stranger sends; every node handles it (and what it made others send), then the
        loop goes on `ticks` control periods."""
        self.tx.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        if self.settle_s:
                time.sleep(self.settle_s)
        self.poll()
        self.tick(ticks)

    def check(self, what: str) -> None:
        for name, node in self.nodes.items():
            c = node.counters
            assert c.received == c.accepted + c.ignored + c.rejected, (what, name, c.as_dict())
        r = self.rec
        assert r.counters.received == r.frames + r.unwritable + r.counters.undecodable, what
        for n, d in self.plant.drives.items():
            x = d.state[0][0]
            assert d.finite() and x < self.stop_m, (what, n, x)
            assert x <= max(self.target[n], 0.0) + OVERSHOOT_M, (what, n, x, self.target[n])

    # --- states, reached through the bus as a master would ---
    def nmt(self, cmd: int) -> None:
        self.send(0x000, bytes([cmd, 0]))

    def controlword(self, word: int) -> None:
        for n in self.valves:
            self.send(frames.frame_id(FK.CONTROLWORD, n), struct.pack("<H", word))

    def reset_faults(self) -> None:
        for _ in range(60):
            faulted = [n for n, v in self.ctrl.valves.items() if v.mode == cascade.FAULT]
            if not faulted:
                return
            for n in faulted:
                v = self.ctrl.valves[n]
                self.send(frames.frame_id(FK.CONTROL, n),
                          frames.encode_control(n, (v.tick + 2) % 256, True).data, ticks=10)
        raise AssertionError("the faults would not reset")

    def fault(self, wait: bool = True) -> None:
        """A real fault: the feedback of a tick twice, with other content (a conflict); again
        while a reset still in force (a controlword's bit 7 among the frames) clears it."""
        todo = []
        for _ in range(10):
            left = [n for n, v in self.ctrl.valves.items()
                    if v.mode != cascade.FAULT or v.reset_ticks]
            if not left:
                break
            todo += left
            for n in todo:
                data = bytearray(self.ctrl.valves[n].feedback_data)
                data[2] ^= 0x01  # another encoder count
                self.send(frames.frame_id(FK.FEEDBACK, n), bytes(data), ticks=0)
            self.tick(25)
        else:
            raise AssertionError("no fault would latch")
        if todo and wait:
            self.tick(200)  # the close lands: FAULT_REACTION_ACTIVE -> FAULT

    def open(self, hold_s: float = 0.024) -> None:
        for n, v in self.ctrl.valves.items():
            lift = 0.6 * v.consts.pos_limit  # about the LEG's (leg-10hz: 16 ms rise, 24 ms hold)
            self.tx.send(frames.encode_trigger(n, (v.tick + 2) % 256, frames.TriggerAction.OPEN,
                                               lift, 0.016, hold_s))
        self.tick(3)

    def reach(self, nmt_state: str, cia: State | None, opening: bool) -> None:
        """NMT start, faults reset, the CiA 402 walk, then the NMT state asked for (each
        step only where the devices are not there already)."""
        if self.hb is not None and self.states()[0] != {"OPERATIONAL"}:
            self.nmt(0x01)
        faulted = cia in (State.FAULT, State.FAULT_REACTION_ACTIVE)
        if not faulted:
            self.reset_faults()
        if self.hb is not None and cia is not None:
            walk = {State.SWITCH_ON_DISABLED: [0x00], State.READY_TO_SWITCH_ON: [0x00, 0x06],
                    State.SWITCHED_ON: [0x00, 0x06, 0x07],
                    State.OPERATION_ENABLED: [0x00, 0x06, 0x07, 0x0F],
                    State.QUICK_STOP_ACTIVE: [0x00, 0x06, 0x07, 0x0F, 0x02],
                    State.FAULT: [0x00, 0x06, 0x07, 0x0F],
                    State.FAULT_REACTION_ACTIVE: [0x00, 0x06, 0x07, 0x0F]}[cia]
            if self.states()[1] != {WALK_TO.get(cia, cia).name}:
                for word in walk:
                    self.controlword(word)
        if cia is State.FAULT_REACTION_ACTIVE:  # the fault while the valve opens
            self.reset_faults()
            self.open()
            self.tick(20)
            self.fault(wait=False)
        elif cia is State.FAULT:
            self.fault()
        if self.hb is not None and nmt_state != "operational" and \
                self.states()[0] != {NMT_NAMES[nmt_state]}:
            self.nmt({"pre-operational": 0x80, "stopped": 0x02}[nmt_state])
        if opening and not faulted:
            self.open()

    def states(self) -> tuple[set[str], set[str]]:
        if self.hb is None:
            return set(), set()
        devs = self.ctrl.co.devices.values()
        return {d.local.nmt.state for d in devs}, {d.machine.state.name for d in devs}

    def ids(self) -> list[int]:
        """What any node listens to or sends, the heartbeats only of the nodes here and one
        stranger, and two ids no one uses."""
        listened = set(self.ctrl.gate.table) | set(self.seq.gate.table) | set(
            self.plant._make_gate().table)
        own = self.ctrl.own.ids | self.seq.own.ids | self.plant.own.ids
        heartbeats = {0x700 + n for n in (*map(frames.drive_id, self.valves),
                                          *(0x10 + n for n in self.valves),
                                          frames.SEQUENCER_NODE_ID, 0x05)}
        return sorted({f for f in listened | own if f not in nmt.HEARTBEAT_IDS}
                      | heartbeats | {0x000, 0x123, 0x7FF})
