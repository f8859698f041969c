"""Firmware in the loop over a bus: lockstep equals the in-process loop, sample for sample."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from lvvactl.hil.assemble import run_scenario
from lvvactl.hil.bus import multicast_on_loopback, open_bus, socketcan_problem
from lvvactl.hil.lockstep import run_over_bus
from lvvactl.hil.scenario import load_scenario
from lvvactl.hil.trace import INDEX, load_traces
from lvvactl.protocol import frames

# One-process runs merge the controller's own record into the trace: compare every channel.
# A plant in its own process does not see the controller's internals: compare the rest there.
PLANT = [INDEX[c] for c in INDEX if c not in ("x_ref", "v_ref", "mode", "flags")]
GROUP = "239.74.163.2"


def _equal(a, b, channels=slice(None)) -> bool:
    return all(np.array_equal(a[k].data[:, channels], b[k].data[:, channels]) for k in a)


@pytest.mark.parametrize("sequencer_bus", ["shared", "own"])
def test_lockstep_over_the_virtual_bus_equals_the_inprocess_loop(leg, sequencer_bus):
    res = run_over_bus(leg, sequencer_bus=sequencer_bus)
    assert _equal(run_scenario(leg), res.traces)
    for node in res.counters.values():
        assert node["rejected"] == 0 and node["late"] == 0 and node["lost"] == 0


def test_lockstep_equals_the_inprocess_loop_with_every_new_effect_on(leg):
    """L(x), coil heating, sensor gains, offsets and record skews: the bus path runs the same
    compiled tick and finishes its trace the same way, so traces stay identical."""
    over = {"coils": [{"resistance_ohm": 6.3, "inductance_H": 1.6e-3,
                       "force_constant_N_per_A": 26.6, "back_emf_V_s_per_m": 26.6,
                       "inductance_slope_H_per_m": 0.05, "thermal_resistance_K_per_W": 5.0,
                       "thermal_time_constant_s": 0.2}],
            "sensors": {"position": {"gain": 1.01, "delay_s": 2e-4},
                        "current": {"offset_A": 0.01, "delay_s": -1e-4},
                        "voltage": {"gain": 0.98, "delay_s": 1e-4}}}
    valves = [dataclasses.replace(v, plant_overrides=over) if v.name == "exhaust" else v
              for v in leg.valves]
    sc = dataclasses.replace(leg, valves=valves, duration_s=0.1)
    res = run_over_bus(sc)
    inproc = run_scenario(sc)
    assert _equal(inproc, res.traces)
    tr = inproc["exhaust"]
    assert tr["w_rel"][-1] != 0.0 and not np.array_equal(tr["i_meas"], tr["i"])


def test_the_whole_leg_four_drives_one_bus():
    sc = load_scenario("leg-4valve")
    res = run_over_bus(sc)
    assert set(res.traces) == {"intake-a", "exhaust-a", "intake-b", "exhaust-b"}
    assert _equal(run_scenario(sc), res.traces)
    for tr in res.traces.values():
        assert tr["x"].max() > 5e-3


def test_what_crossed_the_bus_decodes_to_what_was_sent(leg, tmp_path):
    log = tmp_path / "bus.blf"
    sc = dataclasses.replace(leg, duration_s=0.1)
    res = run_over_bus(sc, record=log)
    db = frames.database()
    tr = res.traces["exhaust"]
    ppt = 5  # current periods a control tick
    fb, cmd = [], []
    for msg in can.LogReader(log):
        name = db.get_message_by_frame_id(msg.arbitration_id).name
        if name == "DRIVE_FEEDBACK_2":
            fb.append(db.decode_message(msg.arbitration_id, msg.data)["encoder_counts"])
        elif name == "CURRENT_COMMAND_2":
            cmd.append(db.decode_message(msg.arbitration_id, msg.data)["current_command"])
    n = len(fb)
    assert n == 300 == len(cmd)
    assert np.array_equal(np.array(fb), tr["counts"][::ppt][:n])
    assert np.allclose(np.array(cmd), tr["i_cmd"][::ppt][:n], atol=1e-9)
    assert sum(res.frames_by_id.values()) >= 600


def _spawn(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.skipif(not multicast_on_loopback(GROUP),
                    reason="multicast does not route via lo: run under tools/netns-run.sh")
def test_lockstep_across_processes_on_udp_multicast(leg, tmp_path):
    bus = f"udp_multicast:{GROUP}"
    procs = [_spawn(["controller", "--bus", bus], tmp_path),
             _spawn(["sequence", "--bus", bus], tmp_path)]
    plant = _spawn(["plant", "--bus", bus, "--trace", "trace.npz", "--json"], tmp_path)
    out, err = plant.communicate(timeout=300)
    for p in procs:
        p.wait(timeout=30)
    assert plant.returncode == 0, err
    assert _equal(run_scenario(leg), load_traces(tmp_path / "trace.npz"), PLANT)


@pytest.mark.skipif(not multicast_on_loopback(GROUP),
                    reason="multicast does not route via lo: run under tools/netns-run.sh")
@pytest.mark.parametrize(("seconds", "every"), [
    (1.6, 1),
    # past 65 536 ticks (21.8 s at 3 kHz: any 16-bit tick count's wrap; issue 23 asks for
    # it), one sample in 15 (a 1 kHz trace: 98 MB whole)
    pytest.param(22.0, 15, marks=pytest.mark.slow)])
def test_a_cross_process_lockstep_run_past_the_sync_counters_wrap_stays_exact(tmp_path,
                                                                              seconds, every):
    """The sequencer paces a lockstep plant in its own process with SYNC, its counter the
    tick over 16 mod 256: it wraps every 4096 ticks, 1.37 s at 3 kHz. An outside mutant that
    dropped the plant's unwrap survived (no test ran past 0.3 s) and killed such a run. 1.6 s
    of the LEG at 3 kHz, 16 cycles, across three processes: the plant's trace equals the
    in-process loop's, sample for sample."""
    import yaml

    from lvvactl.hil.scenario import scenario_file

    doc = yaml.safe_load(scenario_file("leg-10hz").read_text())
    doc.update(name="leg-10hz-long", duration_s=seconds, record_every=every)
    doc["sequence"]["cycles"] = round(seconds / doc["sequence"]["period_s"])
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(doc))
    sc = load_scenario(path)
    assert sc.duration_s * 3000 > 256 * 16  # past the counter's wrap
    bus = f"udp_multicast:{GROUP}"
    procs = [_spawn(["controller", "--bus", bus, "--scenario", str(path)], tmp_path),
             _spawn(["sequence", "--bus", bus, "--scenario", str(path)], tmp_path)]
    plant = _spawn(["plant", "--bus", bus, "--scenario", str(path), "--trace", "trace.npz",
                    "--record-every", str(every), "--json"], tmp_path)
    out, err = plant.communicate(timeout=600)
    for p in procs:
        p.wait(timeout=30)
    assert plant.returncode == 0, err
    traces = load_traces(tmp_path / "trace.npz")
    assert _equal(run_scenario(sc), traces, PLANT)
    last = int(15000 / every)   # the last second's samples
    assert traces["exhaust"]["x"][-last:].max() > 5e-3  # still opening in the last second


@pytest.mark.skipif(not multicast_on_loopback(GROUP),
                    reason="multicast does not route via lo: run under tools/netns-run.sh")
def test_a_plant_started_after_the_sequencer_is_running_gets_every_opening(leg, tmp_path):
    """The plant's boot-up after the sequencer's first triggers is its start, not a restart:
    the controller kept them, and the run is the in-process one. Before, the controller
    dropped them (and the sequencer sent them again on its first tick, which hid it unless
    the sequencer was held then: 1 run in 4 diverged silently with 0.5-25 ms stalls made on
    each CPU; 0 of 12 after)."""
    bus = f"udp_multicast:{GROUP}"
    with open_bus(bus) as watch:
        ctrl = _spawn(["controller", "--bus", bus], tmp_path)
        seq = _spawn(["sequence", "--bus", bus, "--json"], tmp_path)
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end:  # the sequencer operational: its first triggers out
            msg = watch.recv(1.0)
            if msg is not None and msg.arbitration_id == 0x720 \
                    and msg.data[0] == frames.NmtState.OPERATIONAL:
                break
        else:
            pytest.fail("the sequencer never became operational")
    plant = _spawn(["plant", "--bus", bus, "--trace", "trace.npz", "--json"], tmp_path)
    out, err = plant.communicate(timeout=300)
    s_out, s_err = seq.communicate(timeout=30)
    ctrl.wait(timeout=30)
    assert plant.returncode == 0 == seq.returncode, (err, s_err)
    assert _equal(run_scenario(leg), load_traces(tmp_path / "trace.npz"), PLANT)


@pytest.mark.skipif(not multicast_on_loopback(GROUP),
                    reason="multicast does not route via lo: run under tools/netns-run.sh")
def test_a_sequencer_the_scheduler_holds_holds_the_lockstep_plant_and_the_run_stays_exact(
        leg, tmp_path):
    """The sequencer stopped (SIGSTOP) for 0.4 s as the run starts, well under the 1 s peer
    timeout: its SYNC pace holds the plant until it goes on, and the run is the in-process
    one. Before the pace the plant ran on without it: the sequencer fell behind its 96-tick
    lead and lost the clock's frames, and the run ended in an error (seen under load)."""
    bus = f"udp_multicast:{GROUP}"
    ctrl = _spawn(["controller", "--bus", bus], tmp_path)
    seq = _spawn(["sequence", "--bus", bus, "--json"], tmp_path)
    plant = _spawn(["plant", "--bus", bus, "--trace", "trace.npz", "--json"], tmp_path)
    said: list[str] = []
    while "running" not in (line := plant.stderr.readline()):
        said.append(line)
        # what it said, and the others, once it ended (it once ended so in CI, under load)
        assert line, ("the plant ended before it ran", "".join(said), _ended(seq), _ended(ctrl))
    seq.send_signal(signal.SIGSTOP)
    time.sleep(0.4)
    seq.send_signal(signal.SIGCONT)
    out, err = plant.communicate(timeout=300)
    s_out, s_err = seq.communicate(timeout=30)
    _, c_err = ctrl.communicate(timeout=30)
    assert plant.returncode == 0 == seq.returncode == ctrl.returncode, (err, s_err, c_err)
    paced = json.loads(out)["paced"]
    assert paced["waits"] >= 1 and paced["wait_s"] > 0.2, paced  # it did wait
    assert json.loads(s_out)["syncs_sent"] == paced["last_sync_tick"] // 16 + 1
    assert _equal(run_scenario(leg), load_traces(tmp_path / "trace.npz"), PLANT)


@pytest.mark.skipif(not multicast_on_loopback(GROUP),
                    reason="multicast does not route via lo: run under tools/netns-run.sh")
def test_a_canopen_scanner_on_the_bus_of_a_lockstep_run_leaves_it_exact(leg, tmp_path):
    """A third-party master scans the bus while a lockstep run goes on (python canopen's
    `scanner.search()`: an upload request on 0x600+n for every node-id, so also on the
    sequencer's own SDO channels to its drives, 0x611-0x614). The sequencer counts the other
    client's requests (`sdo_other_client`), says so once, and the run goes on: the plant's
    trace is the in-process loop's, as without the scan. Before: the first scan ended the
    sequencer with ConflictError ("a frame on 0x611, which only the sequencer sends")."""
    import canopen

    bus = f"udp_multicast:{GROUP}"
    ctrl = _spawn(["controller", "--bus", bus], tmp_path)
    seq = _spawn(["sequence", "--bus", bus, "--json"], tmp_path)
    plant = _spawn(["plant", "--bus", bus, "--trace", "trace.npz", "--json"], tmp_path)
    scans = 0
    with open_bus(bus) as raw:
        net = canopen.Network(raw)
        net.connect()
        try:
            while "running" not in (line := plant.stderr.readline()):
                assert line, "the plant ended before it ran"
            while plant.poll() is None and scans < 20:  # scan through the run
                net.scanner.search()
                scans += 1
                time.sleep(0.05)
        finally:
            net.disconnect()
    out, err = plant.communicate(timeout=300)
    s_out, s_err = seq.communicate(timeout=30)
    _, c_err = ctrl.communicate(timeout=30)
    assert plant.returncode == 0 == seq.returncode == ctrl.returncode, (err, s_err, c_err)
    assert scans >= 1
    report = json.loads(s_out)
    assert report["sdo_other_client"] >= 1, report  # counted, and the run went on
    assert _equal(run_scenario(leg), load_traces(tmp_path / "trace.npz"), PLANT)


@pytest.mark.vcan
@pytest.mark.skipif(socketcan_problem("vcan0") is not None,
                    reason=f"{socketcan_problem('vcan0')} (tools/vcan-qemu.sh runs this in a VM)")
def test_lockstep_over_a_real_vcan0(leg):
    sc = dataclasses.replace(leg, duration_s=0.05)
    res = run_over_bus(sc, "socketcan:vcan0")
    assert _equal(run_scenario(sc), res.traces)
    assert os.path.exists("/sys/class/net/vcan0")


@pytest.mark.parametrize("stamps", ["lockstep", "rig"])
def test_a_recorded_trigger_log_replays_at_its_ticks(leg, tmp_path, stamps):
    """A log of the triggers alone (as the sequencer sent them: `seq` the tick they take
    effect, stamped when they crossed the bus, 80-96 ticks ahead in lockstep's simulated time,
    or on a rig's wall clock) replays each at its tick, first trigger's phase included: the
    replayed run equals the scenario's, sample for sample."""
    from lvvactl.hil import assemble
    from lvvactl.hil.replay import triggers_from_log
    from lvvactl.hil.sequencer import triggers_from_scenario

    dt = assemble.control_dt(assemble.setups_for(leg))
    original = list(triggers_from_scenario(leg, dt))
    log = tmp_path / "rig.asc"
    with can.Logger(log) as w:
        for k, t in enumerate(original):
            msg = t.frame()
            sent = t.tick - 80 - (k * 7) % 17 if stamps == "lockstep" else t.tick - 96
            msg.timestamp = max(sent, 0) * dt + (0.0 if stamps == "lockstep" else 1000.0)
            w.on_message_received(msg)
    replayed = triggers_from_log(log, dt)
    assert [t.tick for t in replayed] == [t.tick for t in original]
    assert replayed[0].tick == round(0.010 / dt)  # the first opening keeps its phase (10 ms)
    assert _equal(run_scenario(leg), run_over_bus(leg, log=log).traces)


def test_replaying_a_lockstep_recording_reproduces_the_run_to_the_tick(leg, tmp_path):
    """A recording of the whole bus (feedback included: the ticks are in it) replays each
    trigger at its tick, in process and in lockstep alike, and both equal the recorded run;
    `lvvactl run --log` does the same from the command line."""
    import json

    from lvvactl import cli
    from lvvactl.hil import assemble
    from lvvactl.hil.replay import replay_scenario, triggers_from_log
    from lvvactl.hil.sequencer import triggers_from_scenario

    log = tmp_path / "bus.blf"
    recorded = run_over_bus(leg, record=log)
    dt = assemble.control_dt(assemble.setups_for(leg))
    replayed = triggers_from_log(log, dt)
    assert [(t.tick, t.node) for t in replayed] == \
        [(t.tick, t.node) for t in triggers_from_scenario(leg, dt)]
    rsc = replay_scenario(leg, replayed, dt)
    assert _equal(recorded.traces, run_scenario(rsc))
    assert _equal(recorded.traces, run_over_bus(rsc).traces)
    for loop in ("inprocess", "bus"):
        out = tmp_path / loop
        code = cli.main(["run", "--loop", loop, "--log", str(log), "--quick", "--no-figure",
                         "--out", str(out)])
        assert code == 0
        assert _equal(recorded.traces, load_traces(out / "trace.npz"))
        assert json.loads((out / "report.json").read_text())["valves"]  # the bench ran on it


@pytest.mark.skipif(not multicast_on_loopback(GROUP),
                    reason="multicast does not route via lo: run under tools/netns-run.sh")
def test_sequence_gains_loads_a_gains_file_into_the_drive_by_sdo_before_the_run(tmp_path):
    """`lvvactl sequence --gains exhaust=FILE`: the master downloads the file's gains by SDO
    before the plant's clock starts (as CME2 loads a drive), so the lockstep run is the
    in-process run with that file as the valve's gains, not the scenario's."""
    import yaml

    from lvvactl.controller.gains import gains_file

    data = yaml.safe_load(gains_file("exhaust-1khz").read_text())
    # less velocity feed-forward: a later lift (a slower position loop, Pp 60 1/s, lands the
    # exhaust at 0.10 m/s: the emulator's judge refuses such a file, hil/gains_judge.py)
    data["vel_ff"]["value"] = 0.875  # 14336/16384: exact in the SDO units of Vff
    tuned = tmp_path / "tuned.yaml"
    tuned.write_text(yaml.safe_dump(data))
    bus = f"udp_multicast:{GROUP}"
    common = ["--bus", bus, "--scenario", "exhaust-1khz"]
    procs = [_spawn(["controller", *common], tmp_path),
             _spawn(["sequence", *common, "--gains", f"exhaust={tuned}"], tmp_path)]
    plant = _spawn(["plant", *common, "--duration", "0.15", "--trace", "t.npz"], tmp_path)
    out, err = plant.communicate(timeout=300)
    for p in procs:
        p.wait(timeout=30)
    assert plant.returncode == 0, err
    got = load_traces(tmp_path / "t.npz")["exhaust"]
    sc = dataclasses.replace(load_scenario("exhaust-1khz"), duration_s=0.15)
    with_file = dataclasses.replace(sc, valves=[dataclasses.replace(sc.valves[0],
                                                                    gains=str(tuned))])
    want, scenario_gains = run_scenario(with_file)["exhaust"], run_scenario(sc)["exhaust"]
    differ = np.max(np.abs(scenario_gains["x"] - want["x"]))
    assert differ > 1e-4  # the two gains files move the valve apart by more than 0.1 mm
    # sample for sample up to the SDO units' rounding (1e-6 of a gain): the file's gains run
    assert np.max(np.abs(got["x"] - want["x"])) < 1e-6 * differ


def _ended(p: subprocess.Popen) -> str:
    """A node's exit and its stderr, if it has ended (else that it runs)."""
    if p.poll() is None:
        return "still running"
    return f"exit {p.returncode}: {p.stderr.read() if p.stderr else ''}"
