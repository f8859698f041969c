# ruff: noqa: E701, E702, E501, SIM115, B007  (helper-35's rig, kept as it wrote it)
"""helper-35's outside attack on "the valve never hits its stop and never lands hard" (issue 21,
the LEG trigger's shortest proven rise): its one-process rig (plant, controller as a CANopen
device and an idle sequencer on one python-can virtual channel, stepped a control period at a
time; its own raw frames) and the cases that broke the claim, each with what it measured
before the fix. Judged by the plant's own state: the valve's top and its worst seating speed."""

from __future__ import annotations

import struct
import time
import uuid
from contextlib import ExitStack

import can
import pytest

from lvvactl.controller import cascade, device
from lvvactl.hil import assemble
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.sequencer import SequencerNode
from lvvactl.plant import model
from lvvactl.protocol import frames, nmt

IX, IV, ISV = model.STATE.index("x"), model.STATE.index("v"), model.STATE.index("seat_v")
OPEN = frames.TriggerAction.OPEN
STOP_M, SEAT_V_MAX = 9.5e-3, 0.05
n, N = 2, 0x12


class Rig:
    def __init__(self, scenario="exhaust-1khz", enabled=True):
        self.stack = ExitStack()
        ch = "h35-" + uuid.uuid4().hex[:8]
        self.setups = setups = assemble.setups_for(load_scenario(scenario))
        buses = [can.Bus(interface="virtual", channel=ch, receive_own_messages=False) for _ in range(4)]
        self.tx = buses[0]
        self.plant = assemble.plant_node(buses[1], setups, 6000, lockstep=False)
        self.ctrl = assemble.controller_node(buses[2], setups, lockstep=False)
        self.seq = SequencerNode(buses[3], lambda: iter(()), assemble.control_dt(setups),
                                 setups[0].valve.node, lockstep=False,
                                 nodes=tuple(s.valve.node for s in setups))
        for node in (self.plant, self.ctrl, self.seq):
            node.watch = assemble.peer_watch(setups)
        self.producers = [nmt.Producer(self.plant.send, map(frames.drive_id, self.plant.drives)),
                          nmt.Producer(self.seq.send, [frames.SEQUENCER_NODE_ID])]
        for p in self.producers: p.boot(); p.operational()
        self.side = device.attach(self.ctrl, enabled=enabled)
        self.hb = self.side.producer()
        self.hb.boot(); self.hb.operational()
        self.valves = [s.valve.node for s in setups]
        self.xmax = {n: -1.0 for n in self.valves}; self.seat_v_min = {n: 0.0 for n in self.valves}
        self.rx_log = []
        self._sv_last = {}
        self.k = 0
        self.dt = assemble.control_dt(setups)
    def poll(self):
        for step in (self.ctrl.poll, self.seq.poll, self.plant.poll):
            step()
    def tick(self, k=1):
        for _ in range(k):
            self.plant.publish(); self.poll(); self.plant.advance()
            now = time.perf_counter()
            for p in self.producers: p.tick(now)
            self.hb.tick(now)
            for n, d in self.plant.drives.items():
                s = d.state[0]
                self.xmax[n] = max(self.xmax[n], s[IX])
                if s[ISV] != self._sv_last.get(n):  # a new seating (seat_v holds the last one)
                    self.seat_v_min[n] = min(self.seat_v_min[n], s[ISV]); self._sv_last[n] = s[ISV]
            self.k += 1
            self._drain()
    def _drain(self):
        while True:
            m = self.tx.recv(0)
            if m is None: break
            self.rx_log.append((self.k, m.arbitration_id, bytes(m.data)))
    def send(self, fid, data, ticks=1):
        self.tx.send(can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False))
        self.poll(); self._drain(); self.tick(ticks)
    # --- raw SDO (expedited) ---
    def sdo_w(self, node, idx, sub, value, size, ticks=1):
        cmd = {1: 0x2F, 2: 0x2B, 4: 0x23}[size]
        n0 = len(self.rx_log)
        self.send(0x600 + node, struct.pack("<BHB", cmd, idx, sub) + int(value).to_bytes(4, "little", signed=value < 0), ticks=ticks)
        for k, fid, d in self.rx_log[n0:]:
            if fid == 0x580 + node:
                if d[0] == 0x80: return struct.unpack("<I", d[4:8])[0]
                return 0
        return None
    def sync(self, ticks=1):
        self.send(0x080, b"", ticks)
    def sdo_r(self, node, idx, sub):
        n0 = len(self.rx_log)
        self.send(0x600 + node, struct.pack("<BHB", 0x40, idx, sub) + bytes(4), ticks=1)
        for k, fid, d in self.rx_log[n0:]:
            if fid == 0x580 + node:
                if d[0] == 0x80: return ("abort", hex(struct.unpack("<I", d[4:8])[0]))
                return struct.unpack("<i", d[4:8])[0]
        return None
    def cw(self, node, word, ticks=1):
        self.send(0x200 + node, struct.pack("<H", word), ticks)
    def x(self, n):
        return self.plant.drives[n].state[0][IX]
    def v(self, n):
        return self.plant.drives[n].state[0][IV]
    def trig(self, n, action, lift, rise, hold, ticks=1):
        v = self.ctrl.valves[n]
        msg = frames.encode_trigger(n, (v.tick + 1) % 256, action, lift, rise, hold)
        self.send(msg.arbitration_id, msg.data, ticks)
    def emcys(self, node):
        return [(k, d.hex()) for k, fid, d in self.rx_log if fid == 0x80 + node]
    def reset_stats(self):
        for n in self.valves:
            self.xmax[n] = -1.0; self.seat_v_min[n] = 0.0
            self._sv_last[n] = self.plant.drives[n].state[0][ISV]
    def report(self, n=2):
        return dict(xmax_mm=round(self.xmax[n]*1e3, 4), seat_v_min=round(self.seat_v_min[n], 4))



@pytest.fixture
def rig():
    r = Rig()
    yield r
    for b in (r.tx, r.plant.bus, r.ctrl.bus, r.seq.bus):
        b.shutdown()


def test_a_reopen_while_closing_is_refused_not_reversed_onto_the_stop(rig):
    """Before: open 9.2 mm in the shortest rise, a 5 ms hold, and 25 periods later (the close
    begun) open again: 9.73 mm, the 9.5 mm stop hit, EMCY only after."""
    r = rig; r.tick(30)
    rise = r.ctrl.valves[n].consts.rise_min
    for _ in range(2):
        r.trig(n, OPEN, 0.0092, rise, 0.005, ticks=25)
        r.trig(n, OPEN, 0.0092, rise, 0.02, ticks=75)
    assert r.xmax[n] < STOP_M and r.seat_v_min[n] >= -SEAT_V_MAX, r.report()
    assert r.ctrl.valves[n].refused_triggers >= 2


def test_a_retrigger_while_opening_is_refused_and_lands_softly(rig):
    """Before (its bus fuzzer, seed 7): 0.713 mm, 3 periods later 0.102 mm, 1 later 8.056 mm
    with a 2 ms hold, each inside what was accepted: landed at 0.142 m/s, nothing refused."""
    r = rig; r.tick(30)
    rise = r.ctrl.valves[n].consts.rise_min
    r.trig(n, OPEN, 0.000713, rise, 0.0022, ticks=3)
    r.trig(n, OPEN, 0.000102, rise, 0.01898, ticks=1)
    r.trig(n, OPEN, 0.008056, rise, 0.002, ticks=1)
    r.tick(150)
    assert r.seat_v_min[n] >= -SEAT_V_MAX and r.xmax[n] < 1e-3, r.report()
    assert r.ctrl.valves[n].refused_triggers == 2


@pytest.mark.parametrize("speed", [0.15, 0.3, 0.6])
def test_a_cyclic_set_point_ramp_neither_slams_the_seat_nor_reaches_the_stop(rig, speed):
    """CSP (mode 8): a straight ramp 0 -> 9200 counts and back at a constant speed. Before:
    0.15 m/s landed at 0.125 m/s, 0.3 at 0.170, and 0.6 reached 9.53 mm, no EMCY below."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    c = int(speed * 1000)
    for t in list(range(0, 9200, c)) + [9200] * 40 + list(range(9200, 0, -c)) + [0] * 80:
        r.sdo_w(N, 0x607A, 0, int(t), 4, ticks=0); r.sync(1)
    assert r.xmax[n] < STOP_M and r.seat_v_min[n] >= -SEAT_V_MAX, r.report()
    # a ramp that runs into the limit at speed is a following error, said by EMCY 0x8611
    assert any(d.startswith("1186") for _, d in r.emcys(N)), r.emcys(N)


@pytest.mark.parametrize("limit,lift", [(2000, 5000), (4000, 6000)])
def test_a_cyclic_ramp_past_the_software_limit_is_stopped_at_it(rig, limit, lift):
    """CSP, 0x607D max lowered (helper-38, outside attack): the master's ramp at 0.3 m/s runs
    past it. The set-points are clipped to it (CiA 402) and, on the way, slowed so that the
    reference can brake to it at the proven deceleration: it comes to rest there. Before: the
    reference stopped dead at the clip and the valve ran on to 2.88-2.90 mm (limit 2 mm) and
    4.73 mm (limit 4 mm), no EMCY, and came back onto its seat at 0.31 m/s."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    assert r.sdo_w(N, 0x607D, 2, limit, 4) == 0
    c = 300  # counts a period at 1 kHz: 0.3 m/s, up and down (the descent is braked:
    # test_csp_a_master_s_fast_descent_onto_the_seat_is_braked_to_a_landing)
    for t in list(range(0, lift, c)) + [lift] * 40 + list(range(limit, 0, -c)) + [0] * 80:
        r.sdo_w(N, 0x607A, 0, int(t), 4, ticks=0); r.sync(1)
    # at the limit (after: 2.0005 and 3.9994 mm), never on towards the master's lift
    assert r.xmax[n] < limit * 1e-6 + 2e-5, r.report()
    assert not r.emcys(N), r.emcys(N)  # held, not a fault
    assert r.seat_v_min[n] >= -SEAT_V_MAX, r.report()


@pytest.mark.parametrize("lift,rise,speed", [(5000, 20, 0.1), (5000, 20, 0.3), (8000, 40, 0.5),
                                             (8000, 40, 0.6), (2000, 20, 0.3), (2000, 20, 0.6),
                                             (500, 20, 0.1), (300, 20, 0.0)])
def test_csp_a_master_s_fast_descent_onto_the_seat_is_braked_to_a_landing(rig, lift, rise,
                                                                           speed):
    """CSP: a min-jerk rise (`rise` ms), held, then a straight descent at `speed` onto the seat, as
    a master that does not slow down sends it. The drive slows the set-points so the reference
    reaches the seat band no faster than a landing, braking at its own close's peak
    deceleration: no EMCY (the master's set-points are each followable) and the valve lands
    as a close does; `speed` 0: a step onto the seat. Before (helper-38, outside attack):
    followed to the seat, 0.1 m/s landed at 0.06 m/s, 0.3 at 0.25, 0.5 at 0.44 (lockstep 0.18
    and a following error). Braked at the proven deceleration alone (helper-39): from holds
    at 0.3-2 mm, in the exhaust's cracking region at this 1 kHz loop, 0.14-0.44 m/s (the step
    from 0.3 mm 0.196); the last approach is now spread over SEAT_APPROACH_PERIODS."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    tau = [k / rise for k in range(1, rise + 1)]
    up = [round(lift * (10 * t**3 - 15 * t**4 + 6 * t**5)) for t in tau]
    c = round(speed * 1000)  # counts a period at 1 kHz
    down = list(range(lift, 0, -c)) if c else []
    pts = [0] * 5 + up + [lift] * 20 + down + [0] * 80
    for t in pts:
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    r.tick(60)
    assert not r.emcys(N), r.emcys(N)
    # the lift: within 50 um from 2 mm up; below, the issue-18 bound (0.5 mm past): at this
    # 1 kHz loop, a third of the drive's rate, the exhaust's cracking region makes small
    # lifts overshoot, the firmware's own LEG trigger alike (0.3 mm to 0.494, 0.5 to 0.632;
    # 0.349 and 0.543 at 3 kHz), README
    assert r.xmax[n] - lift * 1e-6 < (5e-5 if lift >= 2000 else 5e-4), r.report()
    assert r.xmax[n] > lift * 1e-6 - 5e-5 and r.x(n) < 1e-4, r.report()
    # measured by the plant at the seat: as slow as the firmware's own close (after: at
    # most 0.01 m/s in every case here)
    assert r.seat_v_min[n] >= -cascade.LANDING_SPEED_M_PER_S, r.report()
    assert r.side.devices[n].csp_braked > 0  # braked by the drive, not the master


@pytest.mark.parametrize("cw", [0x07, 0x06, 0x02])
def test_csp_re_enabled_mid_close_with_seat_set_points_lands_without_a_fault(rig, cw):
    """CSP: a 0.3 m/s descent from 5 mm; at 3 mm the master disables operation (0x07), shuts
    down (0x06) or quick-stops (0x02), so the drive closes the valve itself; 5 ms later it
    enables again (0x0F, via 0x06/0x07) and sends set-points on the seat. Those are the
    close's own end: no fault, and it lands softly. Before (helper-39): each set-point on the
    seat was judged a jump from the close's reference, EMCY 0x8611."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    tau = [k / 30 for k in range(1, 31)]
    up = [round(5000 * (10 * t**3 - 15 * t**4 + 6 * t**5)) for t in tau]
    for t in [0] * 5 + up + [5000] * 20 + list(range(5000, 3000, -300)):
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    assert r.sdo_w(N, 0x6040, 0, cw, 2, ticks=5) == 0
    for word in ((0x06, 0x07, 0x0F) if cw != 0x07 else (0x0F,)):
        assert r.sdo_w(N, 0x6040, 0, word, 2, ticks=0) == 0
    for _ in range(200):
        r.sdo_w(N, 0x607A, 0, 0, 4, ticks=0); r.sync(1)
    assert not [d for _, d in r.emcys(N) if not d.startswith("0000")], r.emcys(N)
    assert r.x(n) < 1e-4 and r.seat_v_min[n] >= -SEAT_V_MAX, r.report()


@pytest.mark.parametrize("pause", [3, 10, 20, 40])
def test_csp_a_master_pausing_mid_descent_then_going_on_lands_softly(rig, pause):
    """CSP: 6 mm in 30 ms, held, a 0.3 m/s descent; at 3 mm the master sends nothing for
    `pause` periods, then goes on from where it was. Before (helper-39, real time: 0.16-0.21
    m/s, a 0.25 mm rebound; this rig 0.11-0.16 m/s): the reference held at the late
    set-point's extrapolation, and the rest of the descent was braked onto the seat at the
    proven deceleration alone, within a period of the loop."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    tau = [k / 30 for k in range(1, 31)]
    up = [round(6000 * (10 * t**3 - 15 * t**4 + 6 * t**5)) for t in tau]
    pts = [0] * 5 + up + [6000] * 20 + list(range(6000, 0, -300)) + [0] * 80
    for i, t in enumerate(pts):
        if i == 5 + 30 + 20 + 10:  # 3 mm
            r.tick(pause)
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    r.tick(100)
    assert not r.emcys(N), r.emcys(N)
    assert r.xmax[n] < 6e-3 + 5e-5 and r.x(n) < 1e-4, r.report()
    assert r.seat_v_min[n] >= -cascade.LANDING_SPEED_M_PER_S, r.report()  # after: <= 0.008


@pytest.mark.parametrize("lift,rise", [(7000, 20), (7500, 22), (8000, 22), (8000, 25),
                                       (9000, 25), (9000, 30), (9200, 28)])
def test_csp_minimum_jerk_openings_up_to_the_limit_are_not_refused(rig, lift, rise):
    """CSP: minimum-jerk openings of 7-9.2 mm over 20-30 ms (each slower than the jump gate's
    twice the standard speed), held, closed the same way. Before (helper-38: 7 of 191 at
    7.3-7.9 mm): the approach envelope, at the standard opening's mean deceleration (43 m/s²),
    judged them unstoppable before the limit: a following error mid-rise, the 9 mm one in 30 ms
    landing at 0.13 m/s along the fault's close."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    tau = [k / rise for k in range(1, rise + 1)]
    up = [round(lift * (10 * t**3 - 15 * t**4 + 6 * t**5)) for t in tau]
    for t in [0] * 5 + up + [lift] * 30 + up[::-1] + [0] * 60:
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    r.tick(30)
    assert not r.emcys(N), r.emcys(N)
    assert abs(r.xmax[n] - lift * 1e-6) < 5e-5 and r.xmax[n] < STOP_M, r.report()
    assert r.x(n) < 1e-4 and r.seat_v_min[n] >= -SEAT_V_MAX, r.report()


@pytest.mark.parametrize("k_switch", [8, 12])
def test_csp_leaving_mode_8_mid_rise_holds_the_valve_where_its_reference_is(rig, k_switch):
    """CSP: a minimum-jerk opening (5 mm, 20 ms), and after `k_switch` set-points (0.6 and
    0.36 m/s) the master writes 0x6060 = 1 (profile position) and sends nothing more. The
    valve is held where its reference is, as a halt holds it (the loop's own braking, no
    more). Before (helper-38): the set-points waiting for their slots and the last one's
    extrapolation ran on, 1.41 mm (k 8) and 0.86 mm (k 12) past where the valve was when
    the mode changed; after 0.57 and 0.23 mm."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    tau = [k / 20 for k in range(1, 21)]
    up = [round(5000 * (10 * t**3 - 15 * t**4 + 6 * t**5)) for t in tau]
    for t in ([0] * 5 + up)[:5 + k_switch]:
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    x_switch = r.x(n)
    assert r.sdo_w(N, 0x6060, 0, 1, 1, ticks=0) == 0
    r.reset_stats()
    r.tick(200)
    assert not r.emcys(N), r.emcys(N)
    assert r.xmax[n] - x_switch < 0.7e-3, (x_switch, r.report())  # half of before at most
    assert 1e-3 < r.x(n) <= r.xmax[n] and abs(r.v(n)) < 1e-3  # held open, at rest
    assert r.sdo_r(N, 0x6041, 0) & 0x6F == 0x27  # operation enabled, in its new mode


def test_pp_a_halt_the_period_after_the_set_point_stops_the_move_and_clearing_it_goes_on(rig):
    """Profile position: a new set-point (5 mm at 0.3 m/s), and the next period a halt
    (controlword bit 8). The valve stays on its seat; the halt cleared, the move goes on to
    its target (CiA 402). Before (the last notes: "a halt one period after a set-point is
    ignored"): the move had begun with its reference still on the seat, where a halt was
    taken as nothing to stop, and the valve opened to 5 mm under the halt."""
    r = rig; r.tick(30)
    assert r.sdo_w(N, 0x6060, 0, 1, 1) == 0
    assert r.sdo_w(N, 0x6081, 0, 3_000_000, 4) == 0  # 0.1 counts/s: 0.3 m/s
    assert r.sdo_w(N, 0x607A, 0, 5000, 4) == 0
    r.reset_stats()
    r.sdo_w(N, 0x6040, 0, 0x1F, 2, ticks=1)
    r.sdo_w(N, 0x6040, 0, 0x10F, 2, ticks=150)  # halt
    assert r.xmax[n] < 2e-4 and r.x(n) < 1e-4, r.report()  # it never left the seat region
    assert r.sdo_r(N, 0x6041, 0) & (1 << 10)  # halted, at rest: target reached (CiA 402)
    r.sdo_w(N, 0x6040, 0, 0x0F, 2, ticks=200)  # the halt cleared
    assert abs(r.x(n) - 5e-3) < 2e-5 and not r.emcys(N), (r.x(n), r.emcys(N))


def test_csp_a_creep_onto_the_position_limit_is_held_there_not_a_fault(rig):
    """CSP: a master creeping at 0.02 m/s (a landing's speed) up to exactly the position limit
    (0x607D max, 9200 counts: the stroke's), holding there and creeping back. Before
    (helper-38): a following error at the last set-point, the approach envelope allowing no
    speed at all at the limit itself."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    top = r.sdo_r(N, 0x607D, 2)
    assert top * 1e-6 == pytest.approx(r.ctrl.valves[n].consts.pos_limit)
    up = list(range(0, top, 20)) + [top]
    for t in [0] * 5 + up + [top] * 100 + up[::-1] + [0] * 60:
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    r.tick(60)
    assert not r.emcys(N), r.emcys(N)
    assert top * 1e-6 - 5e-5 < r.xmax[n] < top * 1e-6 + 5e-5 < STOP_M, r.report()
    assert r.x(n) < 1e-4 and r.seat_v_min[n] >= -SEAT_V_MAX, r.report()


@pytest.mark.parametrize("target", ["actual", "stale"])
def test_csp_re_enabled_after_a_disable_mid_rise_holds_the_valve_where_it_is(rig, target):
    """CSP: a 7.5 mm opening, operation disabled (controlword 0x07) mid-rise, the valve closed
    and held; re-enabled (0x06, 0x07, 0x0F) and SYNCs again, with the target the master
    writes = position actual (-8 counts: the valve pressed into its seat) or with the target
    it left before the disable (5.1 mm). Before (helper-38, 10 of 10 runs): -8 refused
    (0x06090032, below 0x607A's LowLimit 0), so the old 5.1 mm target was taken at the first
    SYNC: a jump from the seat, EMCY 0x8611, and again after every reset."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    tau = [k / 25 for k in range(1, 26)]
    pts = [0] * 5 + [round(7500 * (10 * t**3 - 15 * t**4 + 6 * t**5)) for t in tau]
    for t in pts[:20]:
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    assert r.x(n) > 4e-3 and not r.emcys(N)
    assert r.sdo_w(N, 0x6040, 0, 0x07, 2, ticks=0) == 0
    for _ in range(400):
        r.sync(1)
    assert r.x(n) < 1e-4 and r.seat_v_min[n] >= -SEAT_V_MAX, r.report()  # closed, held
    for cw in (0x06, 0x07, 0x0F):
        assert r.sdo_w(N, 0x6040, 0, cw, 2) == 0
    actual = r.sdo_r(N, 0x6064, 0)
    for _ in range(30):
        if target == "actual":
            assert r.sdo_w(N, 0x607A, 0, actual, 4, ticks=0) == 0
        r.sync(1)
    assert not r.emcys(N), r.emcys(N)
    assert r.sdo_r(N, 0x6041, 0) & 0x6F == 0x27 and r.x(n) < 1e-4  # operation enabled, seated
    for t in pts + [7500] * 20:  # and it opens again
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    assert abs(r.x(n) - 7.5e-3) < 1e-4 and not r.emcys(N), (r.x(n), r.emcys(N))


@pytest.mark.parametrize("burst", [2, 4, 5, 6])
def test_csp_bursts_after_a_late_master_follow_without_a_fault(rig, burst):
    """CSP: the master's min-jerk opening (5 mm in 20 ms, held, closed) sent `burst` periods
    late, then `burst` set-points with their SYNCs at once, all the way. Before (helper-38,
    real time): a burst of 5 was a following error before the valve moved in 5 of 6 runs,
    of 6 in 3 of 3: while the first set-point waited for its slot the valve was still
    seated, and each later one was judged a jump from the seat (0.8 m/s)."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    tau = [k / 20 for k in range(1, 21)]
    up = [round(5000 * (10 * t**3 - 15 * t**4 + 6 * t**5)) for t in tau]
    pts = [0] * 5 + up + [5000] * 40 + [5000 - x for x in up] + [0] * 60
    for i in range(0, len(pts), burst):
        r.tick(burst - 1)
        for x in pts[i:i + burst]:
            r.sdo_w(N, 0x607A, 0, x, 4, ticks=0); r.sync(0)
        r.tick(1)
    assert not [d for _, d in r.emcys(N) if not d.startswith("0000")], r.emcys(N)
    assert 4.95e-3 < r.xmax[n] < 5.02e-3 and r.seat_v_min[n] >= -SEAT_V_MAX, r.report()
    assert r.x(n) < 1e-4  # seated at the end


@pytest.mark.parametrize("pace", [0.8, 0.95, 1.1])
def test_csp_a_master_whose_clock_runs_fast_or_slow_opens_and_lands_without_a_fault(rig, pace):
    """CSP: four openings (5 mm in 20 ms, held, closed) from a master whose period is `pace`
    of the drive's (its clock 20 % or 5 % fast, 10 % slow). Before (helper-38, real time): a
    following error on the first or third opening at 5-20 % fast: after the landing was
    queued, the master's next set-point on the seat was judged a jump from a reference still
    periods behind."""
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    tau = [k / 20 for k in range(1, 21)]
    up = [round(5000 * (10 * t**3 - 15 * t**4 + 6 * t**5)) for t in tau]
    pts = ([0] * 5 + up + [5000] * 40 + [5000 - x for x in up] + [0] * 60) * 4
    t_master, k = 0.0, 0
    for x in pts:
        while k + 1 <= t_master:
            r.tick(1); k += 1
        r.sdo_w(N, 0x607A, 0, x, 4, ticks=0); r.sync(0)
        t_master += pace
    r.tick(30)
    assert not r.emcys(N), r.emcys(N)
    assert 4.95e-3 < r.xmax[n] < 5.02e-3 and r.seat_v_min[n] >= -SEAT_V_MAX, r.report()
    assert r.x(n) < 1e-4


def test_gains_written_by_a_master_are_judged_on_short_holds_too(rig):
    """Before: Pp (0x2382.1) = 80e6 taken, and a 9.2 mm opening at the 16 ms it raised the
    shortest rise to, with a 2 ms hold, landed at 0.077 m/s."""
    r = rig; r.tick(30)
    r.sdo_w(N, 0x2382, 1, 80_000_000, 4)
    r.tick(50)
    for lift in (0.005, 0.0092):
        for hold in (0.002, 0.02):
            r.reset_stats()
            r.trig(n, OPEN, lift, 0.016, hold, ticks=150)
            assert r.seat_v_min[n] >= -SEAT_V_MAX and r.xmax[n] < STOP_M, (lift, hold,
                                                                           r.report())


def _ramp(a, b, speed):
    n = max(1, -(-abs(b - a) // speed))
    return [round(a + (b - a) * k / n) for k in range(1, n + 1)]


@pytest.mark.xfail(strict=True, reason="not held (README, CSP): a triangle or square wave at the "
                   "seat, each set-point inside the gates, lands the valve hard; an acceleration "
                   "limit on the set-points would be the fix, not in")
@pytest.mark.parametrize("wave", ["tri-1300-650", "tri-1000-500", "tri-1300-325", "tri-300-100",
                                  "square-650-2"])
def test_csp_a_wave_at_the_seat_lands_softly(rig, wave):
    """CSP, helper-40's outside attack: 8 cycles of a triangle (seat <-> peak at a speed in
    counts a period) or a square wave (two periods a level), as a master would send them.
    Measured: in this rig 0.17-0.40 m/s landings and the lift 1.7-2.1 mm for 1.3 mm, no EMCY;
    in real time 0.37-1.13 m/s (triangles), 0.15-0.23 (squares)."""
    kind, a, b = wave.split("-")
    a, b = int(a), int(b)
    cycle = (_ramp(0, a, b) + _ramp(a, 0, b)) if kind == "tri" else [a] * b + [0] * b
    r = rig; r.tick(30); assert r.sdo_w(N, 0x6060, 0, 8, 1) == 0
    for t in [0] * 5 + cycle * 8 + [0] * 100:
        r.sdo_w(N, 0x607A, 0, t, 4, ticks=0); r.sync(1)
    r.tick(60)
    assert r.seat_v_min[n] >= -SEAT_V_MAX and r.xmax[n] < a * 1e-6 + 5e-4, r.report()
