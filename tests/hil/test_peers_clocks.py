"""Peers and clocks against a stranger on the bus (issue 18 items 4, 5, 6, 11).

- every peer's heartbeat state is kept: a controller an NMT master stopped never keeps a
  node from seeing the plant's end (PeerWatch kept only the first STOPPED: the node hung);
- a plant's STOPPED ends a node only once nothing has come from the plant after it: a forged
  one (the plant's feedback goes on) is counted `refuted` and the node runs on; the plant
  answers a forgery of its own heartbeat with its true state;
- silence is judged only over time the node has heard (a node back from its own stall reads
  its backlog first: 8 of 75 lockstep runs under load ended at tick 0 on a peer whose
  heartbeats sat in the socket);
- the sequencer's clock, the plant's feedback: a replayed burst never re-anchors it, a second
  frame for a tick is a conflict; a trigger its backlog made late is skipped, not sent;
- NMT STOPPED on the controller: no PDO taken, the valve closed along the fault's profile and
  held seated; NMT start and the next trigger bring the LEG back.
Each through a real python-can bus (virtual), the nodes in this process."""

from __future__ import annotations

import threading
import time
import uuid
from contextlib import ExitStack

import can
import numpy as np
import pytest
from bus_rig import Rig

from lvvactl.controller import cascade, faults
from lvvactl.controller.node import ControllerNode
from lvvactl.hil import assemble, cpu_pressure, node_loops
from lvvactl.hil.bus import open_bus
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.sequencer import SequencerNode, Trigger
from lvvactl.protocol import frames, nmt
from lvvactl.protocol.counters import FrameCounters
from lvvactl.protocol.fastcodec import layout
from lvvactl.protocol.receive import Receiver

FK = frames.FrameKind
ST = frames.NmtState
PLANT, CTRL, SEQ = 0x82, 0x12, 0x20  # the plant's drive 2: enums.drive_id


@pytest.fixture(scope="module")
def one_valve():
    return assemble.setups_for(load_scenario("exhaust-1khz"))  # drive 2, 1 kHz


@pytest.fixture
def channel():
    return f"virtual:peers-{uuid.uuid4().hex[:8]}"


def _fb(tick: int, counts: int = 0) -> can.Message:
    return layout(FK.FEEDBACK, 2).pack(tick % 65536, counts, 0.0, 1, 0, 0, 0, 0)


# --- PeerWatch ---------------------------------------------------------------------------

def _watch() -> nmt.PeerWatch:
    w = nmt.PeerWatch({PLANT: "plant (drive 2)", CTRL: "controller of valve 2", SEQ: "sequencer"})
    w.ends = frozenset({PLANT})
    return w


def test_a_stopped_controller_never_hides_the_plants_end():
    """Issue 18: PeerWatch kept only the first STOPPED; a controller an NMT master had
    stopped was that one, the plant's own STOPPED went unseen and the sequencer hung."""
    w = _watch()
    w.on_heartbeat(CTRL, ST.STOPPED, now=0.0)
    w.on_heartbeat(PLANT, ST.OPERATIONAL, now=0.0)
    assert w.ended({PLANT}, now=5.0) is None  # a controller's STOPPED ends nothing
    w.on_heartbeat(PLANT, ST.STOPPED, now=1.0)
    assert w.states == {CTRL: ST.STOPPED, PLANT: ST.STOPPED}
    assert w.ended({PLANT}, now=1.0 + 0.5 * nmt.STOP_CONFIRM_S) is None  # not yet: it may
    assert w.ended({PLANT}, now=1.001 + nmt.STOP_CONFIRM_S) == PLANT  # be forged
    w.on_heartbeat(CTRL, ST.OPERATIONAL, now=2.0)  # NMT start: the controller is back
    assert CTRL not in w.stopped_at and w.withdrawn == 1


def test_a_plants_stopped_its_own_frames_follow_is_withdrawn():
    w = _watch()
    w.on_heartbeat(PLANT, ST.STOPPED, now=0.0)
    assert w.stopping({PLANT})
    assert w.alive(PLANT)  # its feedback after it: a forgery (True: a plant's)
    assert not w.stopping({PLANT}) and w.ended({PLANT}, now=10.0) is None
    w.on_heartbeat(CTRL, ST.STOPPED, now=0.0)
    assert not w.alive(CTRL)  # withdrawn too, but a controller's is no forgery
    c = FrameCounters()
    own = type("Own", (), {"ids": frozenset(), "foreign": lambda self, m: False})()
    w.on_heartbeat(PLANT, ST.STOPPED, now=0.0)
    assert nmt.take(nmt.heartbeat(PLANT, ST.OPERATIONAL), c, own, w) == "peer"
    assert c.refuted == 1 and not w.stopping({PLANT})


def test_a_stopped_after_the_plant_fell_silent_is_not_its_end():
    """Outside attack: the plant killed, its STOPPED forged 1 s later: controller and
    sequencer took it for the run's end and exited 0. A plant says STOPPED while it runs; on
    its id after STOP_AFTER_SILENCE_S of silence it is a conflict, and the silence goes on."""
    w = _watch()
    w.on_heartbeat(PLANT, ST.OPERATIONAL, now=0.0)
    assert not w.stops_after_silence(PLANT, ST.STOPPED, now=0.1)  # its own, at its end
    late = nmt.STOP_AFTER_SILENCE_S + 0.05
    assert w.stops_after_silence(PLANT, ST.STOPPED, now=late)
    assert not w.stops_after_silence(CTRL, ST.STOPPED, now=late)  # only a plant's ends a run
    assert not w.stops_after_silence(PLANT, ST.OPERATIONAL, now=late)
    c = FrameCounters()
    own = type("Own", (), {"ids": frozenset(), "foreign": lambda self, m: False})()
    w.on_heartbeat(PLANT, ST.OPERATIONAL, now=time.perf_counter() - 1.0)
    assert nmt.take(nmt.heartbeat(PLANT, ST.STOPPED), c, own, w) == "rejected"
    assert c.conflict == 1 and not w.stopping({PLANT})
    assert w.silent(now=time.perf_counter() + 1.0)[0] == PLANT  # still silent: named


def test_silence_counts_only_up_to_what_the_node_has_heard():
    """A node held 1.3 s (its start-up work, a collection, the machine) has its peers'
    heartbeats of that time waiting unread: no peer is silent for it until it has read."""
    w = _watch()
    w.timeout_s = 1.0
    heard = [10.0]
    w.heard = lambda: heard[0]
    w.on_heartbeat(CTRL, ST.OPERATIONAL, now=9.9)
    assert w.silent(now=11.3) is None  # heard only up to 10.0
    heard[0] = 11.3  # read: nothing from the controller after 9.9
    node, quiet = w.silent(now=11.3)
    assert node == CTRL and quiet == pytest.approx(1.4)


def test_the_receiver_knows_how_far_it_has_heard(channel):
    with open_bus(channel) as a, open_bus(channel) as b:
        rx = Receiver(a, FrameCounters())
        t_before = time.perf_counter()
        b.send(_fb(0))
        t_sent = time.perf_counter()
        time.sleep(0.3)  # the node is held; the frame waits
        assert rx.heard < t_sent
        assert rx.recv(0) is not None
        # the frame read arrived before the hold (the stamps' two clocks: a ms of slack)
        assert t_before - 1e-3 < rx.heard < t_sent + 1e-3
        assert rx.recv(0) is None
        assert rx.heard >= t_sent + 0.3  # nothing waits: heard up to now


def test_a_watcher_back_from_its_own_stall_reads_before_it_calls_a_peer_silent(one_valve,
                                                                              channel):
    """Issue 18 item 11: under load 8 of 75 lockstep runs ended at tick 0 with 'controller
    0x12 silent 1.0-1.5 s': the plant's first look at its peers came right after its own
    start-up work, before it had read their heartbeats. A peer that really goes silent is
    still named, once the node has read."""
    with open_bus(channel) as pbus, open_bus(channel) as cbus:
        seq = SequencerNode(pbus, lambda: iter(()), 0.001, 2, lockstep=True, nodes=(2,))
        seq.watch = assemble.peer_watch(one_valve, 1.0)
        node_loops.hear(seq, None)
        beat = threading.Event()

        def controller() -> None:
            while not beat.is_set():
                cbus.send(nmt.heartbeat(CTRL, ST.OPERATIONAL))
                time.sleep(nmt.HEARTBEAT_PERIOD_S)

        th = threading.Thread(target=controller, daemon=True)
        th.start()
        try:
            seq.poll()
            time.sleep(1.3)  # held, reading nothing
            node_loops._check_peers(seq.watch, time.perf_counter())  # no PeerSilent
            seq.poll()
            node_loops._check_peers(seq.watch, time.perf_counter())
        finally:
            beat.set()
            th.join()
        # named within the timeout once the machine is calm; a full run queue stretches it
        # (hil/cpu_pressure.py), at most STRETCH_MAX times
        t_end = time.perf_counter() + 1.0 * cpu_pressure.STRETCH_MAX + 1.0
        with pytest.raises(node_loops.PeerSilent, match="controller of valve 2 0x12 silent"):
            while time.perf_counter() < t_end:
                seq.poll()
                node_loops._check_peers(seq.watch, time.perf_counter())
                time.sleep(0.02)


# --- the plant's STOPPED, forged and genuine, at a running controller ---------------------

def _forged_then_real_stopped(one_valve, channel):
    """A real-time controller served by its loop; the test plays the plant (feedback each
    ms, heartbeats) with a forger's STOPPED in the middle, then the plant's own end. Returns
    the run, the controller, when the real STOPPED went out and the sender's worst gap."""
    with ExitStack() as stack:
        cbus, pbus, stranger = (stack.enter_context(open_bus(channel)) for _ in range(3))
        ctrl = assemble.controller_node(cbus, one_valve, lockstep=False, own_process=True)
        ctrl.watch = assemble.peer_watch(one_valve, 1.0)
        node_loops.hear(ctrl, None, {PLANT})
        producer = nmt.Producer(ctrl.send, [CTRL])
        stop = node_loops.Stop()
        run = node_loops.NodeRun()
        th = threading.Thread(target=node_loops._serve, args=(
            ctrl, run, stop, producer, {PLANT}, 0.0005, False, ctrl.watchdog), daemon=True)
        th.start()
        gap, last = 0.0, time.perf_counter()
        try:
            for k in range(600):  # the plant, 0.6 s at 1 kHz; a forger in the middle
                pbus.send(_fb(k))
                now = time.perf_counter()
                gap, last = max(gap, now - last), now
                if k % 100 == 0:
                    pbus.send(nmt.heartbeat(PLANT, ST.OPERATIONAL))
                if k in (200, 201, 202, 400):
                    stranger.send(nmt.heartbeat(PLANT, ST.STOPPED))
                time.sleep(0.001)
            alive = th.is_alive()  # not ended by the forgery
            t_real = time.perf_counter()
            pbus.send(nmt.heartbeat(PLANT, ST.STOPPED))  # the real end: nothing after it
            th.join(5.0)
        finally:
            stop.requested = True
            th.join(5.0)
    return run, ctrl, alive, t_real, gap


def test_a_forged_stopped_does_not_end_the_controller_the_plants_real_one_does(one_valve,
                                                                             channel):
    """Issue 18: a forged STOPPED on the drive's id (0x782) stopped controller and sequencer
    with exit 0 while the plant ran on (the valve to 9.91 mm). Its feedback after it shows
    it forged: counted, the controller runs on; the plant's real end (STOPPED, then
    nothing) ends it. What cannot be told apart: a forged STOPPED while the plant sends
    nothing for STOP_CONFIRM_S; so a run in which this test's own sender was held that long
    (the machine) is measured again, up to three times."""
    for _ in range(3):
        run, ctrl, alive, t_real, gap = _forged_then_real_stopped(one_valve, channel)
        if gap < 0.5 * nmt.STOP_CONFIRM_S:
            break
    else:
        pytest.fail(f"the test's sender was held {gap:.3f} s in each of three runs")
    assert alive, run.as_dict()
    assert run.error is None and run.stopped_by == "plant (drive 2) 0x82", run.as_dict()
    assert ctrl.counters.refuted >= 2  # each forged STOPPED its next feedback withdrew
    v = ctrl.valves[2]  # the plant's real end latches no fault: no feedback is due after it
    assert all(t < t_real for t in v.fault_at), (v.fault_at, t_real)


def test_the_plant_answers_a_forgery_of_its_heartbeat_with_its_true_state(one_valve, channel):
    """Where the interface hands a node its own frames (udp_multicast; here the virtual bus
    told to), the plant sees someone else on its heartbeat id: it says its true state at
    once, so the peers do not take the forged STOPPED for its end (in lockstep the plant
    then ends, naming the id, and they end on its silence, exit 1, not 0)."""
    with ExitStack() as stack:
        pbus = stack.enter_context(can.Bus(interface="virtual", channel=channel.split(":")[1],
                                           receive_own_messages=True))
        sniff, stranger = (stack.enter_context(open_bus(channel)) for _ in range(2))
        plant = assemble.plant_node(pbus, one_valve, 100, lockstep=False)
        plant.watch = assemble.peer_watch(one_valve, 1.0)
        producer = nmt.Producer(plant.send, map(frames.drive_id, plant.drives))
        node_loops.hear(plant, producer)
        producer.boot()
        producer.operational()
        plant.poll()
        stranger.send(nmt.heartbeat(PLANT, ST.STOPPED))
        time.sleep(0.01)
        plant.poll()
        got = [bytes(m.data) for m in iter(lambda: sniff.recv(0), None)
               if m.arbitration_id == 0x782]
    assert got[-2:] == [b"\x04", b"\x05"]  # the forgery, then the plant: OPERATIONAL
    assert plant.counters.wrong_sender == 1


# --- the sequencer's clock ---------------------------------------------------------------

def _clock(k: int, counts: int = 0) -> can.Message:
    return layout(FK.FEEDBACK, 2).pack(k % 65536, counts, 0.0, 1, 0, 0, 0, 0)


def test_a_replayed_burst_never_re_anchors_the_sequencers_clock(channel):
    with open_bus(channel) as a, open_bus(channel) as b:
        seq = SequencerNode(a, lambda: iter(()), 0.001, 2, lockstep=False, nodes=(2,))
        for k in range(200):
            b.send(_clock(k, k))
            seq.poll()
            time.sleep(0.001)  # the plant's pace
        for k in range(50, 150):  # a recording's 100 frames, at once
            b.send(_clock(k, k))
        seq.poll()
        assert seq.tick == 199 and seq.counters.stale == 100
        b.send(_clock(200, 200))
        seq.poll()
        assert seq.tick == 200 and seq.counters.lost == 0
        b.send(_clock(201, 7))  # a spoof of the next tick, then the plant's own
        b.send(_clock(201, 201))
        seq.poll()
        assert seq.tick == 201 and seq.counters.conflict == 1
        b.send(_clock(900, 0))  # 699 ticks on, a millisecond later: not the plant's
        seq.poll()
        assert seq.tick == 201 and seq.counters.conflict == 2


def test_a_sequencer_back_from_a_stall_skips_the_triggers_it_would_send_late(channel):
    """Issue 18 item 6: a burst after a 2 s sequencer stop held a valve open 170 ms out of
    phase (its backlog of clock frames made it send every trigger due meanwhile). The clock
    frames say how long ago they arrived: what would land late is skipped and counted."""
    trig = [Trigger(t, 2, frames.TriggerAction.OPEN, 0.005, 0.016, 0.02, c)
            for c, t in enumerate(range(10, 2000, 100))]
    with open_bus(channel) as a, open_bus(channel) as b:
        seq = SequencerNode(a, lambda: iter(trig), 0.001, 2, lockstep=False, nodes=(2,))
        for k in range(50):
            b.send(_clock(k))
            seq.poll()
            time.sleep(0.001)
        assert seq.sent == 1  # tick 10's, on time
        for k in range(50, 650):  # 0.6 s of clock while the sequencer is held
            b.send(_clock(k))
        time.sleep(0.6)
        seq.poll()  # the backlog: each frame 0.6 s old when read
        sent = [frames.decode(m) for m in iter(lambda: b.recv(0), None)
                if m.arbitration_id == frames.frame_id(FK.TRIGGER, 2)]
    assert seq.late_skipped >= 5  # ticks 110 .. 510: past by the time they would go out
    assert [d.signals["seq"] for d in sent] == [10]  # none sent late


# --- NMT STOPPED at the controller --------------------------------------------------------

def test_nmt_stop_closes_the_valve_gently_and_holds_it_nmt_start_brings_the_leg_back(
        leg, tmp_path):
    """Issue 18 item 4: an NMT stop left the LEG running (CiA 301 stops PDOs in STOPPED).
    Now: the valve open at its lift is closed along the fault's slow profile and held
    seated; triggers while stopped are counted and dropped; NMT start, then the next
    trigger, opens it again."""
    with ExitStack() as stack:
        rig = Rig(stack, leg, f"virtual:nmt-{uuid.uuid4().hex[:8]}", tmp_path / "n.log",
                  canopen=True)
        rig.tick(10)
        rig.open(hold_s=0.3)  # held open far beyond the close watched below
        rig.tick(60)  # 20 ms: past the 16 ms rise, holding
        d = rig.plant.drives[2]
        v = rig.ctrl.valves[2]
        x_open = d.state[0][0]
        assert x_open > 3e-3
        rig.nmt(0x02)  # stop, all nodes
        x = []
        for _ in range(int(1.5 * v.consts.fault_close_time / v.consts.dt)):
            rig.tick()
            x.append(d.state[0][0])
        x = np.array(x)
        # along the slow profile: not dropped (half-way down no sooner than a third of it)
        half = np.argmax(x < 0.5 * x_open) * v.consts.dt
        assert half > v.consts.fault_close_time / 3, half
        assert x[-1] <= v.consts.seat_band and v.mode == cascade.SEATED
        ignored = rig.ctrl.counters.ignored
        rig.open()
        rig.tick(60)
        assert d.state[0][0] <= v.consts.seat_band  # held seated: the trigger not taken
        assert rig.ctrl.co.pdos_ignored >= 2 and rig.ctrl.counters.ignored >= ignored + 2
        rig.nmt(0x01)  # the way back: NMT start, then the next trigger
        rig.open()
        rig.tick(60)
        assert d.state[0][0] > 3e-3
        rig.check("after NMT start")


# --- spoofed feedback one tick ahead ------------------------------------------------------

def test_a_frame_before_the_senders_deadline_is_not_its():
    """The plant publishes tick k at t0 + k·period and never before: a spoof of the next
    tick, sent as soon as this one was seen, arrives before that deadline (issue 18: such a
    spoof won the race 560 times in 735 in real time, only `repeated` counted)."""
    from lvvactl.protocol.sequence import SeqVerdict, TickTracker

    t = TickTracker(period_s=0.001, cadence=True)
    rng = np.random.default_rng(18)
    # the first frames all late: the estimate of t0 is too late, and nothing is judged yet
    for k in range(20):
        assert t.classify(k, (k * 1e-3 + 0.0008,), k * 1e-3 + 0.0008).fresh
    for k in range(20, 200):  # on its deadlines, 20-80 µs to arrive, one 0.9 ms late
        late = 0.0009 if k == 150 else rng.uniform(20e-6, 80e-6)
        assert t.classify(k, (k * 1e-3 + late,), k * 1e-3 + late).fresh
    assert t.early == 0  # the plant's own, on time after a late spell: never early
    assert t.classify(200, (0.1991,), 0.1991).verdict is SeqVerdict.EARLY  # 0.9 ms early
    assert t.classify(200, (0.20003,), 0.20003).verdict is SeqVerdict.OK  # the plant's own
    assert t.early == 1 and t.last == 200


def _spoofed_run(one_valve, channel) -> tuple[int, int, ControllerNode]:
    """This test plays the plant (feedback on its 1 ms deadlines) and a spoofer answering
    each feedback at once with the next tick's, the valve said seated. Returns how many
    spoofs were sent before the plant's deadline for their tick as its frames so far showed
    it (0.4 ms: the tracker judges a quarter period, 0.25 ms, on the stamps, which this
    test reads a little later), how many of those were stepped on, the node."""
    with open_bus(channel) as cbus, open_bus(channel) as pbus, open_bus(channel) as spoofer:
        ctrl = assemble.controller_node(cbus, one_valve, lockstep=False, own_process=True)
        v = ctrl.valves[2]
        v.feedback_seq.cadence = True  # as run_controller does on a stamped interface
        ctrl.warm_up()  # the compiled code loaded before the clock starts, as in its loop
        t0 = time.perf_counter() + 0.02
        shown = float("inf")  # the plant's lateness its frames have shown at best
        judged = taken = 0
        for k in range(250):
            node_loops.wait_until(t0 + k * 1e-3)
            pbus.send(_fb(k, counts=3000))  # the valve at 3 mm
            shown = min(shown, time.perf_counter() - t0 - k * 1e-3)
            early = False
            if k >= 180:  # past the frames the estimate needs (TickTracker.cadence_min)
                spoofer.send(_fb(k + 1, counts=0))  # as soon as the plant's is on the bus
                early = time.perf_counter() < t0 + shown + (k + 1) * 1e-3 - 0.4e-3
            before = v.feedback_seq.ok
            ctrl.poll()
            judged += early
            taken += early and v.feedback_seq.ok > before + 1  # the plant's own, and it
    return judged, taken, ctrl


def test_a_spoof_one_tick_ahead_never_wins_at_a_real_time_controller(one_valve, channel):
    """A spoof that arrives before the plant's deadline for its tick is never stepped on:
    counted, and the valve faulted (closed). One that comes after the deadline and before
    the plant's own frame (a plant late, this test's when the machine holds it) still
    wins, and its conflict with the plant's frame is counted then. Measured again (up to
    three runs) when the machine held this test so that fewer than 20 spoofs were early."""
    for _ in range(3):
        judged, taken, ctrl = _spoofed_run(one_valve, channel)
        if judged >= 20:
            break
    else:
        pytest.fail(f"only {judged} of 70 spoofs came before the deadline in three runs")
    assert taken == 0, (taken, judged)
    v = ctrl.valves[2]
    assert ctrl.counters.conflict >= judged and v.flags & faults.FEEDBACK_LOST


@pytest.mark.parametrize("realtime", [True, False])
def test_a_controller_that_never_hears_its_plant_ends_naming_it(one_valve, channel, realtime):
    """Outside fault injector: a controller restarted after its plant had ended, or started on
    a bus with none, was still running 45 s and 100 s later (its --rejoin-wait counts only a
    plant once heard). Now no plant heard within --wait ends it with one line naming it."""
    with open_bus(channel) as cbus:
        ctrl = assemble.controller_node(cbus, one_valve, lockstep=not realtime,
                                        own_process=True)
        ctrl.watch = assemble.peer_watch(one_valve, 1.0)
        producer = nmt.Producer(ctrl.send, [CTRL])
        t0 = time.perf_counter()
        run = node_loops.run_controller(ctrl, node_loops.Stop(), producer, [PLANT], wait_s=0.6)
        waited = time.perf_counter() - t0
    assert isinstance(run.error, node_loops.PeerSilent), run.as_dict()
    assert "never heard" in str(run.error) and "0x82" in str(run.error)
    assert 0.6 <= waited < 0.6 + 2 * node_loops.WATCH_EVERY_S + 1.0


def test_the_controller_boots_once_it_can_serve(one_valve, channel):
    """The boot-up (and so a master's identity read) comes after the compiled paths' warm-up,
    not before it: a cold warm-up held the node 1.4 s after its boot-up, unanswering
    (conformance tester, issue 21)."""
    from lvvactl.controller import device

    order = []
    with open_bus(channel) as cbus:
        ctrl = assemble.controller_node(cbus, one_valve, lockstep=False, own_process=True)
        ctrl.watch = assemble.peer_watch(one_valve, 1.0)
        producer = device.attach(ctrl).producer()
        warm, boot = ctrl.warm_up, producer.boot
        ctrl.warm_up = lambda: (order.append("warm_up"), warm())[1]
        producer.boot = lambda: (order.append("boot"), boot())[1]
        run = node_loops.run_controller(ctrl, node_loops.Stop(), producer, [PLANT], wait_s=0.3)
    assert isinstance(run.error, node_loops.PeerSilent)
    assert order == ["warm_up", "boot"], order
