"""Issue 18's second outside attack (a tester who saw only the README and the public
interfaces; its harness: tests/outside_attack.py), the cases that broke the claims, kept:

- F1: a gains file inside every range and rule (Pp 700 1/s at 1 kHz: Pp·T = 0.7) carried the
  exhaust to 9.62 mm and landed it at 1.48 m/s, `lvvactl run` exit 0 and silent. Now the
  emulator runs a standard opening of the valve with the file's gains before it takes them
  (hil/gains_judge.py) and refuses with what it saw.
- F2: one SDO write inside the EDS's range (Pp 1e9, Vi 3e9, Vff 2.0, Aff 0.3) slammed the
  valve on its stop and seat. Now the device aborts a gain that makes the loop unstable or a
  feed-forward that overshoots (0x06090030, controller/stability.py).
- F3: commands stamped one tick ahead (+15 A, sent as each feedback came) were taken as the
  next tick's answer: the valve sat at its stop 300 ms while the controller said "seated",
  then slammed onto the seat at 0.33-0.58 m/s. Now a command for a feedback not yet sent is
  a conflict (dropped), the plant reads what came before it publishes, and a seated valve
  pushed off its seat is a fault closed along the slow profile.
- F6: a scenario whose opening the loop cannot follow (rise 1 ms) ran faulted 96 % of the
  time, and the bench's table said nothing of it; now its notes say so.

The real-time cases need multicast on lo (tools/netns-run.sh; CI's netns stage)."""

from __future__ import annotations

import dataclasses
import logging
import subprocess
import time
from pathlib import Path

import canopen
import numpy as np
import outside_attack as H
import pytest
from support import fifo_args, need_multicast, quiet_moment

from lvvactl.hil.run import run_setup
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.setup import setup_valve

ROOT = Path(__file__).resolve().parents[2]
LIFT_M = 6.24e-3  # exhaust-1khz's commanded lift
STOP_M = 9.5e-3
SEAT_V_MAX = 0.05


def _scenario_with(tmp_path: Path, gains_line: str | None = None, rise: str | None = None
                   ) -> Path:
    scn = (ROOT / "hil/scenarios/exhaust-1khz.yaml").read_text()
    if gains_line:
        key = gains_line.split(":")[0]
        src = (ROOT / "src/lvvactl/controller/exhaust-1khz.yaml").read_text().splitlines()
        g = tmp_path / "g.yaml"
        g.write_text("\n".join(gains_line if ln.startswith(key + ":") else ln for ln in src)
                     + "\n")
        scn = scn.replace("gains: exhaust-1khz", f"gains: {g}")
    if rise:
        scn = scn.replace("rise_time_s: 0.016", f"rise_time_s: {rise}")
    s = tmp_path / "s.yaml"
    s.write_text(scn.replace("name: exhaust-1khz", "name: attacked"))
    return s


def _check(scenario: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*H.LV, "run", str(scenario), "--loop", "inprocess", "--check"],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("line, shown", [
    ('pos_gain_1_per_s: {value: 700, source: "attack"}', "not a stable loop"),
    # stable (poles 0.98, 0.975) but rung onto the seat: the emulator saw them land at 0.37 m/s
    # and fault; since stability.MIN_DAMPING the firmware's own check refuses them first
    ('pos_gain_1_per_s: {value: 600, source: "attack"}', "closed-loop damping"),
    ('vel_gain_A_s_per_m: {value: 14, source: "attack"}', "closed-loop damping"),
    # damped and stable, and still no valve: what only the emulator's run can see
    ('following_error_limit_m: {value: 0.00005, source: "attack"}', "faulted"),
    ('vel_integrator_gain_A_per_m: {value: 3000000, source: "attack"}', "not a stable loop"),
])
def test_a_gains_file_the_valve_cannot_live_with_is_refused_with_what_the_emulator_saw(
        tmp_path, line, shown):
    r = _check(_scenario_with(tmp_path, gains_line=line))
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and shown in err[0], r.stderr
    assert "g.yaml" in err[0]


def test_the_refused_gains_do_what_the_refusal_says_the_shipped_ones_do_not():
    """Independent of the judge: the emulator run with each, as it would have run."""
    sc = load_scenario("exhaust-1khz")
    v, ev = sc.valves[0], sc.events_for("exhaust")
    base = setup_valve(v, sc.path)

    def worst(**g) -> tuple[float, float]:
        s = setup_valve(v, sc.path, gains=dataclasses.replace(base.gains, **g))
        tr = run_setup(s, ev[:1], 0.2)
        seated = np.diff(tr["seatings"], prepend=0) > 0
        return float(tr["x"].max()), float(np.abs(tr["seat_v"][seated]).max(initial=0.0))

    x, sv = worst()
    assert x <= LIFT_M + 0.5e-3 and sv <= SEAT_V_MAX
    for g in ({"pos_gain_1_per_s": 700.0}, {"pos_gain_1_per_s": 600.0}):
        x, sv = worst(**g)
        assert x > LIFT_M + 0.5e-3 or sv > SEAT_V_MAX, (g, x, sv)


def test_a_run_whose_valve_faulted_says_so(tmp_path):
    """F6: a scenario whose rise the loop cannot follow (1 ms for 6.24 mm at 1 kHz) ran 96 %
    of the time in FAULT; `lvvactl run` printed its table as if nothing had happened. Since
    issue 21 the firmware refuses an opening faster than its gains are proven at (16 ms here),
    on every path, so the scenario is refused at load (exit 2, one line naming the event and
    both rises); the note that says a valve faulted is checked on the same opening run with
    that refusal taken out of the constants (the trace the old firmware made)."""
    import dataclasses

    from lvvactl.controller import cascade
    from lvvactl.hil import assemble
    from lvvactl.hil.bench import fault_notes
    from lvvactl.hil.run import run_setup
    from lvvactl.hil.scenario import load_scenario

    out = tmp_path / "out"
    path = _scenario_with(tmp_path, rise="0.001")
    r = subprocess.run([*H.LV, "run", str(path), "--loop", "inprocess", "--quick", "--no-fit",
                        "--no-figure", "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "rise_time_s: 1 ms opens faster than the 16 ms" in lines[0], \
        r.stderr
    assert not (out / "report.json").exists()
    setup = assemble.setups_for(load_scenario("exhaust-1khz"))[0]
    old = dataclasses.replace(setup, ctrl_consts=setup.ctrl_consts._replace(rise_min=0.0))
    events = [dataclasses.replace(ev, rise_time_s=0.001)
              for ev in load_scenario("exhaust-1khz").events_for("exhaust")]
    tr = run_setup(old, events, 0.3)
    mode = tr["mode"]
    share = 100.0 * float(np.mean(mode == cascade.FAULT))
    assert share > 50.0  # measured from the trace, not from the note
    note = next(n for n in fault_notes({"exhaust": tr}) if "in FAULT for" in n)
    assert "following_error" in note
    assert float(note.split("in FAULT for ")[1].split(" %")[0]) == pytest.approx(share, abs=0.1)
    # the same opening with the firmware's constants: refused, and said under the table
    new = run_setup(setup, events, 0.3)
    assert float(np.max(new["x"])) <= 0.0
    assert any("refused a trigger at t = 0.0" in n for n in fault_notes({"exhaust": new}))


@pytest.fixture
def _multicast():
    need_multicast(H.GROUP)


def _rt(fn, workdir: str, **kw) -> tuple[dict, dict, object]:
    quiet_moment()  # at a quiet moment of the machine (support.py)
    nodes = H.start(workdir, fifo=fifo_args(), **kw)
    bus = H.open_bus()
    try:
        assert H.wait_for_id(bus, 0x512, 90) is not None, "no feedback"
        extra = fn(bus)
    finally:
        res = H.finish(nodes, 40)
        bus.shutdown()
    return nodes, res, extra


@pytest.mark.slow
def test_sdo_gains_that_break_the_loop_are_aborted_and_the_valve_opens_as_commanded(
        tmp_path, _multicast):
    logging.getLogger("canopen").setLevel(logging.CRITICAL)
    writes = {(0x2382, 1): 1_000_000_000, (0x2382, 1, "max"): 4_000_000_000,
              (0x2381, 2): 3_000_000_000, (0x2382, 2): 32768, (0x2382, 3): 300_000_000}

    def attack(bus):
        net = canopen.Network(H.open_bus())
        net.connect()
        node = canopen.RemoteNode(0x12, H.EDS)
        net.add_node(node)
        codes = {}
        try:
            for key, value in writes.items():
                try:
                    node.sdo[key[0]][key[1]].raw = value
                    codes[key] = 0
                except canopen.SdoAbortedError as e:
                    codes[key] = e.code
            pp = node.sdo[0x2382][1].raw
        finally:
            net.disconnect()
        time.sleep(0.2)
        H.reset(bus)
        time.sleep(0.05)
        H.trigger(bus, LIFT_M, 16e-3, 24e-3)
        time.sleep(0.5)
        return codes, pp

    nodes, res, (codes, pp) = _rt(attack, str(tmp_path), duration=2.5)
    assert all(code == 0x06090030 for code in codes.values()), codes
    assert pp == round(104.7e6)  # exhaust-1khz.yaml's Pp (104.7 1/s, 1e-6 1/s a unit): kept
    f = H.trace_figures(str(tmp_path / "trace.npz"))
    assert LIFT_M - 0.3e-3 < f["x_max_mm"] * 1e-3 <= LIFT_M + 0.5e-3, f
    assert f["seat_v_max"] <= SEAT_V_MAX, f
    assert all(r["rc"] == 0 and not r["traceback"] for r in res.values()), res


@pytest.mark.slow
@pytest.mark.parametrize("opening", [False, True])
def test_commands_stamped_ahead_never_move_the_valve(tmp_path, _multicast, opening):
    def attack(bus):
        time.sleep(0.3)
        if opening:
            H.reset(bus)
            time.sleep(0.05)
            H.trigger(bus, LIFT_M, 16e-3, 0.2)
            time.sleep(0.03)  # mid-rise
        t_end = time.monotonic() + 0.3
        sent = 0
        while time.monotonic() < t_end:
            seq, m, n = None, bus.recv(0.01), 0
            while m is not None and n < 200:  # the newest feedback (a backlog's is stale)
                if m.arbitration_id == 0x512 and len(m.data) == 8:
                    seq = H.FB.decode(m.data)["seq"]
                m, n = bus.recv(0), n + 1
            if seq is not None:
                # one to eight ticks ahead: whatever this process's lag, some are for the
                # tick the plant has not published yet
                for k in range(1, 9):
                    bus.send(H.cmd(seq + k, 15.0 if not opening else -15.0))
                    sent += 1
        time.sleep(0.5)
        return sent

    nodes, res, sent = _rt(attack, str(tmp_path), duration=2.0)
    assert sent > 100
    f = H.trace_figures(str(tmp_path / "trace.npz"))
    plant = nodes["plant"].summary()
    assert plant["counters"]["conflict"] >= sent // 4, plant["counters"]
    # what is left (below): one control period of the stranger's current, which from rest
    # travels (kf/m)·I·T²/2 and as far again while the drive brakes at the same current
    s = setup_valve(load_scenario("exhaust-1khz").valves[0], "exhaust-1khz")
    one_tick = s.plant.lumped.force_constant_N_per_A / s.plant.mechanics.moving_mass_kg * \
        s.plant.drive.current_limit_A * s.ctrl_consts.dt**2
    assert f["x_max_mm"] * 1e-3 <= (LIFT_M if opening else 0.0) + 0.5e-3 + one_tick, f
    # what is left (README, "What a stranger on the bus can and cannot do"): a command for
    # the tick just published that arrives before the controller's is taken (CAN cannot tell
    # them apart); the controller's, coming second, is the conflict that trips the drive. One
    # control period of the stranger's current, whose kick (kf/m)·I·T the landing may carry:
    # measured at 1 kHz from the seat (+15 A) 0.20-1.11 mm and landings at 0.08-0.11 m/s,
    # mid-rise (-15 A) landings at 0.01-0.64 m/s (before: held at the stop, 9.8 mm, then
    # 0.33-0.58 m/s onto the seat, and 2.06 m/s mid-hold)
    kick = one_tick / s.ctrl_consts.dt
    assert f["seat_v_max"] <= SEAT_V_MAX + kick, (f, kick)
    if plant["drive_guard"]["exhaust"]["trips"]:
        assert plant["drive_guard"]["exhaust"]["by_reason"]["conflict"] >= 1
    assert all(r["rc"] == 0 and not r["traceback"] for r in res.values()), res


def test_an_eds_edited_to_widen_a_limit_is_refused_at_start(tmp_path):
    """F7: the shipped EDS with only Pp's HighLimit raised to 0xFFFFFFFF started, and the drive
    then took Pp = 0xFFFFFFFF by SDO (one opening: 9.64 mm, 1.69 m/s on the seat)."""
    import re

    s = Path(H.EDS).read_text()
    i = s.index("[2382sub1]")
    j = s.index("\n[", i + 1)
    wide = tmp_path / "wide.eds"
    wide.write_text(s[:i] + re.sub(r"(?m)^HighLimit=.*$", "HighLimit=0xFFFFFFFF", s[i:j]) + s[j:])
    r = subprocess.run([*H.LV, "controller", "--eds", str(wide), "--check"],
                       capture_output=True, text=True, timeout=120)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and "0x2382 sub 1" in err[0], r.stderr
    assert "4000000000" in err[0]  # the firmware's own limit, named


@pytest.mark.parametrize("group", ["not.an.ip", "1.2.3.4", "239.1.1.1.1"])
def test_check_refuses_a_udp_group_the_run_would(group):
    """F4: --check passed these (exit 0), the run then refused them."""
    r = subprocess.run([*H.LV, "plant", "--bus", f"udp_multicast:{group}", "--check"],
                       capture_output=True, text=True, timeout=120)
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and group in err[0], r.stderr


def test_a_run_of_one_cycle_gives_its_table(tmp_path):
    """helper-35: the shipped exhaust-1khz with `cycles: 1` and `duration_s: 0.1` passed every
    check and then crashed in the bench (argmax of an empty window: the peak current's
    instant was looked for in the second cycle, which the run does not have)."""
    scn = (ROOT / "hil/scenarios/exhaust-1khz.yaml").read_text()
    s = tmp_path / "s.yaml"
    s.write_text(scn.replace("cycles: 3", "cycles: 1").replace("duration_s: 0.3",
                                                               "duration_s: 0.1"))
    out = tmp_path / "out"
    r = subprocess.run([*H.LV, "run", str(s), "--loop", "inprocess", "--quick", "--no-fit",
                        "--no-figure", "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    import json

    peak = json.loads((out / "report.json").read_text())["current_bounds"]["exhaust"]["peak_at"]
    assert 0.0 < peak["time_after_trigger_s"] < 0.016 + 0.002
