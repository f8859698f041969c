"""The drive's own safety (hil/drive_guard.py): a controller that freezes, dies or restarts at
any phase of the cycle, or a plant that stalls, never lets the valve past its lift nor slam
its seat, and the LEG comes back.

Issue 18 measured, with the old drive (the last command held for 10 ms, then zero current):
9.6-9.9 mm against a 6.24 mm lift (the open stop at 9.5) for a controller frozen or killed
mid-rise, 0.26-0.30 m/s on the seat; a frozen close carried the valve to the stop too (its
braking current held). The bounds here are the issue's: the largest lift at most the
commanded one + 0.5 mm, the seating velocity within the bound the tuner holds every design
to (`tuning.constraints.Constraints`, 0.05 m/s; a normal close lands at 0.01-0.02 m/s).

The nodes run in real-time mode over real virtual `can.Bus` connections, time driven by the
test (deterministic); tests/hil/test_processes.py does it with real processes and signals.
"""

from __future__ import annotations

import dataclasses
import itertools
import uuid
from dataclasses import dataclass

import numpy as np
import pytest

from lvvactl.controller import cascade, faults
from lvvactl.hil import assemble
from lvvactl.hil.bus import open_bus
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.sequencer import triggers_from_scenario
from lvvactl.plant import model
from lvvactl.tuning.constraints import Constraints

LIFT_MARGIN_M = 0.5e-3  # the bound above the commanded lift
SEAT_V_MAX = Constraints().max_seating_velocity_m_per_s


@dataclass
class Outcome:
    lift_max_m: dict[str, float]
    seat_v_max: dict[str, float]  # the fastest seating after the freeze began, m/s
    seated_at_end: dict[str, bool]
    peaks: dict[str, list[float]]  # the largest lift of each cycle
    guards: dict[str, dict]
    controller: dict[int, tuple[int, int]]  # valve -> (faults, resets)
    lift_m: dict[str, np.ndarray]  # each tick's, after it


def run_rig(scenario: str, seconds: float, absent: range = range(0), restart_at: int | None = None,
            plant_stall: tuple[int, float] | None = None,
            latch_at: tuple[int, int] | None = None) -> Outcome:
    """The scenario's LEG in real-time mode, the sequencer playing its cycle without end; the
    controller does not run during the ticks in `absent` (frozen, or killed if the range runs
    to the end); `restart_at`: a fresh controller takes over from that tick (a restarted
    process); `plant_stall` (tick, seconds): the plant's process is held that long then;
    `latch_at` (tick, fault flag): the controller latches that fault on every valve then."""
    sc = load_scenario(scenario)
    setups = assemble.setups_for(sc)
    dt = setups[0].timebase.control_dt_s
    n = setups[0].timebase.ticks(seconds)
    channel = f"virtual:guard-{uuid.uuid4().hex[:8]}"
    pbus, cbus, cbus2 = (open_bus(channel) for _ in range(3))
    try:
        plant = assemble.plant_node(pbus, setups, n, 0, lockstep=False)
        seq = assemble.sequencer_node(pbus, sc, setups, lockstep=False, clock=lambda: plant.tick)
        seq._make = lambda: triggers_from_scenario(sc, dt, 0)  # the cycle again and again
        seq._source = iter(seq._make())
        seq._next = next(seq._source)
        plant.forward.update(dict.fromkeys(seq._status, seq.handle))
        wall = [100.0]
        ctrl = assemble.controller_node(cbus, setups, lockstep=False)
        ctrl.clock = lambda: wall[0]
        seq.start()
        ctrl.poll()
        x = np.zeros((n, len(plant.drives)))
        seat_v = {name: 0.0 for name in (s.valve.name for s in setups)}
        first_absent = min(absent.start if len(absent) else n,
                           latch_at[0] if latch_at is not None else n)
        for k in range(n):
            if k == restart_at:
                while cbus2.recv(0) is not None:  # a new process sees only what comes now
                    pass
                ctrl = assemble.controller_node(cbus2, setups, lockstep=False)
                ctrl.clock = lambda: wall[0]
            if plant_stall is not None and k == plant_stall[0]:
                wall[0] += plant_stall[1]
                ctrl.watchdog(wall[0])
                plant.stalled(plant_stall[1])
            if latch_at is not None and k == latch_at[0]:
                for v in ctrl.valves.values():
                    ctrl.latch(v, latch_at[1])
            plant.publish()
            seq.poll()
            if k not in absent:
                ctrl.poll()
                ctrl.watchdog(wall[0])
            plant.poll()
            seatings = [d.state[2][model.SEATINGS] for d in plant.drives.values()]
            plant.advance()
            wall[0] += dt
            for j, d in enumerate(plant.drives.values()):
                x[k, j] = d.state[0][model.X]
                if d.state[2][model.SEATINGS] > seatings[j] and k >= first_absent:
                    name = d.setup.valve.name
                    seat_v[name] = max(seat_v[name], abs(d.state[0][model.SEAT_V]))
        period = setups[0].timebase.ticks(sc.sequence.period_s)
        names = [d.setup.valve.name for d in plant.drives.values()]
        return Outcome(
            {nm: float(x[:, j].max()) for j, nm in enumerate(names)}, seat_v,
            {nm: bool(np.all(x[-10:, j] <= d.setup.ctrl_consts.seat_band))
             for j, (nm, d) in enumerate(zip(names, plant.drives.values(), strict=True))},
            {nm: [float(x[i:i + period, j].max()) for i in range(0, n, period)]
             for j, nm in enumerate(names)},
            {d.setup.valve.name: d.guard.report() for d in plant.drives.values()},
            {v.node: (v.faults, v.resets) for v in ctrl.valves.values()},
            {nm: x[:, j] for j, nm in enumerate(names)})
    finally:
        for b in (pbus, cbus, cbus2):
            b.shutdown()


def _lifts(scenario: str) -> dict[str, float]:
    sc = load_scenario(scenario)
    return {ev.valve: ev.lift_m for ev in sc.sequence.events if ev.action == "open"}


@pytest.mark.parametrize(("scenario", "every"), [("exhaust-1khz", 1), ("leg-10hz", 3)])
def test_a_controller_dead_at_any_phase_leaves_the_valve_within_its_lift_and_lands_it_softly(
        scenario, every):
    """Killed at every control tick (1 kHz) or every millisecond (3 kHz) of a whole cycle:
    crack, rise, hold, close, on the seat. The drive brings the valve home itself."""
    sc = load_scenario(scenario)
    setups = assemble.setups_for(sc)
    period = setups[0].timebase.ticks(sc.sequence.period_s)
    n = period + setups[0].timebase.ticks(0.06)  # the last kill's safe close lands too
    lifts = _lifts(scenario)
    seat = {s.valve.name: s.ctrl_consts.seat_band for s in setups}
    worst = {name: (0.0, 0.0) for name in lifts}
    took_over = 0
    for k in range(0, period, every):
        out = run_rig(scenario, n * setups[0].timebase.control_dt_s, absent=range(k, n))
        for name, lift in lifts.items():
            assert out.lift_max_m[name] <= lift + LIFT_MARGIN_M, (k, name, out.lift_max_m)
            assert out.seat_v_max[name] <= SEAT_V_MAX, (k, name, out.seat_v_max)
            assert out.seated_at_end[name], (k, name)
            worst[name] = (max(worst[name][0], out.lift_max_m[name] - lift),
                           max(worst[name][1], out.seat_v_max[name]))
            # the drive took over whenever the valve was off its seat when the loop died
            if out.lift_m[name][max(k - 1, 0)] > seat[name]:
                assert out.guards[name]["trips"] >= 1, (k, name)
                took_over += 1
    assert took_over >= period // (3 * every)  # the valve is off its seat for a third or more
    print(scenario, {k: (f"{1e3 * a:+.3f} mm", f"{v:.3f} m/s") for k, (a, v) in worst.items()})



# One late answer is the commonest real-time miss. On a noisy machine a real-time run (the
# controller restarted, 29 trips in 10 s) landed at 0.27 m/s from a single missing command 1.9
# mm above the seat in the exhaust's close (0.89 m/s): the drive stood in with the last command
# because braking at its own 15 A could still stop the valve, the loop answered again a period
# later and braked at its own, far lower, deceleration. This scan measured 0.12 and 0.27 m/s
# (ticks 59 and 60 of the 1 kHz cycle) before the approach rule counted on the loop's braking,
# and 0.070 m/s at tick 67 (a command missing as the close rebounded in the cracking region,
# 0.27 mm, +0.11 m/s; also helper-41's) before a 1 kHz loop's miss there was the drive's.
@pytest.mark.parametrize(("scenario", "every"), [("exhaust-1khz", 1), ("leg-10hz", 3)])
def test_one_missing_command_anywhere_in_the_cycle_lands_softly(scenario, every):
    sc = load_scenario(scenario)
    tb = assemble.setups_for(sc)[0].timebase
    period = tb.ticks(sc.sequence.period_s)
    lifts = _lifts(scenario)
    trips = 0
    for k in range(0, period, every):
        # in the second cycle (the first starts from rest), measured until the third has
        # closed (a trip's safe close and hand-back take most of a cycle)
        out = run_rig(scenario, 2 * sc.sequence.period_s + 0.09,
                      absent=range(period + k, period + k + 1))
        for name, lift in lifts.items():
            assert out.lift_max_m[name] <= lift + LIFT_MARGIN_M, (k, name, out.lift_max_m)
            assert out.seat_v_max[name] <= SEAT_V_MAX, (k, name, out.seat_v_max)
            assert out.seated_at_end[name], (k, name)
            trips += out.guards[name]["trips"]
    # the price: a trip (a lost cycle, closed by the drive) where the loop could not land it
    # after one miss; most of the cycle stands a late answer (1 kHz: 19 of 100 ticks trip,
    # leg-10hz 23 of 200)
    assert trips <= 0.25 * len(lifts) * period / every, trips
    print(scenario, "one miss tripped", trips, "of", len(lifts) * period // every)


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "first_s", "last_s", "every"),
                         [("exhaust-1khz", 0.005, 0.035, 1), ("exhaust-3khz", 0.009, 0.03, 1),
                          ("leg-10hz", 0.0, 0.045, 3)])
def test_a_fault_the_controller_latches_itself_lands_the_valve_softly(scenario, first_s,
                                                                      last_s, every):
    """The controller's own fault (a following error, a lost heartbeat) at every tick of the
    crack and rise, and across a whole LEG opening: its fault close lands within the tuner's
    bound and never lifts the valve past its lift. CI saw a controller fault cracking open
    land at 0.070 m/s; this sweep measured 0.059-0.080 m/s (1 kHz, ticks 12-13) and
    0.051-0.058 m/s (3 kHz, ticks 34-35) before the close took over bumplessly and a valve
    driven off its seat got the close instead of the hold."""
    sc = load_scenario(scenario)
    tb = assemble.setups_for(sc)[0].timebase
    lifts = _lifts(scenario)
    worst = dict.fromkeys(lifts, 0.0)
    # the last latch's 50 ms close lands too, and the run ends before the next cycle opens
    first_open = min(ev.time_s for ev in sc.sequence.events)
    seconds = min(last_s + 0.07, sc.sequence.period_s + first_open - 0.001)
    for k in range(tb.tick_of(first_s), tb.tick_of(last_s), every):
        out = run_rig(scenario, seconds, latch_at=(k, faults.FOLLOWING_ERROR))
        for name, lift in lifts.items():
            assert out.lift_max_m[name] <= lift + LIFT_MARGIN_M, (k, name, out.lift_max_m)
            assert out.seat_v_max[name] <= SEAT_V_MAX, (k, name, out.seat_v_max)
            assert out.seated_at_end[name], (k, name)
            assert out.guards[name]["trips"] == 0, (k, name)  # the controller closed it
            worst[name] = max(worst[name], out.seat_v_max[name])
    print(scenario, {k: f"{v:.3f} m/s" for k, v in worst.items()})


@pytest.mark.parametrize("held_s", [0.1, 0.5, 2.0])
def test_a_controller_frozen_mid_rise_then_back_leaves_the_leg_as_it_was(held_s):
    """SIGSTOP-like: the controller misses `held_s` mid-rise, then runs again on the backlog.
    The drive closed the valve meanwhile; the controller sees it faulted (DRIVE_FAULT), the
    sequencer resets, the drive hands the valve back once seated, and the LEG opens again to
    its lift."""
    lift = _lifts("exhaust-1khz")["exhaust"]
    start = 15  # mid-rise: the opening starts at tick 10, rises for 16
    ticks = round(held_s / 1e-3)
    out = run_rig("exhaust-1khz", held_s + 0.4, absent=range(start, start + ticks))
    assert out.lift_max_m["exhaust"] <= lift + LIFT_MARGIN_M
    assert out.seat_v_max["exhaust"] <= SEAT_V_MAX
    g = out.guards["exhaust"]
    assert g["trips"] == 1 and g["handbacks"] == 1 and not g["tripped"]
    fault_count, resets = out.controller[2]
    assert fault_count >= 1 and resets == fault_count  # told, and reset
    after = out.peaks["exhaust"][-3:]  # the cycles after it came back
    assert after == pytest.approx([lift] * 3, rel=0.02)


def test_a_controller_restarted_mid_rise_rejoins_with_the_valve_closed_meanwhile():
    lift = _lifts("exhaust-1khz")["exhaust"]
    out = run_rig("exhaust-1khz", 0.5, absent=range(15, 60), restart_at=60)
    assert out.lift_max_m["exhaust"] <= lift + LIFT_MARGIN_M
    assert out.seat_v_max["exhaust"] <= SEAT_V_MAX
    assert out.guards["exhaust"]["handbacks"] == 1
    assert out.peaks["exhaust"][-3:] == pytest.approx([lift] * 3, rel=0.02)


@pytest.mark.parametrize(("at", "held_s"), [(15, 0.1), (30, 0.5), (55, 0.1)])
def test_a_plant_stall_hands_the_valve_to_the_drive_and_it_lands_softly(at, held_s):
    """The plant's process held (SIGSTOP) mid-rise, mid-hold, mid-close: issue 18 measured a
    close of 6.6 mm in 6 ms at −13.7 A landing at 0.59 m/s after such a stall."""
    lift = _lifts("exhaust-1khz")["exhaust"]
    out = run_rig("exhaust-1khz", 0.45, plant_stall=(at, held_s))
    assert out.lift_max_m["exhaust"] <= lift + LIFT_MARGIN_M
    assert out.seat_v_max["exhaust"] <= SEAT_V_MAX
    g = out.guards["exhaust"]
    assert g["by_reason"]["stall"] == 1 and g["handbacks"] == 1
    assert out.peaks["exhaust"][-2:] == pytest.approx([lift] * 2, rel=0.02)


def test_a_plant_stall_with_the_valve_at_rest_on_its_seat_changes_nothing():
    out = run_rig("exhaust-1khz", 0.25, plant_stall=(95, 0.2))  # seated since ~tick 70
    assert out.guards["exhaust"]["trips"] == 0
    assert out.controller[2] == (0, 0) or out.controller[2][0] == out.controller[2][1]


# --- the watchdog's rules, one at a time ---------------------------------------------------

@pytest.fixture
def rig():
    sc = load_scenario("exhaust-1khz")
    setups = assemble.setups_for(sc)
    channel = f"virtual:guard-{uuid.uuid4().hex[:8]}"
    pbus, tx = open_bus(channel), open_bus(channel)
    plant = assemble.plant_node(pbus, setups, 1000, 0, lockstep=False)
    yield plant, tx, plant.drives[2]
    pbus.shutdown()
    tx.shutdown()


def _command(tx, tick: int, current: float, reset: int = 0) -> None:
    from lvvactl.protocol import frames
    from lvvactl.protocol.fastcodec import layout

    tx.send(layout(frames.FrameKind.COMMAND, 2).pack(tick % 65536, current, 1, reset))


def test_a_valve_at_rest_on_its_seat_is_held_however_long_the_commands_stop(rig):
    """Holding a seat-ward command on a seated valve is the safe state itself: no trip, no
    fault (a stalled controller with its valve seated costs the LEG nothing)."""
    plant, tx, d = rig
    for k in range(30):  # settle on the seat with the holding current
        _command(tx, k, -0.04)
        plant.poll()
        plant.advance()
    assert d.at_rest_on_seat()
    for _ in range(200 * d.guard.watchdog_ticks):
        plant.advance()
    assert not d.disabled and d.command == -0.04 and d.guard.trip_count == 0
    assert d.state[0][model.X] <= d.setup.ctrl_consts.seat_band


def test_pressing_harder_than_the_continuous_current_is_not_rest(rig):
    plant, tx, d = rig
    c = d.setup.ctrl_consts
    for k in range(30):
        _command(tx, k, -1.5 * c.i_cont)  # would heat the coil if held for ever
        plant.poll()
        plant.advance()
    assert not d.at_rest_on_seat()
    for _ in range(d.guard.watchdog_ticks):
        plant.advance()
    assert d.disabled and d.guard.trips[-1][1] == "watchdog"


def test_a_push_off_the_seat_trips_after_the_watchdogs_periods(rig):
    plant, tx, d = rig
    plant.publish()  # a command answers a feedback that went out
    _command(tx, 0, 0.3)  # a push open (below the crack force): not at rest
    plant.poll()
    plant.advance()
    for _ in range(d.guard.watchdog_ticks - 1):
        plant.advance()
        assert not d.disabled  # a late answer is stood in for
    plant.advance()
    assert d.disabled and d.guard.trips[-1][1] == "watchdog"


@pytest.mark.parametrize("current", [15.0, 8.0])
def test_a_loop_that_answers_with_a_runaway_never_takes_the_valve_to_its_stop(rig, current):
    """A controller that answers every feedback on time, but with a constant opening current
    (the inner-link example woken mid-cycle from a freeze commanded +15 A from the seat,
    outside attack, helper-39: 2 m/s into the 9.5 mm stop, 9.1-9.9 mm). The drive's stop
    guard takes the valve once braking could no longer stop it short of its stop, whatever
    the commands, and closes it, landing softly (after: 8.76 mm at 15 A, the stop 9.5; primed
    with the command's 15 A as the load, the close let it on into the stop, 9.88)."""
    plant, tx, d = rig
    stop = d.setup.plant.mechanics.stop_position_m
    x_max = 0.0
    for k in range(300):
        plant.publish()
        _command(tx, k, current)
        plant.poll()
        plant.advance()
        x_max = max(x_max, d.state[0][model.X])
    assert d.disabled and d.guard.by_reason["stop"] == 1, d.guard.report()
    assert x_max < stop - 2e-4, x_max  # before: the stop itself (the plant clamps there)
    assert d.state[0][model.X] <= d.setup.ctrl_consts.seat_band  # closed by the drive
    seat_v = d.state[0][model.STATE.index("seat_v")]  # the speed it landed at
    assert -0.05 <= seat_v <= 0.0, seat_v


def test_openings_to_the_position_limit_do_not_trip_the_stop_guard():
    """The shipped LEG in lockstep over the bus, and a 9.2 mm (position limit) opening at the
    shortest rise the firmware takes: the stop guard never trips on a loop that brakes."""
    from lvvactl.hil.lockstep import run_over_bus
    from lvvactl.hil.scenario import Event

    sc = load_scenario("exhaust-1khz")
    setup = assemble.setups_for(sc)[0]
    c = setup.ctrl_consts
    ev = [Event(time_s=0.01 + 0.1 * k, valve="exhaust", lift_m=c.pos_limit, rise_time_s=c.rise_min,
                hold_s=0.02) for k in range(3)]
    seq = dataclasses.replace(sc.sequence, events=ev, cycles=1)
    run = dataclasses.replace(sc, sequence=seq, duration_s=0.35)
    # a trip would say the drive disabled in its feedback, and the bus run, which must
    # equal the in-process one (no drive guard there), would end with a FaultError
    x = run_over_bus(run).traces["exhaust"]["x"]
    assert x.max() > c.pos_limit - 1e-4  # it did open to the limit, three times
    assert np.array_equal(x, assemble.run_scenario(run)["exhaust"]["x"])


def test_the_watchdog_arms_with_the_first_command(rig):
    plant, _, d = rig
    for _ in range(30 * d.guard.watchdog_ticks):  # before any controller answers: start-up
        plant.advance()
    assert not d.disabled


def test_a_reset_hands_the_valve_back_only_once_the_safe_close_has_landed(rig):
    from lvvactl.protocol import frames

    plant, tx, d = rig
    d.state[0][model.X] = 3e-3  # open, the drive's loop gone
    d.counts = d.counts_prev = d.counts_prev2 = 3000
    d.last_fresh_tick = 0
    d.trip(plant.tick, "watchdog")
    plant.advance()
    status = frames.decode(d.feedback(plant.tick)).signals["drive_status"]
    assert status & frames.DriveStatus.FAULT and status & frames.DriveStatus.TIMEOUT_DISABLED
    assert not status & frames.DriveStatus.ENABLED
    plant.publish()  # a command answers a feedback that went out
    _command(tx, plant.tick, 5.0, reset=1)  # too early: the close is on its way
    plant.poll()
    assert d.disabled and d.guard.refused_resets == 1
    plant.advance()
    close_ticks = round(d.setup.ctrl_consts.fault_close_time / d.setup.ctrl_consts.dt)
    x = []
    for _ in range(close_ticks + 10):
        plant.advance()
        x.append(d.state[0][model.X])
    assert x[-1] <= d.setup.ctrl_consts.seat_band
    assert max(x) <= 3e-3 + 1e-5  # the reference never rises
    # landed, but the reset comes with an opening current (a loop whose state is from before
    # the trip): the valve stays with the drive, held on its seat
    plant.publish()
    _command(tx, plant.tick, 1.5, reset=1)
    plant.poll()
    assert d.disabled and d.guard.refused_opening == 1 and d.guard.handbacks == 0
    plant.advance()
    assert d.state[0][model.X] <= d.setup.ctrl_consts.seat_band
    plant.publish()  # a command answers a feedback that went out
    _command(tx, plant.tick, -0.2, reset=1)  # seat-ward: taken
    plant.poll()
    assert not d.disabled and d.guard.handbacks == 1


def test_the_guard_runs_the_firmwares_close_at_the_drives_own_rate(rig):
    _, _, d = rig
    g = d.guard
    # 15 kHz current loop, 3 kHz position loop (Copley's), whatever the 1 kHz CAN loop does
    assert g.periods * 3 == d.setup.periods_per_tick == 15
    assert g.loop.dt == pytest.approx(1 / 3000) and g.consts.dt == pytest.approx(1e-3)


def test_a_fault_latched_on_a_seated_valve_does_not_lift_it():
    """A fault on the intake, which the gas presses 70 µm into its seat: the close used to be
    planned up to the landing depth (20 µm), winding the integrator against the seat (0.96 A,
    the valve pushed 26 µm up its seat, measured). The close's reference never rises now."""
    setups = assemble.setups_for(load_scenario("leg-10hz"))[:1]
    c = setups[0].ctrl_consts
    s, si = cascade.ctrl_state()
    x0 = -70e-6
    for _ in range(3):
        cascade.step(s, si, c, round(x0 / c.enc_res), True)
    cascade.latch_fault(s, si, c, faults.HEARTBEAT_LOST)
    assert s[cascade.TJ_X0] == pytest.approx(x0) and s[cascade.TJ_X1] <= x0
    # in closed loop, the valve settled on its seat, then the fault
    channel = f"virtual:guard-{uuid.uuid4().hex[:8]}"
    pbus, cbus = open_bus(channel), open_bus(channel)
    try:
        plant = assemble.plant_node(pbus, setups, 1000, 0, lockstep=False)
        ctrl = assemble.controller_node(cbus, setups, lockstep=False)
        v, d = ctrl.valves[1], plant.drives[1]
        latch = 60
        x, i = [], []
        for k in range(latch + round(1.5 * c.fault_close_time / c.dt)):
            if k == latch:
                ctrl.latch(v, faults.HEARTBEAT_LOST)
            plant.publish()
            ctrl.poll()
            plant.poll()
            plant.advance()
            if k >= latch:
                x.append(d.state[0][model.X])
                i.append(abs(d.command))
    finally:
        pbus.shutdown()
        cbus.shutdown()
    assert v.mode == cascade.FAULT
    assert max(x) - min(x) < 5e-6  # it stays where the gas holds it
    assert max(i) <= 2 * c.i_hold


def test_the_plant_commands_defaults_are_the_drives():
    from lvvactl.commands import plant as plant_command
    from lvvactl.hil import drive_guard

    assert plant_command.COMMAND_WATCHDOG_S == drive_guard.COMMAND_WATCHDOG_S


def test_a_valve_arriving_fast_at_its_seat_is_braked_not_held_and_not_handed_back_at_once():
    """The drive trips on a valve within its seat band but still arriving at 0.2 m/s (an
    outside attack: a controller stopped again and again during closes): the safe close
    brakes it along the fault's profile rather than holding it where it is, so it has not
    landed at once and a reset does not hand it straight back (before: held, landed and handed
    back at once, over and over, the valve bouncing on its seat at 0.21-0.25 m/s). A valve at
    rest there is held (nothing to close) and may be handed back at once."""
    from lvvactl.hil.drive_guard import DriveGuard

    setup = assemble.setups_for(load_scenario("exhaust-3khz"))[0]
    c = setup.ctrl_consts
    per_tick = round(0.2 * c.dt / c.enc_res)  # counts a tick at 0.2 m/s
    x = round(0.5 * c.seat_band / c.enc_res)
    arriving = DriveGuard.for_setup(setup)
    arriving.trip(0, "approach", (x, x + per_tick, x + 2 * per_tick), -1.0)
    s, _ = arriving.state
    assert s[cascade.TJ_T] == pytest.approx(c.fault_close_time)  # a close, not a hold
    assert s[cascade.TJ_X1] <= s[cascade.TJ_X0]                  # that never rises
    assert not arriving.landed() and not arriving.reset(0.0)
    resting = DriveGuard.for_setup(setup)
    resting.trip(0, "watchdog", (x, x, x), -0.2)
    assert resting.state[0][cascade.TJ_T] == 0.0 and resting.landed() and resting.reset(0.0)
    # still on its seat and still slow, but driven open (the first ticks of an opening whose
    # controller has gone): a close from there, not the hold (held at once, the opening's
    # +1 A still in the coil cracked the valve and it fell back at 0.055 m/s, outside attack)
    leaving = DriveGuard.for_setup(setup)
    leaving.trip(0, "watchdog", (x, x, x), 1.0)
    assert leaving.state[0][cascade.TJ_T] == pytest.approx(c.fault_close_time)
    assert not leaving.landed()


@pytest.mark.slow
def test_a_controller_that_stalls_as_an_opening_starts_hands_the_valve_back_to_a_hold():
    """Outside attack (3 kHz, a controller stopped again and again): frozen while its valve is
    seated, it woke on the backlog as its opening began, sent a tick or two of the opening's
    first current (+1 A) and stalled again; the drive tripped and closed, and handed the valve
    back to the loop's own stale close, which lifted it and dropped it at 0.066-0.068 m/s.
    Every such pattern (woken 1 tick before to 3 after the opening, 1-3 ticks of answers,
    stalled 2-40 ticks) now lands within the bound: the loop follows the drive's close while
    the drive has the valve, and the drive hands it back to a seat-ward command only."""
    lift = _lifts("exhaust-3khz")["exhaust"]
    tb = assemble.setups_for(load_scenario("exhaust-3khz"))[0].timebase
    k = tb.tick_of(0.01)  # the opening's trigger

    class Ticks(set):
        start = k - 10

    worst = 0.0
    for woke, answered, stalled in itertools.product(range(-1, 4), (1, 2, 3), (2, 6, 12, 40)):
        absent = Ticks(set(range(k - 10, k + woke))
                       | set(range(k + woke + answered, k + woke + answered + stalled)))
        out = run_rig("exhaust-3khz", 0.12, absent=absent)
        assert out.lift_max_m["exhaust"] <= lift + LIFT_MARGIN_M
        assert out.seat_v_max["exhaust"] <= SEAT_V_MAX, (woke, answered, stalled, out.seat_v_max)
        assert out.guards["exhaust"]["resets_with_opening_current"] == 0
        worst = max(worst, out.seat_v_max["exhaust"])
    print(f"worst landing {worst:.3f} m/s")
