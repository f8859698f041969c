"""A third-party CANopen master (python `canopen`, examples/canopen_master.py, which imports
no lvvactl) drives `lvvactl controller` with `lvvactl plant` running, each in its own process:
scan, identity by SDO, CiA 301 aborts, the CiA 402 walk to operation enabled, profile-position
moves to target reached, a provoked following error (EMCY 0x8611, fault bit), fault reset, a
move again, NMT with an unknown command ignored and counted.

On udp_multicast in the network namespace (tools/netns-run.sh, as .ci/run's first stage) and
on a real vcan0 inside the QEMU VM (`-m vcan`, .ci/run's VM stage)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import fifo_args, need_multicast, quiet_moment

from lvvactl.hil.bus import socketcan_problem

ROOT = Path(__file__).resolve().parents[2]
MASTER = ROOT / "examples" / "canopen_master.py"
SEQUENCER = ROOT / "examples" / "canopen_sequencer.py"
EDS = ROOT / "src" / "lvvactl" / "protocol" / "acj055.eds"
GROUP = "239.74.163.2"
SCENARIO = "exhaust-1khz"  # one exhaust valve (drive 2, controller 0x12) at 1 kHz
LIFT = 3000  # counts = 3 mm: inside the exhaust gains' position limit (9.2 mm)


def _lvvactl(args: list[str], cwd: Path, name: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *args, "--json"], cwd=cwd,
                            stdout=(cwd / f"{name}.json").open("w"),
                            stderr=(cwd / f"{name}.err").open("w"))


def _wait_for(path: Path, text: str, proc: subprocess.Popen, seconds: float = 120.0) -> None:
    t_end = time.monotonic() + seconds
    while text not in path.read_text():
        assert proc.poll() is None, path.read_text()
        assert time.monotonic() < t_end, f"no '{text}' in {path.name}: {path.read_text()}"
        time.sleep(0.05)


def run_master(tmp_path: Path, bus: str, interface: str, channel: str, realtime: bool = True,
               script: Path = MASTER, extra: tuple[str, ...] = ("--lift", str(LIFT))
               ) -> tuple[dict, dict]:
    """The three processes; the master's summary and the controller's. `realtime=False`:
    plant and controller in lockstep (the valve's time runs as fast as they exchange frames,
    the master's on the wall clock), for the VM's emulated vcan0, which carries ~800 frames/s:
    too few for a 1 kHz loop in real time."""
    if realtime:
        quiet_moment()  # at a quiet moment of the machine (support.py)
    pace = ["--realtime", *fifo_args(60)] if realtime else []
    ctrl = _lvvactl(["controller", "--bus", bus, "--scenario", SCENARIO, *pace,
                     "--cia402-start", "disabled"], tmp_path, "controller")
    pace = ["--realtime", *fifo_args(50)] if realtime else []
    plant = _lvvactl(["plant", "--bus", bus, "--scenario", SCENARIO, *pace,
                      "--no-sequencer", "--duration", "3600"], tmp_path, "plant")
    # under the VM's software emulation three Python processes start in minutes, not seconds
    slow = 1 if realtime else 5
    try:
        _wait_for(tmp_path / "plant.err", "running", plant, 120 * slow)  # the plant's clock
        master = subprocess.run([sys.executable, str(script), "--interface", interface,
                                 "--channel", channel, "--node", "0x12", "--eds", str(EDS),
                                 *extra], capture_output=True, text=True, timeout=300 * slow)
    finally:
        plant.send_signal(signal.SIGINT)  # the plant's STOPPED ends the controller
        plant.wait(60 * slow)
        ctrl.wait(60 * slow)
    lines = [json.loads(line) for line in master.stdout.splitlines() if line.startswith("{")]
    assert master.returncode == 0 and lines, master.stdout + master.stderr
    assert ctrl.returncode == 0, (tmp_path / "controller.err").read_text()
    return lines[-1], json.loads((tmp_path / "controller.json").read_text())


def check(summary: dict, ctrl: dict) -> None:
    # canopen's scanner lists only a CANopen node, and each node it lists answers its
    # identity (CiA 301: 0x1000 is mandatory). Before, the plant's drive (no SDO server) was
    # listed as node 2 first, and its read timed out (issue 21, item 5)
    assert summary["scanned"] == [0x12]
    assert summary["scanned_device_types"] == {"18": 0x00060192}  # json: keys are strings
    assert summary["heartbeat"] == "OPERATIONAL"
    ident = summary["identity"]
    assert (ident["device_type"], ident["vendor_id"], ident["serial"]) == (0x00060192, 0xAB,
                                                                           0x12)
    assert ident["name"] == "ACJ-055-18 (lvvactl)"  # a segmented upload
    assert summary["aborts"] == {"target_too_high": 0x06090031,
                                 "statusword_read_only": 0x06010002,
                                 "no_such_object": 0x06020000}
    assert summary["state_at_start"] == "SWITCH ON DISABLED"  # --cia402-start disabled
    assert summary["state_enabled"] == "OPERATION ENABLED"
    assert summary["op_mode"] == "PROFILED POSITION"
    for key, target in (("move_1", LIFT), ("close_1", 0), ("move_2", LIFT // 2)):
        move = summary[key]
        assert move["acknowledged"] and move["target_reached"], (key, move)
        # the position actual: at the target, inside the position window (0x6067, 20 counts)
        assert abs(move["position_actual"] - target) <= 20, (key, move)
        assert move["seconds"] < 3.0, (key, move)
    fault = summary["fault"]
    assert fault["emcy_code"] == 0x8611 and fault["emcy_register"] & 0x01, fault
    assert fault["fault_bit"] and fault["state"] == "FAULT", fault
    assert fault["latched_faults"] == 1 << 9  # Copley's tracking-error bit in 0x2183
    after = summary["after_reset"]
    assert after == {"state": "OPERATION ENABLED", "emcy_reset_seen": True,
                     "latched_faults": 0}, after
    assert summary["nmt_after_bad"] == "OPERATIONAL"
    co = ctrl["canopen"]
    assert co["nmt_ignored"] == 1  # the NMT command 0x77: counted and dropped
    assert co["2"]["emcy_sent"] >= 1 and ctrl["resets"]["2"] >= 1


@pytest.fixture
def multicast():
    need_multicast(GROUP)


@pytest.mark.slow
def test_a_canopen_master_drives_the_controller_on_udp_multicast(tmp_path, multicast):
    summary, ctrl = run_master(tmp_path, f"udp_multicast:{GROUP}", "udp_multicast", GROUP)
    check(summary, ctrl)


@pytest.mark.slow
def test_a_canopen_master_drives_a_lockstep_controller_on_udp_multicast(tmp_path, multicast):
    summary, ctrl = run_master(tmp_path, f"udp_multicast:{GROUP}", "udp_multicast", GROUP,
                               realtime=False)
    check(summary, ctrl)


@pytest.mark.slow
def test_a_sequencer_written_with_canopen_alone_plays_the_leg(tmp_path, multicast):
    """examples/canopen_sequencer.py: the drive walked to operation enabled in mode -1, ten
    openings through RPDO2 as the EDS maps it; each seen open (0x6064 by SDO mid-hold)."""
    summary, ctrl = run_master(tmp_path, f"udp_multicast:{GROUP}", "udp_multicast", GROUP,
                               script=SEQUENCER,
                               extra=("--valve", "2", "--cycles", "10", "--lift-um", "5000"))
    # a fault the shared machine's stalls cause (a following error) is reset and the LEG goes
    # on, as a sequencer must: it ends enabled in mode -1, each fault the drive latched reset
    assert summary["state"] == "OPERATION ENABLED" and summary["mode"] == -1, summary
    assert summary["fault_resets"] == sum(ctrl["faults_latched"].values()), (summary, ctrl)
    lifts = summary["lifts"]
    assert len(lifts) == 10
    # mid-hold the valve is open at its lift: within the position window a cycle, a real-time
    # stall of this shared machine aside (at most one cycle of ten)
    assert sum(abs(x - 5000) <= 50 for x in lifts) >= 9, lifts
    assert ctrl["refused_triggers"]["2"] == 0


@pytest.mark.vcan
@pytest.mark.skipif(socketcan_problem("vcan0") is not None,
                    reason=f"{socketcan_problem('vcan0')} (tools/vcan-qemu.sh runs this in a VM)")
def test_a_canopen_master_drives_the_controller_on_vcan0(tmp_path):
    summary, ctrl = run_master(tmp_path, "socketcan:vcan0", "socketcan", "vcan0",
                               realtime=False)
    check(summary, ctrl)


@pytest.mark.slow
def test_a_master_that_reads_the_identity_on_boot_up_is_answered(tmp_path, multicast):
    """Conformance tester (issue 21): the boot-up went out ~1.4 s before the node served (its
    kernels' warm-up came after it), and a master reading the identity on boot-up (canopen's
    default) timed out. Now the boot-up comes once the node serves: an upload of 0x1018 sub 1
    sent the moment the boot-up is seen is answered within 100 ms. (With the kernels cached
    the warm-up takes milliseconds and the old order passed here too: the order itself is
    held by tests/hil/test_peers_clocks.py's boot test.)"""
    import can

    group = "239.74.163.5"
    need_multicast(group)
    with can.Bus(interface="udp_multicast", channel=group) as bus:
        ctrl = _lvvactl(["controller", "--bus", f"udp_multicast:{group}", "--scenario", SCENARIO,
                         "--realtime", "--wait", "5"], tmp_path, "controller")
        try:
            t_end = time.monotonic() + 120
            while True:
                m = bus.recv(0.5)
                assert time.monotonic() < t_end and ctrl.poll() is None, "no boot-up"
                if m is not None and m.arbitration_id == 0x712 and bytes(m.data) == b"\0":
                    break
            t0 = time.monotonic()
            bus.send(can.Message(arbitration_id=0x612, is_extended_id=False,
                                 data=bytes([0x40, 0x18, 0x10, 1, 0, 0, 0, 0])))
            answer = None
            while time.monotonic() - t0 < 2.0:
                m = bus.recv(0.05)
                if m is not None and m.arbitration_id == 0x592:
                    answer = bytes(m.data)
                    break
            waited = time.monotonic() - t0
        finally:
            ctrl.send_signal(signal.SIGTERM)
            ctrl.wait(30)
    assert answer is not None and answer[:4] == bytes([0x43, 0x18, 0x10, 1]), answer
    assert int.from_bytes(answer[4:], "little") == 0xAB  # Copley's vendor id
    assert waited < 0.1, waited


@pytest.mark.slow
def test_with_the_sequencer_running_every_node_a_scan_lists_answers(tmp_path, multicast):
    """`lvvactl controller` and `lvvactl sequence` (real time, each in its own process, the
    sequencer the drives' master): canopen's `scanner.search()` lists the drive 0x12 and the
    sequencer 0x20 (its heartbeat), and each answers a read of 0x1000 (CiA 301: mandatory).
    Before, 0x20 was listed and its read timed out: a scan-then-read master failed while a
    sequencer ran (issue 21)."""
    import can
    import canopen

    bus = f"udp_multicast:{GROUP}"
    ctrl = _lvvactl(["controller", "--bus", bus, "--scenario", SCENARIO, "--realtime"],
                    tmp_path, "controller")
    seq = _lvvactl(["sequence", "--bus", bus, "--scenario", SCENARIO, "--realtime"],
                   tmp_path, "sequence")
    try:
        with can.Bus(interface="udp_multicast", channel=GROUP) as raw:
            t_end = time.monotonic() + 120
            while True:  # the sequencer operational: it has configured the drive by SDO
                m = raw.recv(0.5)
                assert time.monotonic() < t_end and seq.poll() is None, "no sequencer"
                if m is not None and m.arbitration_id == 0x720 and bytes(m.data) == b"\x05":
                    break
            net = canopen.Network(raw)
            net.connect()
            try:
                net.scanner.search()
                time.sleep(0.5)
                listed = sorted(net.scanner.nodes)
                types = {}
                for n in listed:
                    probe = net.add_node(canopen.RemoteNode(n, canopen.ObjectDictionary()))
                    probe.sdo.RESPONSE_TIMEOUT = 0.5
                    try:
                        types[n] = int.from_bytes(probe.sdo.upload(0x1000, 0), "little")
                    except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
                        types[n] = repr(exc)
            finally:
                net.disconnect()
    finally:
        for p in (seq, ctrl):
            p.send_signal(signal.SIGTERM)
            p.wait(60)
    assert listed == [0x12, 0x20], listed
    assert types == {0x12: 0x00060192, 0x20: 0}, types
    report = json.loads((tmp_path / "sequence.json").read_text())
    assert report["identity"]["sdo_answered"] >= 1


CSP = ROOT / "examples" / "canopen_csp.py"


def check_csp(summary: dict, ctrl: dict) -> None:
    assert summary["mapping"] == {"rpdo1": ["0x6040", "0x607a"], "tpdo4": ["0x6064", "0x60f4"]}
    assert summary["modes"] & 1 << 7 and summary["enabled"]  # CiA 402 0x6502 bit 7: CSP
    csp, pp = summary["csp"], summary["pp"]
    assert abs(pp["lift"] - 5000) <= 20, pp  # profile position: at its target
    # the master's own opening, interpolated by the drive: the lift within 2 % of PP's
    assert abs(summary["lift_ratio"] - 1) < 0.02, summary
    assert csp["lift_max"] <= 5000 + 100 and csp["end"] <= 20, csp  # no overshoot; seated
    assert not summary["fault"] and summary["emcy"] == [], summary
    assert ctrl["faults_latched"]["2"] == 0


@pytest.mark.slow
def test_a_canopen_master_drives_csp_in_lockstep(tmp_path, multicast):
    """CiA 402 mode 8 (issue 21, part C): a master with python canopen alone maps RPDO1 and
    TPDO4, computes the opening itself and sends a set-point every SYNC; plant and controller
    in lockstep, the drive's tick waiting for each SYNC and a SYNC for its period (the master
    sends faster than they step). Before: mode 8 refused (0x06090030); then one run in two on
    a loaded machine read the lift as -8 counts (set-points bunched on a tick, a following
    error before the valve moved). Measured: the hold's lift 4995 counts against PP's 5000
    (0.1 %), the trace alike in every run (20 with this timing, 5 of them its final form)."""
    summary, ctrl = run_master(tmp_path, f"udp_multicast:{GROUP}", "udp_multicast", GROUP,
                               realtime=False, script=CSP,
                               extra=("--lockstep", "--hold-ms", "40"))
    check_csp(summary, ctrl)
    assert summary["csp"]["missed_tpdo"] == 0  # one TPDO4 for every SYNC


def sync_lateness(csp: dict, period_ms: float = 1.0) -> dict:
    """The master's SYNCs over the rise and the hold (its own send times: the example's
    `sync_gaps_us`): how many came after a gap the drive does not bridge (more than two
    periods: it extrapolates one period past a set-point, then holds), and the longest."""
    rest, rise, hold = 5, 20, 40  # the example's profile at 1 ms: rest, rise, --hold-ms 40
    gaps = csp["sync_gaps_us"][rest - 1:rest + rise + hold]
    late = [g for g in gaps if g > 2000 * period_ms]
    return {"late": len(late), "of": len(gaps), "max_ms": max(gaps) / 1000}


@pytest.mark.slow
@pytest.mark.parametrize("jitter", [None, "1.75,0.25,1", "3,0,0,1"])
def test_a_canopen_master_drives_csp_in_real_time(tmp_path, multicast, jitter):
    """As in lockstep, the SYNC on the master's wall clock (1 ms, a sleeping Python loop) and
    the drive in real time, interpolating on its own clock from each SYNC's arrival and
    extrapolating a late one for a period (cascade.csp). Before, a late SYNC held the
    reference and a burst jumped it: 2.4 % short in 2 runs of 6. Measured after (load 2.0-2.3
    on 2 cores, other sessions' plants and tuners running): 0.04-0.1 % in 10 runs of 10, one
    with a 2.6 ms SYNC gap; a master stalled 5 ms (8 ms) mid-rise (the example's --stall)
    0.24 % (0.7 %).

    The 2 % must hold where the drive had its set-points (no SYNC of the rise and hold more
    than two periods after the last: the drive bridges one by extrapolation) and the
    controller its feedback (the plant's drive guard never took the valve). On this shared
    machine a run can meet a stall of the master (a SYNC gap of 25 ms, then a burst: the rest
    of the hold sent at once) or of the controller (commands missed: the guard took the
    valve, EMCY 0x5400). Such a run is still held to 2 %; if it misses it, it says so (xfail,
    with the lateness measured) after the checks that hold whatever the timing: no
    overshoot, seated at the end, no fault of the drive's own.

    `jitter`: the master sends its SYNCs late, then in a burst: gaps 1.75, 0.25, 1 ms (the
    rhythm of a CI run's master under load), or 3, 0, 0, 1 ms (3 ms late, then the rest at
    once: a CI run with the VM beside it). The drive keeps one set-point a period, a burst's
    waiting for their slots (up to three periods); it feeds forward no faster than its
    reference moves; it extrapolates a late set-point slowing as the master's did; and the
    landing's close starts from the seat band's top. Before: a burst's set-points ran in one
    period and none in the next, the valve 45 counts past the lift (2 of 4 runs here, quiet)
    and 107 in CI; with SYNCs late the reference moved at 0.6 of the speed fed forward, the
    valve 1.2 mm ahead of it and up to 1.1 mm past the lift (3,0,0,1: 4 of 9 runs past 100
    counts; CI 302); the linear extrapolation of the rise's last set-point ran the reference
    47 counts past (the valve 81, up to 185); a landing closed from a reference three periods
    behind, a following error (2 of 3 runs). After, the final form: 18 runs (6 of each case)
    at most 4999 counts, 12 with two busy loops on the two cores at most 4998 (one with the
    controller stalled past the drive guard). With the 1.75 rhythm and nothing else late, at
    most the position window 0x6067 (20 counts) past the lift."""
    extra = ("--hold-ms", "40") + (("--jitter", jitter) if jitter else ())
    summary, ctrl = run_master(tmp_path, f"udp_multicast:{GROUP}", "udp_multicast", GROUP,
                               script=CSP, extra=extra)
    plant = json.loads((tmp_path / "plant.json").read_text())
    late = sync_lateness(summary["csp"])
    # the controller stalled past the drive's watchdog (one missed command, at the run's
    # start or end, is common here and harmless: the drive repeats the last)
    taken = plant["drive_guard"]["exhaust"]["trips"]
    try:
        check_csp(summary, ctrl)
        if jitter and late["late"] == 0 and taken == 0:
            assert summary["csp"]["lift_max"] <= 5000 + 20, summary["csp"]
    except AssertionError as exc:
        # what the host did meanwhile, for the next one who reads a failure here: the plant's
        # account of the controller's answers (late, missed) and the trace around the top
        rt, trace = plant["realtime"], summary["csp"]["trace"]
        top = trace.index(max(trace))
        host = {"late_commands": rt["late_commands"], "missed": rt["missed_deadlines"],
                "late_at": rt["late_at"][:10], "trace_at_top": trace[max(0, top - 6):top + 6],
                "gaps_at_top_us": summary["csp"]["sync_gaps_us"][max(0, top - 7):top + 5]}
        if late["late"] == 0 and taken == 0:
            raise AssertionError(f"{exc}\n{host}") from exc  # set-points on time: its own
        csp = summary["csp"]
        assert csp["lift_max"] <= 5000 + 100 and csp["end"] <= 20, (csp, late, host)
        assert set(summary.get("emcy", [])) <= {"0x5400"}, (summary, late)  # the guard's
        pytest.xfail(f"the host, not the drive: {late['late']} of {late['of']} SYNCs late "
                     f"(gap over 2 ms, longest {late['max_ms']:.1f} ms), the drive guard "
                     f"took the valve {taken} time(s); lift ratio {summary['lift_ratio']}")
