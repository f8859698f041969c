"""The controller's CANopen device against canopen's own master (RemoteNode), one process,
a virtual bus: SDO aborts, NMT gating and resets, the heartbeat consumer's named fault, EMCY;
and the CiA 402 machine on its own."""

from __future__ import annotations

import time

import can
import canopen
import pytest
from canopen_rig import controller_with_devices, served_controller

from lvvactl.controller import cia402, faults, od_check
from lvvactl.controller.cia402 import State
from lvvactl.hil.scenario import load_scenario
from lvvactl.protocol import frames, nmt

NID = 0x12  # the exhaust valve's controller (exhaust-1khz: valve 2)


@pytest.fixture
def rig(request):
    """A controller node with its CANopen side on a virtual bus, served by a thread (its
    receive loop), and a canopen master on a second connection to that bus."""
    channel = f"co-{request.node.name}"
    with served_controller(channel) as (node, co):
        sniff = can.Bus(interface="virtual", channel=channel)
        net = canopen.Network(can.Bus(interface="virtual", channel=channel))
        net.connect()
        master = net.add_node(NID, str(od_check.shipped_eds()))
        yield node, co, master, net, sniff
        net.disconnect()
        sniff.shutdown()


def _abort(fn) -> int | None:  # noqa: ANN001
    try:
        fn()
    except canopen.SdoAbortedError as exc:
        return exc.code
    return None


def _frames(bus: can.BusABC, seconds: float) -> list[can.Message]:
    out, t_end = [], time.monotonic() + seconds
    while time.monotonic() < t_end:
        m = bus.recv(0.01)
        if m is not None:
            out.append(m)
    return out


def test_sdo_bad_writes_get_the_cia301_abort_and_change_nothing(rig):
    node, co, m, _, _ = rig
    before = m.sdo[0x607A].raw
    assert _abort(lambda: setattr(m.sdo[0x607A], "raw", 20000)) == 0x06090031  # HighLimit
    assert _abort(lambda: setattr(m.sdo[0x607A], "raw", -20000)) == 0x06090032  # LowLimit
    assert m.sdo[0x607A].raw == before
    # inside the EDS's range but past the exhaust gains' position limit (9.2 mm = 9200
    # counts): taken, and a move there goes to the software limit 0x607D (CiA 402 clips:
    # tests/test_canopen_conformance.py)
    m.sdo[0x607A].raw = 9300
    assert m.sdo[0x607A].raw == 9300
    assert _abort(lambda: m.sdo.download(0x6041, 0, b"\x00\x00")) == 0x06010002
    assert _abort(lambda: m.sdo.download(0x1018, 1, b"\x01\x00\x00\x00")) == 0x06010002
    assert _abort(lambda: m.sdo.upload(0x6099, 0)) == 0x06020000
    # the drive's current clamp (15 A): 0x2110 above it is refused, below it taken
    peak = m.sdo[0x2110].raw
    assert peak == 1500
    assert _abort(lambda: setattr(m.sdo[0x2110], "raw", 1600)) == 0x06090031
    m.sdo[0x2110].raw = 1200
    assert node.valves[2].consts.i_peak == pytest.approx(12.0)
    # the tracking window sets the firmware's following-error limit (counts x 1 um)
    m.sdo[0x2120].raw = 250
    assert node.valves[2].consts.follow_limit == pytest.approx(250e-6)


def test_the_cia402_walk_and_modes_by_sdo(rig):
    node, co, m, _, _ = rig
    assert m.sdo[0x6041].raw & 0x4F == 0x40  # switch-on disabled (--cia402-start disabled)
    for cw, sw in ((0x06, 0x21), (0x07, 0x23), (0x0F, 0x27)):
        m.sdo[0x6040].raw = cw
        assert m.sdo[0x6041].raw & 0x6F == sw
    m.sdo[0x6060].raw = 1
    assert m.sdo[0x6061].raw == 1  # the display follows at once
    assert not co.leg_enabled(2)  # profile position: LEG triggers are not taken
    m.sdo[0x6060].raw = -1
    assert co.leg_enabled(2)
    m.sdo[0x6040].raw = 0x02  # quick stop
    assert m.sdo[0x6041].raw & 0x6F == 0x07 and not co.leg_enabled(2)


def test_nmt_stop_gates_sdo_and_reset_node_boots_again_with_start_values(rig):
    node, co, m, net, sniff = rig
    m.sdo[0x2120].raw = 333
    net.send_message(0, bytes([0x77, NID]))  # an unknown command: counted, dropped
    net.send_message(0, bytes([0x01]))  # one byte: counted, dropped
    net.send_message(0, bytes([0x02, 0x13]))  # another node's stop: not ours
    time.sleep(0.05)
    assert co.nmt_ignored == 2 and co.nmt_state(co.devices[2]) is nmt.NmtState.OPERATIONAL
    m.nmt.state = "STOPPED"
    time.sleep(0.05)
    assert co.nmt_state(co.devices[2]) is nmt.NmtState.STOPPED
    m.sdo.RESPONSE_TIMEOUT = 0.1
    with pytest.raises(canopen.SdoCommunicationError):
        m.sdo[0x1000].raw  # noqa: B018  (CiA 301: no SDO in STOPPED)
    assert co.sdo_refused >= 1
    while sniff.recv(0) is not None:  # what came before
        pass
    m.nmt.send_command(0x81)  # reset node
    sniff_frames = _frames(sniff, 0.3)
    hb = [bytes(f.data) for f in sniff_frames if f.arbitration_id == 0x700 + NID]
    assert hb[0] == b"\x00" and b"\x7f" in hb  # boot-up, then pre-operational heartbeats
    assert b"\x05" not in hb  # after a reset it waits for a master's start
    m.sdo.RESPONSE_TIMEOUT = 0.3
    assert m.sdo[0x2120].raw == 2000  # the start value (exhaust-1khz.yaml: 2 mm), not 333
    assert node.valves[2].consts.follow_limit == pytest.approx(2e-3)


def test_a_heartbeat_write_changes_the_period(rig):
    _, _, m, _, sniff = rig
    m.sdo[0x1017].raw = 40
    _frames(sniff, 0.1)  # the change, and what came before
    got = [f for f in _frames(sniff, 1.0) if f.arbitration_id == 0x700 + NID]
    assert 20 <= len(got) <= 27  # 25 at 40 ms (the loop serves it each ms)


def test_a_silent_drive_is_the_named_fault_heartbeat_lost_with_its_emcy(rig):
    node, co, m, _, sniff = rig
    emcys = []
    m.emcy.add_callback(emcys.append)
    v = node.valves[2]
    v.tick = 0
    node._step(v, 0, True, 0)  # one tick on a feedback: the cascade runs (seated, no fault)
    assert v.flags == 0
    now = time.perf_counter()
    # heard, then 1.5 s quiet
    node.watch.on_heartbeat(frames.drive_id(2), nmt.NmtState.OPERATIONAL, now - 1.5)
    # the serving thread's watchdog sees it on its next round: waited for, not slept for (a
    # fixed 0.1 s missed it once on a loaded machine)
    deadline = time.monotonic() + 5.0
    while not v.flags & faults.HEARTBEAT_LOST and time.monotonic() < deadline:
        time.sleep(0.01)
    assert v.flags & faults.HEARTBEAT_LOST
    assert "heartbeat_lost" in faults.describe(v.flags)
    v.tick = 1
    node._step(v, 0, True, 1)  # the machine follows on the node's next tick
    time.sleep(0.1)
    assert co.devices[2].machine.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    assert [e.code for e in emcys] == [0x8130]
    assert m.sdo[0x1001].raw & 0x11 == 0x11  # generic and communication error bits


def test_cia402_machine_transitions() -> None:
    m = cia402.Machine()
    assert m.controlword(0x07) is State.SWITCH_ON_DISABLED  # switch on needs shutdown first
    assert m.controlword(0x06) is State.READY_TO_SWITCH_ON
    assert m.controlword(0x0F) is State.OPERATION_ENABLED  # 3 + 4 in one
    assert m.controlword(0x07) is State.SWITCHED_ON  # disable operation
    assert m.controlword(0x0F) is State.OPERATION_ENABLED
    assert m.controlword(0x02) is State.QUICK_STOP_ACTIVE
    assert m.controlword(0x0F) is State.OPERATION_ENABLED  # option code 6: back
    m.fault()
    assert m.controlword(0x80) is State.FAULT_REACTION_ACTIVE  # nothing taken in the reaction
    m.reaction_done()
    assert m.controlword(0x80) is State.FAULT  # bit 7 already high: no edge
    assert m.controlword(0x00) is State.FAULT
    assert m.controlword(0x80) is State.SWITCH_ON_DISABLED and m.resets == 1
    assert m.statusword() & 0x4F == 0x40 and m.statusword() & (1 << 9)


def test_lockstep_with_the_controllers_as_canopen_devices_equals_the_inprocess_loop(tmp_path
                                                                                  ) -> None:
    """The CANopen side off the per-tick path: with it, the lockstep trace is still the
    in-process loop's, sample for sample (the machine starts enabled, as the in-process loop
    runs from tick 0)."""
    import dataclasses

    import numpy as np

    from lvvactl.hil.assemble import run_scenario
    from lvvactl.hil.lockstep import run_over_bus

    sc = dataclasses.replace(load_scenario("leg-10hz"), duration_s=0.25)
    res = run_over_bus(sc, canopen=True, record=tmp_path / "bus.blf")
    ref = run_scenario(sc)
    assert all(np.array_equal(ref[k].data, res.traces[k].data) for k in ref)
    assert max(res.traces["exhaust"]["x"]) > 5e-3  # it did open
    assert res.frames_by_id.get(0x192, 0) >= 2  # the statusword TPDO: moving, target reached


def test_the_tuning_sheets_emulator_integers_downloaded_by_sdo_become_the_controllers_gains(rig):
    """`lvvactl tune`'s sheet names the emulated drive's object and integer for each loop gain
    (tuning/copley.py); a real master downloading them sets the gains the cascade runs on.
    The set is one the 1 kHz rig's loop takes in any order of writing (ζ >= 0.456 throughout):
    the 3 kHz-like set this test had (Vp 7.5, Vi 1200, Pp 150) damps the 1 kHz loop at ζ 0.23,
    which the firmware now refuses (stability.MIN_DAMPING: it lands the valve hard)."""
    from lvvactl.tuning.copley import copley_rows

    node, _, m, _, _ = rig
    si = {"vel_gain_A_s_per_m": 5.5, "vel_integrator_gain_A_per_m": 850.0,
          "pos_gain_1_per_s": 100.0, "vel_ff": 0.9, "acc_ff_A_s2_per_m": 0.0111}
    rows = [r for r in copley_rows(si) if r["emulator_object"]]
    assert {r["field"] for r in rows} == set(si)
    for r in rows:
        index, sub = (int(p, 16) if k == 0 else int(p)
                      for k, p in enumerate(r["emulator_object"].split(".")))
        m.sdo[index][sub].raw = r["emulator_value"]
    c = node.valves[2].consts
    got = {"vel_gain_A_s_per_m": c.vel_gain, "vel_integrator_gain_A_per_m": c.vel_int_gain,
           "pos_gain_1_per_s": c.pos_gain, "vel_ff": c.vel_ff, "acc_ff_A_s2_per_m": c.acc_ff}
    assert got == pytest.approx(si, rel=1e-4)  # one raw unit: 1/16384 of Vff is the coarsest


def test_a_ticks_command_goes_out_before_the_statusword_tpdos_it_changed(tmp_path):
    """The command is what the drive's next period waits for: the TPDOs a changed statusword
    sends (a fault here) follow it in the same tick, not before it (before, they held every
    trigger's, landing's and fault's answer back by 0.1-0.2 ms of sends)."""
    channel = "co-command-first"
    node, _, _ = controller_with_devices(channel, enabled=True)
    valve = next(iter(node.valves))
    with can.Bus(interface="virtual", channel=channel) as sniff:
        for seq in range(5):
            node.handle(frames.encode_feedback(valve, seq, 0, 0.0))
            time.sleep(0.001)
        _frames(sniff, 0.05)  # what the start sent
        node.handle(frames.encode_feedback(valve, 5, 0, 0.0,
                                           frames.DriveStatus.TIMEOUT_DISABLED))
        got = [m.arbitration_id for m in _frames(sniff, 0.05)]
    node.bus.shutdown()
    command = frames.frame_id(frames.FrameKind.COMMAND, valve)
    tpdos = [i for i in got if i != command and 0x180 <= i - NID < 0x580
             and (i - NID) % 0x100 == 0x80]
    assert node.valves[valve].faults == 1  # the drive's fault latched: the statusword moved
    assert tpdos and command in got, [hex(i) for i in got]
    assert got.index(command) < got.index(tpdos[0]), [hex(i) for i in got]
